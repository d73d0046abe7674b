"""``pumactl ik``: the closed-form inverse kinematics of a tool pose on every branch, as the
Robotics Toolbox's ``Puma560.ikine_a`` gives them. Its options (:func:`add_parser`) and its
handler (:func:`run`).
"""

from __future__ import annotations

import argparse
from typing import Any

from pumactl.cli import options, output
from pumactl.cli.errors import EXIT_OK, one_line, usage


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl ik`` and its options to ``sub``."""
    p = sub.add_parser(
        "ik", help="inverse kinematics: the joint angles of a tool pose on every branch",
        description="Print the closed-form inverse kinematics of a tool pose (base frame: x "
                    "forward, z up, origin on the joint-1 axis at shoulder height) on the "
                    "eight branches lun ... rdf (arm left/right, elbow up/down, wrist "
                    "noflip/flip, named as the Robotics Toolbox's ikine_a), in degrees, each "
                    "moved by whole turns into the joint ranges where it can be, and whether "
                    "it lies inside them.",
    )
    p.add_argument("pose", type=options.target, metavar="POSE",
                   help="X,Y,Z,ROLL,PITCH,YAW [mm, deg; R = Rz(yaw)·Ry(pitch)·Rx(roll)], "
                        "X,Y,Z (flange down: roll 180), a named pose (qz, qr, qs, qn, qf) "
                        "or q=DEG,... (the pose those joint angles reach)")
    p.add_argument("--branch", metavar="NAME",
                   help="only this branch: lun ... rdf or left-up-noflip ... (default all "
                        "eight)")
    p.add_argument("--tool", type=options.xyz_mm, metavar="X,Y,Z",
                   help="the pose is that of this tool point in the flange frame [mm] "
                        "(default the flange)")
    p.add_argument("--json", action="store_true",
                   help="print exactly one JSON object (the pose, and per branch the angles "
                        "in degrees and radians and whether they are inside the ranges)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl ik`` with the parsed ``args``; its exit status."""
    import numpy as np

    from pumactl import kinematics, params
    from pumactl.references import DOWN_RPY_DEG

    tool = None if args.tool is None else np.array(args.tool) * 1e-3
    kind, values = args.pose
    if kind == "joints":
        target = kinematics.fkine(np.array(values), tool)
    else:
        rpy = values[3:] if len(values) == 6 else list(DOWN_RPY_DEG)
        target = kinematics.pose_from_xyz_rpy(np.array(values[:3]) * 1e-3, rpy_deg=rpy)
    try:
        names = (kinematics.BRANCHES if args.branch is None
                 else (kinematics.parse_branch(args.branch),))
        sols = kinematics.ik_branches(target, tool)
    except ValueError as exc:  # IKError: out of reach or singular
        raise usage(args, one_line(exc)) from None
    lim = params.JOINT_LIMITS_RAD
    branches: dict[str, Any] = {}
    for name in names:
        q = kinematics.into_limits(sols[name], lim)
        inside = kinematics.within_limits(q, lim)
        branches[name] = {"q_deg": np.degrees(q).tolist(), "q_rad": q.tolist(),
                          "within_limits": bool(inside.all()),
                          "outside": [params.JOINT_NAMES[j] for j in range(6) if not inside[j]]}
    xyz, rpy = kinematics.xyz_rpy(target)
    report = {"pose": {"xyz_mm": (xyz * 1e3).tolist(), "rpy_deg": np.degrees(rpy).tolist(),
                       "matrix_m": target.tolist()},
              "tool_mm": [0.0, 0.0, 0.0] if args.tool is None else list(args.tool),
              "branches": branches}
    if args.json:
        output.print_json(args, report)
        return EXIT_OK
    print(f"pose: {kinematics.describe_pose(target)}"
          + ("" if args.tool is None else f" (tool point {','.join(f'{v:g}' for v in args.tool)}"
                                          " mm)"))
    print(f"{'branch':8s}" + "".join(f"{j + ' [deg]':>12s}" for j in params.JOINT_NAMES)
          + "  in ranges")
    for name, b in branches.items():
        note = "yes" if b["within_limits"] else "no: " + ", ".join(b["outside"])
        print(f"{name:8s}" + "".join(f"{v:12.4f}" for v in b["q_deg"]) + f"  {note}")
    return EXIT_OK
