"""From the parsed options to the library's objects: the run's
:class:`~pumactl.config.RunConfig`, its scenario, the parameters per controller, the tuning
constraints; each bad value a :class:`~pumactl.cli.errors.UsageError` that names the option.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from pumactl.cli.errors import UsageError, one_line, usage
from pumactl.cli.options import DISTURBANCE_SCALE_MAX, PAYLOAD_KG_MAX


def check_timing(args: argparse.Namespace) -> None:
    """--duration, --hold and, on commands that have them, --dt and --control-every."""
    import math

    checks = [("--duration", args.duration, "> 0"), ("--hold", args.hold, ">= 0")]
    if hasattr(args, "dt"):
        checks.append(("--dt", args.dt, "> 0"))
    for opt, value, lo in checks:
        bad = not math.isfinite(value) or (value <= 0 if lo == "> 0" else value < 0)
        if bad:
            raise UsageError(f"pumactl {args.command}: {opt} must be a finite number {lo} s, "
                             f"got {value}")
    if not hasattr(args, "control_every"):
        return
    if args.control_every < 1:
        raise UsageError(f"pumactl {args.command}: --control-every must be >= 1, "
                         f"got {args.control_every}")
    steps = (args.duration + args.hold) / args.dt
    if args.control_every >= steps:
        raise UsageError(f"pumactl {args.command}: --control-every {args.control_every} is "
                         f"not shorter than the run ({steps:.0f} steps of --dt): open loop")


def scenario(args: argparse.Namespace, name: str) -> Any:
    """The scenario ``name`` with the --payload-kg/--payload-pos/--disturbance-scale changes."""
    import dataclasses
    import math

    import numpy as np

    from pumactl import params as akb
    from pumactl.model import Payload
    from pumactl.scenarios import ConstantDisturbance, get_scenario

    scen = get_scenario(name)
    mass = getattr(args, "payload_kg", None)
    pos = getattr(args, "payload_pos", None)
    scale = getattr(args, "disturbance_scale", None)
    if mass is None and pos is None and scale is None:
        return _payload_at(args, scen)
    notes = []
    changes: dict[str, Any] = {}
    if mass is not None and not (math.isfinite(mass) and 0 <= mass <= PAYLOAD_KG_MAX):
        raise usage(args, f"--payload-kg must be in [0, {PAYLOAD_KG_MAX:g}] kg, got {mass}")
    if scale is not None and not (math.isfinite(scale) and 0 <= scale <= DISTURBANCE_SCALE_MAX):
        raise usage(args, f"--disturbance-scale must be in [0, {DISTURBANCE_SCALE_MAX:g}], "
                           f"got {scale}")
    if mass is not None or pos is not None:
        base_mass = mass if mass is not None else (
            scen.payload.mass_kg if scen.payload is not None else None)
        if base_mass is None:
            raise usage(args, f"--payload-pos needs a payload: scenario {name!r} has none; "
                               "give --payload-kg too")
        where = np.array(pos if pos is not None else (
            scen.payload.pos_m if scen.payload is not None else akb.PAYLOAD_POS_M))
        if np.any(np.abs(where) > 1.0):
            raise usage(args, f"--payload-pos must lie within 1 m of the flange, got "
                               f"{where.tolist()}")
        changes["payload"] = Payload(base_mass, where) if base_mass > 0 else None
        notes.append(f"payload {base_mass:g} kg at {where.tolist()} m")
    if scale is not None:
        changes["disturbance"] = ConstantDisturbance(
            scale / 0.1 * np.asarray(akb.PAPER_DISTURBANCE_NM, dtype=np.float64))
        notes.append(f"constant disturbance {scale:g} of the peak torque")
    return _payload_at(args, dataclasses.replace(
        scen, **changes, description=scen.description + " Changed on the command line: "
        + "; ".join(notes) + "."))


def scenario_name(args: argparse.Namespace) -> str:
    """``--scenario``, or the command's default (:data:`~pumactl.scenarios.DEFAULT_SCENARIOS`;
    :func:`scenario_note` then says it was taken: simulate's differs from video's and view's)."""
    from pumactl.scenarios import DEFAULT_SCENARIOS

    if args.scenario is None:
        args.scenario = DEFAULT_SCENARIOS[args.command]
        args.scenario_defaulted = True
    return args.scenario


def scenario_note(args: argparse.Namespace) -> str:
    """``" (the default of video; simulate defaults to nominal; --scenario NAME to choose)"``
    when :func:`scenario_name` took the command's default, else ``""``."""
    from pumactl.scenarios import DEFAULT_SCENARIOS

    if not getattr(args, "scenario_defaulted", False):
        return ""
    others: dict[str, list[str]] = {}
    for command, name in DEFAULT_SCENARIOS.items():
        if name != args.scenario:
            others.setdefault(name, []).append(command)
    said = "; ".join(f"{' and '.join(cs)} default{'s' if len(cs) == 1 else ''} to {name}"
                     for name, cs in others.items())
    return f" (the default of {args.command}; {said}; --scenario NAME to choose)"


def _path_grasps(args: argparse.Namespace) -> bool:
    """Does --path name a path that grasps (``pick-and-place``)?"""
    from pumactl.references import GRASPING_PATHS

    path = getattr(args, "path", None)
    return path is not None and path.partition(":")[0].strip().lower() in GRASPING_PATHS


def _payload_at(args: argparse.Namespace, scen: Any) -> Any:
    """``scen`` with --payload-at applied: ``grasp`` (the default on a path that grasps,
    when there is a payload) holds the payload from the grasp to the release."""
    import dataclasses

    when = getattr(args, "payload_at", None)
    grasps = _path_grasps(args)
    has_payload = scen.payload is not None and scen.payload.mass_kg > 0
    if when == "grasp":
        if not grasps:
            got = (f"--path {args.path}" if getattr(args, "path", None) is not None
                   else "no --path")
            raise usage(args, f"--payload-at grasp needs a path that grasps (--path "
                               f"pick-and-place), got {got}")
        if not has_payload:
            raise usage(args, f"--payload-at grasp needs a payload: scenario "
                               f"{scen.name!r} has none; give --payload-kg or a scenario "
                               "with one")
    if when == "grasp" or (when is None and grasps and has_payload):
        return dataclasses.replace(
            scen, payload_at_grasp=True,
            description=scen.description + " The payload is held from the grasp to the "
                                           "release only.")
    return scen


_GAIN_FLAGS = (("kp", "--kp"), ("kv", "--kv"), ("ki", "--ki"), ("e_scale", "--e-scale"),
               ("fis", "--fis"))


def controller(args: argparse.Namespace, name: str, option: str = "--controller") -> str:
    """The registry name of ``name`` (a plugin path is imported), or a usage error."""
    from pumactl.controllers.registry import get_controller

    try:
        return get_controller(name).name
    except ValueError as exc:
        raise usage(args, f"{option}: {one_line(exc)}") from None


def _params_files(args: argparse.Namespace, controllers: Sequence[str]
                  ) -> dict[str, dict[str, Any]]:
    """Parameters per controller from every ``--params FILE`` (see :func:`load_params`)."""
    from pumactl.params_file import load_params

    out: dict[str, dict[str, Any]] = {}
    for path in getattr(args, "params", None) or []:
        try:
            target, values = load_params(path, controllers)
        except ValueError as exc:
            raise usage(args, f"--params: {one_line(exc)}") from None
        out.setdefault(target, {}).update(values)
    return out


def gains(args: argparse.Namespace, controllers: Sequence[str] | None = None
           ) -> dict[str, dict[str, Any]]:
    """Parameters per controller from ``--params`` files, the gain flags and ``--set``.

    The gain flags (``--kp``, ``--kv``, ``--ki``, ``--e-scale``) and each ``--set NAME=VALUE``
    apply to every selected controller that has that parameter; one that none of them has is
    a usage error. Later wins: a file's value, then a flag's or ``--set``'s.
    """
    from pumactl.controllers.registry import get_controller

    if controllers is None:
        controllers = [args.controller]
    per = _params_files(args, controllers)
    for key, flag in _GAIN_FLAGS:
        value = getattr(args, key, None)
        if value is None:
            continue
        takers = []
        for c in controllers:
            accepted = get_controller(c).accepted_params()
            if accepted is None or key in accepted:
                takers.append(c)
        if not takers:
            raise usage(args, f"{flag} applies to controllers with a {key!r} parameter, not "
                               f"{', '.join(controllers)}")
        for c in takers:
            per.setdefault(c, {})[key] = value
    _set_params(args, controllers, per)
    for c, values in per.items():
        try:
            get_controller(c).check_params(values, source="parameters")
        except ValueError as exc:
            raise usage(args, one_line(exc)) from None
    return per


def _set_params(args: argparse.Namespace, controllers: Sequence[str],
                per: dict[str, dict[str, Any]]) -> None:
    """``--set NAME=VALUE``: into ``per`` for every controller that declares ``NAME``; a name
    no chosen controller declares, or one a gain flag also sets, is a usage error."""
    from pumactl.controllers.registry import get_controller

    flags = {key: flag for key, flag in _GAIN_FLAGS if getattr(args, key, None) is not None}
    for name, value in getattr(args, "set_params", None) or []:
        if name in flags:
            raise usage(args, f"--set {name}= and {flags[name]} both set {name!r}: give one")
        takers = []
        for c in controllers:
            accepted = get_controller(c).accepted_params()
            if accepted is None or name in accepted:
                takers.append(c)
        if not takers:
            declared = "; ".join(f"{c}: {', '.join(get_controller(c).accepted_params() or ())}"
                                 for c in controllers)
            raise usage(args, f"--set {name}=: no chosen controller has a parameter {name!r} "
                               f"(theirs: {declared})")
        for c in takers:
            per.setdefault(c, {})[name] = value


def config(args: argparse.Namespace) -> Any:
    """The :class:`RunConfig` of the command's timing, pose and hardware options."""
    from pumactl.config import RunConfig
    from pumactl.hardware import get_hardware

    check_timing(args)
    try:
        hw = get_hardware(getattr(args, "hardware", None) or "ideal")
    except ValueError as exc:
        raise usage(args, f"--hardware: {one_line(exc)}") from None
    kw: dict[str, Any] = {"duration_s": args.duration, "hold_s": args.hold, "hardware": hw}
    if hasattr(args, "dt"):
        kw["dt_s"] = args.dt
    if hasattr(args, "control_every"):
        kw["control_every"] = args.control_every
    for name in ("q0", "qf"):
        value = getattr(args, name, None)
        if value is not None:
            kw[name] = value
    kw.update(_reference(args, kw))
    try:
        return RunConfig(**kw)
    except ValueError as exc:
        msg = one_line(exc)
        for field, flag in (("duration_s", "--duration"), ("hold_s", "--hold"),
                            ("dt_s", "--dt"), ("control_every", "--control-every"),
                            ("q0", "--q0"), ("qf", "--qf")):
            msg = msg.replace(field, flag)
        raise usage(args, msg) from None


def _reference(args: argparse.Namespace, kw: dict[str, Any]) -> dict[str, Any]:
    """The RunConfig fields of --to/--interp/--path/--waypoints/--pose-waypoints/--tool/
    --branch (and checks that they do not clash with --q0/--qf); pops q0/qf from ``kw`` where
    the reference sets them."""
    import numpy as np

    from pumactl import kinematics, references
    from pumactl.model import POSES

    to, path, wp, pwp = (getattr(args, n, None)
                         for n in ("to", "path", "waypoints", "pose_waypoints"))
    tool_mm, branch, blend, interp = (getattr(args, n, None)
                                      for n in ("tool", "branch", "blend", "interp"))
    given = [f for f, v in (("--to", to), ("--path", path), ("--waypoints", wp),
                            ("--pose-waypoints", pwp)) if v is not None]
    out: dict[str, Any] = {}
    if tool_mm is not None:
        out["tool_m"] = tuple(np.array(tool_mm) * 1e-3)
    if len(given) > 1:
        raise usage(args, f"give one of --to, --path, --waypoints and --pose-waypoints, not "
                           f"{' and '.join(given)}")
    if not given:
        for flag, v in (("--branch", branch), ("--blend", blend), ("--interp", interp)):
            if v is not None:
                raise usage(args, f"{flag} needs --to, --path, --waypoints or "
                                   "--pose-waypoints")
        return out
    if interp is not None and given[0] not in ("--to", "--pose-waypoints"):
        raise usage(args, f"--interp applies to --to and --pose-waypoints, not {given[0]}")
    for flag, name in (("--qf", "qf"), ("--q0", "q0")):
        if name in kw and (name == "qf" or given[0] == "--path"):
            raise usage(args, f"{flag} and {given[0]} clash: {given[0]} sets the "
                               f"{'goal' if name == 'qf' else 'start'}")
    q0 = kw.pop("q0", None)
    try:
        if branch is not None:
            branch = kinematics.parse_branch(branch)
        tool = out.get("tool_m")
        if to is not None:
            ref = _move_to(args, to, np.array(POSES["qn"] if q0 is None else q0), kw, tool,
                           branch)
            if ref is None:  # in joint space: the paper's jtraj to the goal
                return out
        elif path is not None:
            if interp is not None:
                raise usage(args, "--interp applies to --to and --pose-waypoints")
            ref = references.parse_path(path, kw["duration_s"], tool_m=tool, branch=branch)
        elif pwp is not None:
            ref = references.pose_waypoints(
                np.array(POSES["qn"] if q0 is None else q0), references.poses_from_file(pwp),
                interp=interp or "line", duration_s=kw["duration_s"], tool_m=tool,
                branch=branch,
                blend_s=references.DEFAULT_BLEND_S if blend is None else blend)
            if blend is not None and (interp or "line") == "line":
                raise usage(args, "--blend applies to --waypoints and --pose-waypoints "
                                   "--interp joint, not straight lines")
        else:
            if branch is not None:
                raise usage(args, "--branch applies to --to, --path and --pose-waypoints, "
                                   "not --waypoints")
            ref = references.MultiSegment(
                q0=np.array(POSES["qz"] if q0 is None else q0),
                waypoints=references.waypoints_from_csv(wp),
                blend_s=references.DEFAULT_BLEND_S if blend is None else blend)
        if blend is not None and wp is None and pwp is None:
            raise usage(args, "--blend applies to --waypoints and --pose-waypoints only")
    except ValueError as exc:  # IKError is a ValueError
        raise usage(args, f"{given[0]}: {one_line(exc)}") from None
    out["reference"] = ref
    out["tool_m"] = ref.tool_m if hasattr(ref, "tool_m") else out.get("tool_m", (0, 0, 0))
    return out


def _move_to(args: argparse.Namespace, to: tuple[str, list[float]], start: Any,
             kw: dict[str, Any], tool: Any, branch: str | None) -> Any:
    """``--to``: the reference of a move from ``start`` [rad] to a pose or joint angles, in a
    straight line (a :class:`~pumactl.references.CartesianPolyline`) or in joint space
    (``None``, with ``kw``'s q0 and qf set: the paper's jtraj; the goal of a pose is its IK
    solution on the branch, each joint on the turn nearest the start)."""
    import numpy as np

    from pumactl import kinematics, references

    kind, values = to
    interp = getattr(args, "interp", None) or ("line" if kind == "pose" else "joint")
    if kind == "joints":
        goal = np.array(values)
        if interp == "joint":
            if branch is not None:
                raise usage(args, "--branch applies to a pose: --to with joint angles and "
                                   "--interp joint moves the joints to them")
            kw["q0"], kw["qf"] = tuple(start), tuple(goal)
            return None
        target = kinematics.fkine(goal, tool)
        on = kinematics.branch_of(goal)
        if branch is not None and branch != on:
            raise usage(args, f"--branch {branch}: the joint angles of --to lie on branch "
                               f"{on!r}")
        return references.line_to(start, target, kw["duration_s"], tool_m=tool, branch=on)
    rpy = (np.radians(values[3:]) if len(values) == 6
           else kinematics.xyz_rpy(kinematics.fkine(start, tool))[1])
    target = kinematics.pose_from_xyz_rpy(np.array(values[:3]) * 1e-3, rpy_rad=rpy)
    if interp == "joint":
        move = references.joint_move_to(start, target, kw["duration_s"], tool_m=tool,
                                        branch=branch)
        kw["q0"], kw["qf"] = move.q0, move.qf
        return None
    return references.line_to(start, target, kw["duration_s"], tool_m=tool, branch=branch)


def constraints(args: argparse.Namespace) -> Any:
    """The :class:`~pumactl.constraints.Constraints` of the tune/study bound options."""
    from pumactl.constraints import Constraints

    for opt, value in (("--chatter-share", args.chatter_share),
                       ("--chatter-bound", args.chatter_bound),
                       ("--saturation-bound", args.saturation_bound)):
        if value is not None and not (value > 0 and value < float("inf")):
            raise usage(args, f"{opt} must be a finite number > 0, got {value}")
    if args.damping_min is not None and not (0 <= args.damping_min < float("inf")):
        raise usage(args, f"--damping-min must be a finite number >= 0, got "
                           f"{args.damping_min}")
    return Constraints(chatter_share=args.chatter_share, damping_min=args.damping_min,
                       saturation=args.saturation_bound, chatter_nm=args.chatter_bound)
