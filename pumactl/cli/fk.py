"""``pumactl fk``: the forward kinematics of joint angles, as the Robotics Toolbox's
``fkine``. Its options (:func:`add_parser`) and its handler (:func:`run`).
"""

from __future__ import annotations

import argparse

from pumactl.cli import options, output
from pumactl.cli.errors import EXIT_OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl fk`` and its options to ``sub``."""
    p = sub.add_parser(
        "fk", help="forward kinematics: the tool pose of joint angles",
        description="Print the pose of the flange (or of a tool point) at joint angles q, in "
                    "the base frame (x forward, z up, origin on the joint-1 axis at shoulder "
                    "height): the 4x4 transform [m], the position [mm], roll-pitch-yaw [deg; "
                    "R = Rz(yaw)·Ry(pitch)·Rx(roll)] and the IK branch q lies on.",
    )
    p.add_argument("q", type=options.degrees6, metavar="Q",
                   help="6 joint angles in degrees (DEG,DEG,...) or a named pose qz, qr, qs, "
                        "qn, qf")
    p.add_argument("--tool", type=options.xyz_mm, metavar="X,Y,Z",
                   help="tool point in the flange frame [mm] (default the flange)")
    p.add_argument("--json", action="store_true",
                   help="print exactly one JSON object (q, the pose, position, roll-pitch-yaw, "
                        "branch)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl fk`` with the parsed ``args``; its exit status."""
    import numpy as np

    from pumactl import kinematics

    q = np.array(args.q)
    tool = None if args.tool is None else np.array(args.tool) * 1e-3
    t = kinematics.fkine(q, tool)
    xyz, rpy = kinematics.xyz_rpy(t)
    report = {"q_rad": q.tolist(), "q_deg": np.degrees(q).tolist(),
              "tool_mm": [0.0, 0.0, 0.0] if args.tool is None else list(args.tool),
              "matrix_m": t.tolist(), "xyz_mm": (xyz * 1e3).tolist(),
              "rpy_deg": np.degrees(rpy).tolist(), "branch": kinematics.branch_of(q)}
    if args.json:
        output.print_json(args, report)
        return EXIT_OK
    print(f"q [deg]: {', '.join(f'{v:g}' for v in report['q_deg'])} (branch "
          f"{report['branch']})")
    print(f"pose: {kinematics.describe_pose(t)}")
    for row in t:
        print("  " + " ".join(f"{v:12.6f}" for v in row))
    return EXIT_OK
