"""The ``pumactl`` command.

Exit codes: 0 success, 2 bad usage (one line on stderr), 1 a failed run (one line on stderr).
Angles on the command line are in degrees only where an option says so; everything else is SI
(seconds, radians, N·m, kg).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from pumactl import __version__, sigterm  # (standard library only: cheap)
from pumactl.io import OutputExistsError  # (standard library only: cheap)

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_TERMINATED = 143  # 128 + SIGTERM


def one_line(text: Any) -> str:
    """:func:`pumactl._validate.one_line`, imported when first needed: this module loads
    no numpy, so that Ctrl-C while the command starts is handled by :func:`main`."""
    from pumactl._validate import one_line as _impl

    return _impl(text)


class UsageError(Exception):
    """Bad usage: reported as one line on stderr with exit status 2.

    A message that starts with ``"pumactl COMMAND: "`` has that prefix taken as the
    command; :func:`main` prints every error as ``pumactl COMMAND: error: MESSAGE``.
    """

    def __init__(self, message: str, prog: str | None = None) -> None:
        m = re.match(r"^(pumactl(?: [a-z-]+)?): (.*)$", message, re.S)
        if prog is None and m:
            prog, message = m.group(1), m.group(2)
        super().__init__(message)
        self.prog = prog


_NUMBER = r"(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?"


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit status 2, and that reads
    ``-0.2,0.2`` or ``-90,0,45`` after an option as a value, not as an option."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(
            rf"^-{_NUMBER}(\s*,\s*-?{_NUMBER})*,?$")

    def error(self, message: str) -> NoReturn:
        raise UsageError(message, prog=self.prog)


def _floats(text: str) -> float | list[float]:
    """``"100"`` -> 100.0; ``"1,2,3,4,5,6"`` -> a list of 6 floats (per-joint values)."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number or 6 comma-separated numbers, got {text!r}"
        ) from None
    if len(values) not in (1, 6):
        raise argparse.ArgumentTypeError(
            f"expected 1 or 6 comma-separated numbers, got {len(values)} in {text!r}"
        )
    return values[0] if len(values) == 1 else values


def _bound_or_off(text: str) -> float | None:
    """``"off"`` (or ``"none"``) -> None, else the number (range-checked by the command)."""
    if text.strip().lower() in ("off", "none"):
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'off', got {text!r}") from None


def _add_move(p: argparse.ArgumentParser, paper: str = "") -> None:
    """``--duration`` and ``--hold``, defaults from :class:`~pumactl.config.RunConfig`."""
    from pumactl.config import DEFAULT_DURATION_S, DEFAULT_HOLD_S

    p.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, metavar="S",
                   help=f"length of the move q0 -> qf along jtraj [s] (default "
                        f"{DEFAULT_DURATION_S:g}{paper})")
    p.add_argument("--hold", type=float, default=DEFAULT_HOLD_S, metavar="S",
                   help=f"time qf is held after the move [s] (default {DEFAULT_HOLD_S:g})")


def _add_timing(p: argparse.ArgumentParser, hardware: bool = True) -> None:
    from pumactl.config import DEFAULT_DT_S

    _add_move(p)
    p.add_argument("--dt", type=float, default=DEFAULT_DT_S, metavar="S",
                   help=f"physics time step [s] (default {DEFAULT_DT_S:g})")
    p.add_argument("--control-every", type=int, default=1, metavar="N",
                   help="control period in physics steps, zero-order hold (default 1)")
    if hardware:
        _add_hardware(p)


def _add_execution(p: argparse.ArgumentParser, backend_help: str = "see sweep --help",
                   ray_address: bool = False) -> None:
    """Where the runs of a many-run command (sweep, tune, study) execute: ``--backend``,
    ``--workers`` and, for the sweep, Ray's ``--address``."""
    from pumactl.sweep import BACKENDS

    p.add_argument("--backend", choices=list(BACKENDS), default="batch",
                   help=f"how the runs execute (default batch; {backend_help})")
    p.add_argument("--workers", type=int, metavar="N",
                   help="processes for the pool or threads for the batch (default: every "
                        "usable core)")
    if ray_address:
        p.add_argument("--address", metavar="ADDR",
                       help="Ray cluster address (default: start a local Ray)")


def _add_hardware(p: argparse.ArgumentParser) -> None:
    from pumactl.hardware import HARDWARE

    p.add_argument("--hardware", default="ideal", metavar="NAME|FILE.json",
                   help="actuator and sensor profile: " + ", ".join(HARDWARE) +
                        " (default ideal: exact q and qd, unlimited torque, no delay; "
                        "puma: torque limits, encoder quantisation, q noise, estimated "
                        "velocity, one period of delay), or a JSON file with the same fields "
                        "(see the README)")


def _add_params(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", type=Path, action="append", metavar="FILE.json",
                   help="controller parameters: a best_params.json written by `pumactl tune` "
                        "(applies to its controller) or a plain {\"param\": value} object "
                        "(applies to the one controller of the run); may be repeated")


def _add_gains(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "gains", "a number for all joints or 6 comma-separated values; defaults in the README"
    )
    g.add_argument("--kp", type=_floats, metavar="X",
                   help="proportional gain Kp [1/s^2; pdg: N*m/rad]")
    g.add_argument("--kv", type=_floats, metavar="X", help="derivative gain Kv [1/s]")
    g.add_argument("--ki", type=_floats, metavar="X", help="integral gain Ki [1/s^3] (pid, fpid)")
    g.add_argument("--e-scale", type=_floats, metavar="RAD",
                   help="FLC error universe half-width S_e [rad] (flc, fpid)")
    g.add_argument("--fis", metavar="FILE.fis",
                   help="the fuzzy system from a MATLAB Fuzzy Logic Toolbox .fis file (flc, "
                        "fpid): inputs e, de, output u; its range half-widths are the "
                        "default scalings")


def _values(text: str) -> list[float]:
    """``"0,2.5,5"`` -> [0.0, 2.5, 5.0]."""
    try:
        values = [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"expected at least one number, got {text!r}")
    return values


def _check_timing(args: argparse.Namespace) -> None:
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


def _degrees6(text: str) -> list[float]:
    """``"90,-90,90,45,66,15"`` (degrees) or a named pose (``qz``, ``qr``, ``qs``, ``qn``,
    ``qf``) -> 6 angles in radians."""
    import math

    from pumactl.model import POSES

    if text.strip() in POSES:
        return [float(v) for v in POSES[text.strip()]]
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected 6 comma-separated angles in degrees or a pose name "
            f"({', '.join(POSES)}), got {text!r}") from None
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(
            f"expected 6 finite comma-separated angles in degrees, got {text!r}")
    return [math.radians(v) for v in values]


def _numbers(text: str, counts: tuple[int, ...], what: str) -> list[float]:
    """Comma-separated finite numbers, as many as one of ``counts``."""
    import math

    try:
        values = [float(p) for p in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if len(values) not in counts or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected {what} (finite numbers), got {text!r}")
    return values


def _pose_mm_deg(text: str) -> list[float]:
    """``"X,Y,Z[,R,P,Y]"`` in mm and degrees."""
    return _numbers(text, (3, 6), "X,Y,Z [mm] or X,Y,Z,ROLL,PITCH,YAW [mm, deg]")


def _xyz_mm(text: str) -> list[float]:
    return _numbers(text, (3,), "X,Y,Z [mm]")


def _xyz(text: str) -> list[float]:
    """``"0,0,0.1"`` -> 3 finite numbers (metres)."""
    import math

    try:
        values = [float(p) for p in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in metres, got {text!r}") from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected 3 finite numbers X,Y,Z [m], got {text!r}")
    return values


PAYLOAD_KG_MAX = 50.0
"""Largest --payload-kg accepted [kg] (the PUMA 560 is rated for 2.5 kg; the paper uses 6)."""
PAYLOAD_AT = ("always", "grasp")
"""What --payload-at takes: the payload on the plant for the whole run, or only between the
reference's grasp and release (:attr:`pumactl.scenarios.Scenario.payload_at_grasp`)."""
DISTURBANCE_SCALE_MAX = 5.0
"""Largest --disturbance-scale accepted (50 × the paper's tau_d)."""


def _add_scenario_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "scenario and pose", "change the chosen scenario's plant and the move (degrees here)")
    g.add_argument("--payload-kg", type=float, metavar="KG",
                   help="payload on link 6 instead of the scenario's [kg], 0..50 (0: none)")
    g.add_argument("--payload-pos", type=_xyz, metavar="X,Y,Z",
                   help="payload position in the link-6 frame [m] (default the paper's "
                        "0,0,0.1)")
    g.add_argument("--payload-at", choices=PAYLOAD_AT, metavar="WHEN",
                   help="when the plant carries the payload: always, or grasp (from the "
                        "path's grasp to its release; --path pick-and-place). Default: grasp "
                        "on a path that grasps, else always")
    g.add_argument("--disturbance-scale", type=float, metavar="F",
                   help="constant joint torque instead of the scenario's disturbance, as a "
                        "fraction of the move's peak torque, 0..5 (0.1 is the paper's tau_d)")
    g.add_argument("--q0", type=_degrees6, metavar="DEG,...",
                   help="start pose, 6 angles in degrees or a named pose qz, qr, qs, qn, qf "
                        "(default the zero pose qz; qn with --to)")
    g.add_argument("--qf", type=_degrees6, metavar="DEG,...",
                   help="goal pose, 6 angles in degrees or a named pose (default "
                        "90,-90,90,45,66,15, the paper's qf)")
    g = p.add_argument_group(
        "tool-space reference", "instead of jtraj(q0, qf): a path of the tool (base frame: "
        "x forward, z up, origin on the joint-1 axis at shoulder height; mm and degrees), "
        "followed through closed-form IK; or joint via points")
    g.add_argument("--to", type=_pose_mm_deg, metavar="X,Y,Z[,R,P,Y]",
                   help="move the tool in a straight line from q0 to this pose [mm, deg "
                        "roll-pitch-yaw; default the start's orientation] in --duration")
    g.add_argument("--path", metavar="KIND[:K=V,...]",
                   help="follow a tool path: circle[:r=,x=,y=,z=,plane=,laps=,start=,roll=,"
                        "pitch=,yaw=] or square[:side=,x=,y=,z=,plane=,...] (mm, deg; default "
                        "r=100 or side=200 about 500,150,100 in plane xy, flange down) in "
                        "--duration; or the study's tasks pick-and-place, circle-at-speed")
    g.add_argument("--waypoints", type=Path, metavar="FILE.csv",
                   help="through joint via points (rows of 6 angles in degrees) at the PUMA's "
                        "joint speed limits with blends (mstraj-like), from q0")
    g.add_argument("--blend", type=float, metavar="S",
                   help="blend time at the via points of --waypoints [s] (default 0.5)")
    g.add_argument("--tool", type=_xyz_mm, metavar="X,Y,Z",
                   help="tool point in the flange frame [mm] whose path --to/--path give and "
                        "whose errors (mm, deg) are reported (default the flange)")
    g.add_argument("--branch", metavar="NAME",
                   help="IK branch of --to/--path: lun ... rdf or left-up-noflip ... (default "
                        "q0's for --to, luf for --path)")


def _scenario(args: argparse.Namespace, name: str) -> Any:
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
        raise _usage(args, f"--payload-kg must be in [0, {PAYLOAD_KG_MAX:g}] kg, got {mass}")
    if scale is not None and not (math.isfinite(scale) and 0 <= scale <= DISTURBANCE_SCALE_MAX):
        raise _usage(args, f"--disturbance-scale must be in [0, {DISTURBANCE_SCALE_MAX:g}], "
                           f"got {scale}")
    if mass is not None or pos is not None:
        base_mass = mass if mass is not None else (
            scen.payload.mass_kg if scen.payload is not None else None)
        if base_mass is None:
            raise _usage(args, f"--payload-pos needs a payload: scenario {name!r} has none; "
                               "give --payload-kg too")
        where = np.array(pos if pos is not None else (
            scen.payload.pos_m if scen.payload is not None else akb.PAYLOAD_POS_M))
        if np.any(np.abs(where) > 1.0):
            raise _usage(args, f"--payload-pos must lie within 1 m of the flange, got "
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
            raise _usage(args, f"--payload-at grasp needs a path that grasps (--path "
                               f"pick-and-place), got {got}")
        if not has_payload:
            raise _usage(args, f"--payload-at grasp needs a payload: scenario "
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


def _usage(args: argparse.Namespace, message: str) -> UsageError:
    return UsageError(f"pumactl {args.command}: {message}")


def _controller(args: argparse.Namespace, name: str, option: str = "--controller") -> str:
    """The registry name of ``name`` (a plugin path is imported), or a usage error."""
    from pumactl.controllers.registry import get_controller

    try:
        return get_controller(name).name
    except ValueError as exc:
        raise _usage(args, f"{option}: {one_line(exc)}") from None


def _params_files(args: argparse.Namespace, controllers: Sequence[str]
                  ) -> dict[str, dict[str, Any]]:
    """Parameters per controller from every ``--params FILE`` (see :func:`load_params`)."""
    from pumactl.params_file import load_params

    out: dict[str, dict[str, Any]] = {}
    for path in getattr(args, "params", None) or []:
        try:
            target, values = load_params(path, controllers)
        except ValueError as exc:
            raise _usage(args, f"--params: {one_line(exc)}") from None
        out.setdefault(target, {}).update(values)
    return out


def _gains(args: argparse.Namespace, controllers: Sequence[str] | None = None
           ) -> dict[str, dict[str, Any]]:
    """Parameters per controller from ``--params`` files and the gain flags.

    The gain flags (``--kp``, ``--kv``, ``--ki``, ``--e-scale``) apply to every selected
    controller that has that parameter; a flag that none of them has is a usage error.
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
            raise _usage(args, f"{flag} applies to controllers with a {key!r} parameter, not "
                               f"{', '.join(controllers)}")
        for c in takers:
            per.setdefault(c, {})[key] = value
    for c, values in per.items():
        try:
            get_controller(c).check_params(values, source="parameters")
        except ValueError as exc:
            raise _usage(args, one_line(exc)) from None
    return per


def _config(args: argparse.Namespace) -> Any:
    """The :class:`RunConfig` of the command's timing, pose and hardware options."""
    from pumactl.config import RunConfig
    from pumactl.hardware import get_hardware

    _check_timing(args)
    try:
        hw = get_hardware(getattr(args, "hardware", None) or "ideal")
    except ValueError as exc:
        raise _usage(args, f"--hardware: {one_line(exc)}") from None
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
        raise _usage(args, msg) from None


def _reference(args: argparse.Namespace, kw: dict[str, Any]) -> dict[str, Any]:
    """The RunConfig fields of --to/--path/--waypoints/--tool/--branch (and checks that they
    do not clash with --q0/--qf); pops q0/qf from ``kw`` where the reference sets them."""
    import numpy as np

    from pumactl import kinematics, references
    from pumactl.model import POSES

    to, path, wp = (getattr(args, n, None) for n in ("to", "path", "waypoints"))
    tool_mm, branch, blend = (getattr(args, n, None) for n in ("tool", "branch", "blend"))
    given = [f for f, v in (("--to", to), ("--path", path), ("--waypoints", wp)) if v is not None]
    out: dict[str, Any] = {}
    if tool_mm is not None:
        out["tool_m"] = tuple(np.array(tool_mm) * 1e-3)
    if len(given) > 1:
        raise _usage(args, f"give one of --to, --path and --waypoints, not {' and '.join(given)}")
    if not given:
        for flag, v in (("--branch", branch), ("--blend", blend)):
            if v is not None:
                raise _usage(args, f"{flag} needs --to, --path or --waypoints")
        return out
    for flag, name in (("--qf", "qf"), ("--q0", "q0")):
        if name in kw and (name == "qf" or given[0] == "--path"):
            raise _usage(args, f"{flag} and {given[0]} clash: {given[0]} sets the "
                               f"{'goal' if name == 'qf' else 'start'}")
    q0 = kw.pop("q0", None)
    try:
        if branch is not None:
            branch = kinematics.parse_branch(branch)
        tool = out.get("tool_m")
        if to is not None:
            start = np.array(POSES["qn"] if q0 is None else q0)
            rpy = (np.radians(to[3:]) if len(to) == 6
                   else kinematics.xyz_rpy(kinematics.fkine(start, tool))[1])
            target = kinematics.pose_from_xyz_rpy(np.array(to[:3]) * 1e-3, rpy)
            ref = references.line_to(start, target, kw["duration_s"], tool_m=tool,
                                     branch=branch)
        elif path is not None:
            ref = references.parse_path(path, kw["duration_s"], tool_m=tool, branch=branch)
        else:
            if branch is not None:
                raise _usage(args, "--branch applies to --to and --path, not --waypoints")
            ref = references.MultiSegment(
                q0=np.array(POSES["qz"] if q0 is None else q0),
                waypoints=references.waypoints_from_csv(wp),
                blend_s=references.DEFAULT_BLEND_S if blend is None else blend)
        if blend is not None and wp is None:
            raise _usage(args, "--blend applies to --waypoints only")
    except ValueError as exc:  # IKError is a ValueError
        raise _usage(args, f"{given[0]}: {one_line(exc)}") from None
    out["reference"] = ref
    out["tool_m"] = ref.tool_m if hasattr(ref, "tool_m") else out.get("tool_m", (0, 0, 0))
    return out


def _controller_name(text: str) -> str:
    from pumactl.controllers.registry import BUILTIN, is_plugin_name

    text = text.strip()
    if text in BUILTIN or is_plugin_name(text):
        return text
    raise argparse.ArgumentTypeError(
        f"unknown controller {text!r}; valid: {', '.join(BUILTIN)}, or "
        "package.module:ClassName for your own law")


def _tasks(text: str) -> list[str]:
    from pumactl.tasks import parse_tasks

    try:
        names = parse_tasks(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("tasks: ")) from None
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated tasks, got {text!r}")
    return names


def _controller_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated controllers, got {text!r}")
    return [_controller_name(n) for n in names]


def build_parser() -> argparse.ArgumentParser:
    from pumactl.controllers.registry import BUILTIN, PAPER_CONTROLLERS
    from pumactl.scenarios import SCENARIOS

    CONTROLLERS = {k: v.description for k, v in BUILTIN.items()}  # noqa: N806

    parser = _Parser(
        prog="pumactl",
        description="PUMA 560 (AKB) in MuJoCo: computed-torque and fuzzy-logic control.",
    )
    parser.add_argument("--version", action="version", version=f"pumactl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    ctrl_help = "; ".join(f"{k}: {v}" for k, v in CONTROLLERS.items())
    p = sub.add_parser(
        "simulate", help="run one controller in one scenario",
        description="Run one closed-loop simulation and report its metrics. "
                    "Errors are e = q_d - q [rad].",
    )
    p.add_argument("--controller", type=_controller_name, default="pd", metavar="NAME",
                   help=f"controller (default pd). {ctrl_help}; or "
                        "package.module:ClassName for your own OuterLoopLaw or TorqueLaw "
                        "(its keyword parameters through --params)")
    p.add_argument("--scenario", choices=list(SCENARIOS), default="nominal", metavar="NAME",
                   help="what the plant carries and what disturbs it (default nominal); one "
                        f"of: {', '.join(SCENARIOS)}")
    _add_timing(p)
    _add_scenario_options(p)
    _add_gains(p)
    _add_params(p)
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="write the log (run.npz, run.csv), its metadata (run.json), a "
                        "tracking/error figure and index.html (a page with the run in 3D, "
                        "its scripts in replay/) here")
    p.add_argument("--decimate", type=int, default=1, metavar="K",
                   help="keep every K-th sample in run.npz and run.csv (default 1: all; the "
                        "metrics always use every sample)")
    p.add_argument("--video", action="store_true",
                   help="also write an MP4 of the run (with a ghost arm at the reference) "
                        "to --out")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing files in --out (default: refuse)")
    p.add_argument("--json", action="store_true",
                   help="print exactly one JSON object (settings, params, metrics) on stdout")
    p.set_defaults(func=cmd_simulate)

    def _list(valid: Sequence[str], kind: str):
        def parse(text: str) -> list[str]:
            names = [n.strip() for n in text.split(",") if n.strip()]
            bad = [n for n in names if n not in valid]
            if not names or bad:
                raise argparse.ArgumentTypeError(
                    f"unknown {kind} {(bad or [text])[0]!r}; valid: {', '.join(valid)}")
            return names
        return parse

    p = sub.add_parser(
        "bench", help="the controller x scenario matrix: tables and a bar chart",
        description="Run every controller in every scenario; write results.csv, "
                    "results.json, results.md, rms_error_bars.png and index.html (the report "
                    "for a browser) to --out.",
    )
    p.add_argument("--controllers", type=_controller_list,
                   default=list(PAPER_CONTROLLERS), metavar="A,B",
                   help=f"comma-separated controllers (default {','.join(PAPER_CONTROLLERS)}; "
                        f"all built-in: {','.join(CONTROLLERS)}; or package.module:Class)")
    from pumactl.scenarios import PAPER_SCENARIOS

    p.add_argument("--scenarios", type=_list(list(SCENARIOS), "scenario"),
                   default=list(PAPER_SCENARIOS), metavar="A,B",
                   help="comma-separated scenarios (default the paper's four: "
                        f"{','.join(PAPER_SCENARIOS)}; all: {','.join(SCENARIOS)})")
    _add_timing(p)
    _add_scenario_options(p)
    _add_gains(p)
    _add_params(p)
    p.add_argument("--out", type=Path, default=Path("out/bench"), metavar="DIR",
                   help="output directory (default out/bench)")
    p.add_argument("--overwrite", action="store_true", help="replace existing files in --out")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object {\"rows\": [...], \"files\": {...}} on stdout")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser(
        "reproduce", help="regenerate everything the paper shows (figures, tables, video)",
        description="Run PD-CTC, PID-CTC and FLC in the paper's four scenarios and write "
                    "every figure, the rule table, the disturbance computation, the metrics "
                    "table, a verdict and a comparison video, linked from DIR/index.md and "
                    "DIR/index.html (a self-contained page for a browser).",
    )
    p.add_argument("--out", type=Path, default=Path("out/paper"), metavar="DIR",
                   help="output directory (default out/paper)")
    _add_move(p, ", as in the paper")
    p.add_argument("--no-video", action="store_true",
                   help="skip the comparison video (the slowest part; rendered by one "
                        "process per core while the figures are drawn)")
    p.add_argument("--with", dest="extra", type=_controller_name, action="append",
                   metavar="NAME", default=[],
                   help="also run this controller (fpid, or package.module:ClassName) and draw "
                        "it in the comparison figures and the results table; may be repeated")
    _add_hardware(p)
    _add_params(p)
    p.add_argument("--overwrite", action="store_true", help="replace existing files in --out")
    p.set_defaults(func=cmd_reproduce, dt=0.001, control_every=1)

    p = sub.add_parser(
        "video", help="an MP4 of a run (or of all three controllers side by side)",
        description="Simulate and render an MP4 with a translucent ghost arm at the "
                    "reference pose and an overlay (time, controller, scenario, error).",
    )
    p.add_argument("--controller", type=_controller_name, default="pd", metavar="NAME",
                   help="controller to show (default pd; see simulate --help); ignored with "
                        "--compare")
    p.add_argument("--compare", action="store_true",
                   help="render PD-CTC, PID-CTC and FLC side by side")
    p.add_argument("--scenario", choices=list(SCENARIOS), default="disturbance+payload",
                   metavar="NAME", help="scenario (default disturbance+payload)")
    _add_timing(p)
    _add_scenario_options(p)
    _add_gains(p)
    _add_params(p)
    from pumactl.frames import VideoOptions  # the video's defaults, without OpenGL

    video = VideoOptions()
    p.add_argument("--camera", default=video.camera,
                   help="camera: wide, side, wrist (a close-up following the wrist) or free "
                        f"(default {video.camera}); framed to the run's own motion so the whole "
                        "arm, the reference ghost and the payload stay in view below the text "
                        "band")
    p.add_argument("--inset", choices=["wrist"],
                   help="add a close-up of the wrist (joint 5, the payload) in the top-right "
                        "corner of each panel")
    p.add_argument("--fixed-camera", action="store_true",
                   help="use the model's camera as it is instead of framing it to the run")
    p.add_argument("--width", type=int, default=video.width, metavar="PX",
                   help=f"frame (panel) width [px], even (default {video.width})")
    p.add_argument("--height", type=int, default=video.height, metavar="PX",
                   help=f"frame (panel) height [px], even (default {video.height})")
    p.add_argument("--fps", type=float, default=float(video.fps),
                   help=f"frames per second (default {video.fps:g})")
    p.add_argument("--no-shadows", action="store_true",
                   help="turn shadows off (about twice as fast in software rendering)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="output MP4 (default out/compare_SCENARIO.mp4 with --compare, else "
                        "out/CONTROLLER_SCENARIO.mp4)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing file")
    p.set_defaults(func=cmd_video)

    from pumactl.viewer import KEYS

    keys = "; ".join(f"{name}: {what}" for name, what in KEYS.values())
    p = sub.add_parser(
        "view", help="watch the closed loop live in MuJoCo's viewer (or replay a run)",
        description="Open MuJoCo's interactive viewer and run the closed loop live at real "
                    "time (or --rate), with the translucent reference arm and a text panel "
                    "(time, controller, scenario, disturbance, payload, errors in degrees). "
                    f"Keys: {keys}. (C, F and P also flip MuJoCo's contact visualisation "
                    "flags, which show nothing here.) --replay FILE.npz plays a run saved by "
                    "pumactl simulate --out. Needs a display (or xvfb-run). The bare model "
                    "opens in MuJoCo's own viewer with: python -m mujoco.viewer "
                    "--mjcf=assets/scene.xml",
    )
    p.add_argument("--controller", type=_controller_name, default="pd", metavar="NAME",
                   help=f"controller to start with (default pd; C switches to the next "
                        f"built-in). {ctrl_help}; or package.module:ClassName for your own "
                        "OuterLoopLaw or TorqueLaw")
    p.add_argument("--scenario", choices=list(SCENARIOS), default="disturbance+payload",
                   metavar="NAME",
                   help="what the plant carries and what disturbs it at the start (default "
                        "disturbance+payload; F and P toggle); one of: "
                        f"{', '.join(SCENARIOS)}")
    _add_timing(p)
    _add_scenario_options(p)
    _add_gains(p)
    _add_params(p)
    p.add_argument("--rate", type=float, default=1.0, metavar="X",
                   help="simulated seconds per wall-clock second, (0, 100] (default 1: real "
                        "time)")
    p.add_argument("--replay", type=Path, metavar="FILE.npz",
                   help="play a saved run (run.npz of pumactl simulate --out) instead")
    p.add_argument("--once", action="store_true",
                   help="close the window when the run (or the replay) reaches its end")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser(
        "surface", help="the FLC control surface and its membership functions",
        description="Draw the fuzzy controller's control surface (3-D and heat map) and "
                    "membership functions on the normalised universes.",
    )
    p.add_argument("--rules", choices=["paper", "diagonal"], default="paper",
                   help="rule table: the paper's Table 1 or the PD-like diagonal table "
                        "(default paper)")
    p.add_argument("--out", type=Path, default=Path("out/surface"), metavar="DIR",
                   help="output directory (default out/surface)")
    p.add_argument("--overwrite", action="store_true", help="replace existing files in --out")
    p.set_defaults(func=cmd_surface)

    from pumactl.sweep import SAMPLE_FIELDS

    p = sub.add_parser(
        "sweep", help="many runs over payload, disturbance, model error and gains",
        description="Run a grid (or a seeded random sample) of scenarios for each "
                    "controller; append one row per run to DIR/sweep.csv (an interrupted "
                    "sweep resumes where it stopped: finished runs are never redone or "
                    "lost) and draw heat maps of a metric over two axes per controller.",
    )
    p.add_argument("--controllers", type=_controller_list,
                   default=list(PAPER_CONTROLLERS), metavar="A,B",
                   help=f"comma-separated controllers (default {','.join(PAPER_CONTROLLERS)}; "
                        f"all built-in: {','.join(CONTROLLERS)}; or package.module:Class)")
    axes = p.add_argument_group(
        "grid axes", "comma-separated values; the grid is their cartesian product")
    axes.add_argument("--payload-kg", type=_values, default=[0, 2, 4, 6, 8, 10], metavar="LIST",
                      help="payload mass on link 6 at [0,0,0.1] m [kg], 0..10 "
                           "(default 0,2,4,6,8,10)")
    axes.add_argument("--disturbance-scale", type=_values, default=[0, 0.1, 0.2, 0.3, 0.4, 0.5],
                      metavar="LIST",
                      help="constant joint torque as a fraction of the move's peak torque, "
                           "0..0.5; 0.1 is the paper's tau_d (default 0,0.1,...,0.5)")
    axes.add_argument("--mass-error", type=_values, default=[0.0], metavar="LIST",
                      help="nominal-model mass/inertia error, -0.2..0.2 (0.2: the controller "
                           "believes the links 20%% heavier) (default 0)")
    axes.add_argument("--gain-scale", type=_values, default=[1.0], metavar="LIST",
                      help="factor on every default gain, 0.1..10 (default 1)")
    axes.add_argument("--noise-scale", type=_values, default=[0.0], metavar="LIST",
                      help="seeded 5 Hz band-limited torque noise, RMS as a fraction of peak "
                           "torque, 0..0.5 (default 0)")
    _add_gains(p)
    _add_params(p)
    p.add_argument("--random", type=int, metavar="N",
                   help="instead of the grid, N seeded random samples with every axis drawn "
                        "uniformly in the range of its LIST (min..max)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random sample (default 0)")
    _add_timing(p)
    _add_execution(p, "batch: many runs in lockstep on mujoco.batch, every core, the "
                      "fastest; process: a local pool on every core; serial; ray: a Ray "
                      "cluster, chunks of runs per task (pip install 'pumactl[ray]')",
                   ray_address=True)
    p.add_argument("--x", default="payload_kg", choices=list(SAMPLE_FIELDS),
                   help="heat-map x axis (default payload_kg)")
    p.add_argument("--y", default="disturbance_scale", choices=list(SAMPLE_FIELDS),
                   help="heat-map y axis (default disturbance_scale)")
    p.add_argument("--metric", default="rms_error_rad",
                   help="heat-map metric, a column of sweep.csv (default rms_error_rad)")
    p.add_argument("--out", type=Path, default=Path("out/sweep"), metavar="DIR",
                   help="output directory (default out/sweep); sweep.csv there is resumed, "
                        "the heat maps are drawn from it")
    p.add_argument("--overwrite", action="store_true",
                   help="replace heat maps and index.html in --out drawn by a sweep with "
                        "other settings (default: refuse; a rerun of the same sweep resumes "
                        "and redraws them; sweep.csv is always resumed, never replaced)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object {\"csv\", \"rows\", \"heatmaps\", \"html\"} on "
                        "stdout")
    p.set_defaults(func=cmd_sweep)

    from pumactl.constraints import CHATTER_SHARE, DAMPING_MIN, SATURATION_BOUND
    from pumactl.gain_structure import GAIN_STRUCTURES
    from pumactl.tune import DEFAULT_BATCH, TPE_MAX_PARAMS, TRIALS_BASE, TRIALS_PER_PARAM

    p = sub.add_parser(
        "tune", help="tune one controller's parameters with Optuna (resumable)",
        description="Tune the parameters the registry declares tunable for a controller "
                    "(log scale, within the declared bounds; --gains: one value for all "
                    "joints, one per group arm j1-j3 / wrist j4-j6, or one per joint) with "
                    f"Optuna (TPE up to {TPE_MAX_PARAMS} search parameters, CMA-ES above), to "
                    "minimise the mean over the training scenarios of the overall RMS "
                    "tracking error [rad], subject to: no divergence, each joint's torque "
                    "chatter <= --chatter-share of its torque limit, damping ratio of the "
                    "linearised nominal loop >= --damping-min, saturation <= "
                    "--saturation-bound. Trial 0 is the default parameters. The study is kept "
                    "in DIR/study.log and every run in DIR/runs.csv: rerunning the same command "
                    "resumes a killed tune and ends with the same result. Writes "
                    "best_params.json (says whether the search converged and whether a value "
                    "sits near a bound), trials.csv and convergence.png to DIR.",
    )
    p.add_argument("--controller", type=_controller_name, required=True, metavar="NAME",
                   help="controller to tune: " + ", ".join(CONTROLLERS) +
                        ", or package.module:ClassName with a 'tunable' attribute")
    p.add_argument("--gains", choices=list(GAIN_STRUCTURES), default="scalar",
                   help="gain structure (default scalar: one value per tunable for all "
                        "joints; groups: arm and wrist; joint: one per joint)")
    p.add_argument("--train", default="paper", metavar="paper|random:N",
                   help="training set: paper (the --scenarios, default the paper's four) or "
                        "random:N (N scenarios drawn like the study's test set, seeds "
                        "disjoint from it; random:N+paper adds the paper's four)")
    p.add_argument("--trials", type=int, metavar="N",
                   help=f"completed trials, >= 1 (trial 0 is the defaults; default "
                        f"{TRIALS_BASE} + {TRIALS_PER_PARAM} per search parameter)")
    p.add_argument("--sampler", choices=["auto", "tpe", "cmaes"], default="auto",
                   help=f"search (default auto: tpe up to {TPE_MAX_PARAMS} search "
                        "parameters, cmaes above)")
    p.add_argument("--seed", type=int, default=0, help="seed of the search (default 0)")
    p.add_argument("--start-from", type=Path, action="append", metavar="FILE.json",
                   dest="start_from", default=[],
                   help="parameters (a best_params.json, e.g. of a --gains scalar tune, or a "
                        "plain {param: value} file) evaluated as an extra trial after the "
                        "search, projected onto --gains; counts for the best, does not steer "
                        "the search (repeatable)")
    p.add_argument("--scenarios", type=_list(["nominal", "disturbance", "payload",
                                              "disturbance+payload", "step", "sine"],
                                             "scenario"),
                   default=list(PAPER_SCENARIOS), metavar="A,B",
                   help="training scenarios of --train paper (default the paper's four: "
                        f"{','.join(PAPER_SCENARIOS)}; also step, sine)")
    _add_move(p)
    from pumactl.hardware import HARDWARE

    p.add_argument("--hardware", default="puma", metavar="NAME|FILE.json",
                   help=f"hardware profile of the training runs: {', '.join(HARDWARE)} or a "
                        "JSON file (default puma: with ideal hardware only the parameter "
                        "bounds limit the gains)")
    p.add_argument("--chatter-share", type=_bound_or_off, default=CHATTER_SHARE, metavar="F",
                   help="largest torque chatter of any joint in any training run as a fraction "
                        f"of that joint's torque limit (default {CHATTER_SHARE:g}; off: none)")
    p.add_argument("--chatter-bound", type=_bound_or_off, default=None, metavar="NM",
                   help="largest overall RMS torque chatter of any training run [N·m] (the "
                        "first study's bound, 1; default off)")
    p.add_argument("--damping-min", type=_bound_or_off, default=DAMPING_MIN, metavar="Z",
                   help="smallest damping ratio of the linearised nominal loop (default "
                        f"{DAMPING_MIN:g}; off: none)")
    p.add_argument("--saturation-bound", type=float, default=SATURATION_BOUND, metavar="F",
                   help="largest share of samples at a torque limit in any training run "
                        f"(default {SATURATION_BOUND:g})")
    p.add_argument("--batch", type=int, default=DEFAULT_BATCH, metavar="K",
                   help=f"TPE trials proposed per round, run together (default "
                        f"{DEFAULT_BATCH}; CMA-ES rounds are its generations)")
    _add_execution(p, "batch runs each round's runs in lockstep; see sweep --help")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default out/tune_CONTROLLER; an existing tune with "
                        "the same settings resumes)")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh when DIR holds a tune with other settings")
    p.add_argument("--json", action="store_true",
                   help="print best_params.json's content as one JSON object")
    p.set_defaults(func=cmd_tune)

    from pumactl.study import FULL, QUICK, STUDY_CONTROLLERS

    p = sub.add_parser(
        "study", help="the whole experiment: tune every controller, test on held-out "
                      "scenarios, report",
        description="Tune pd, pid, flc, fpid and the laws built for load and disturbance (smc, "
                    "adaptive, pbc, dob) with the same budget rule, seed, training set "
                    "and constraints (puma hardware) for each --gains structure, evaluate the "
                    "tuned and the default parameters on a held-out Monte-Carlo test set "
                    "(seeds disjoint from training; every run checked against the "
                    "constraints), and write study.json, index.md, index.html and figures to "
                    "DIR: medians, 90th percentiles, gross failures, constraint violations, "
                    "pairwise win rates with Holm-adjusted Wilson intervals and median error "
                    "ratios, results by scenario class, a verdict and leaderboard.html (the laws "
                    "ranked by held-out median, with compute time per step). Resumable: rerun the "
                    "same command.",
    )
    p.add_argument("--out", type=Path, default=Path("out/study"), metavar="DIR",
                   help="output directory (default out/study)")
    p.add_argument("--quick", action="store_true",
                   help=f"smoke-run budget ({QUICK['trials_base']} + "
                        f"{QUICK['trials_per_param']} trials per search parameter, "
                        f"{QUICK['test_size']} test scenarios, {QUICK['train']} training; "
                        f"default {FULL['trials_base']} + {FULL['trials_per_param']}, "
                        f"{FULL['test_size']}, {FULL['train']})")
    p.add_argument("--gains", type=_list(list(GAIN_STRUCTURES), "gain structure"),
                   default=["groups"], metavar="A,B",
                   help="gain structures to study, comma-separated (default groups; also "
                        "scalar, joint)")
    p.add_argument("--train", metavar="paper|random:N",
                   help=f"training set (default {FULL['train']}; --quick {QUICK['train']})")
    p.add_argument("--controllers", type=_controller_list, default=list(STUDY_CONTROLLERS),
                   metavar="A,B", help="controllers to compare (default "
                                       f"{','.join(STUDY_CONTROLLERS)})")
    p.add_argument("--trials", type=int, metavar="N", help="trials per controller")
    p.add_argument("--test-size", type=int, metavar="N", help="held-out test scenarios")
    p.add_argument("--seed", type=int, default=0, help="seed of tunes and test set (default 0)")
    p.add_argument("--chatter-share", type=_bound_or_off, default=CHATTER_SHARE, metavar="F",
                   help=f"as for tune (default {CHATTER_SHARE:g})")
    p.add_argument("--chatter-bound", type=_bound_or_off, default=None, metavar="NM",
                   help="as for tune (default off)")
    p.add_argument("--damping-min", type=_bound_or_off, default=DAMPING_MIN, metavar="Z",
                   help=f"as for tune (default {DAMPING_MIN:g})")
    p.add_argument("--saturation-bound", type=float, default=SATURATION_BOUND, metavar="F",
                   help=f"as for tune (default {SATURATION_BOUND:g})")
    p.add_argument("--tasks", type=_tasks, default=[], metavar="A,B",
                   help="also run every law, default and tuned, on these tool-space tasks on "
                        "puma hardware and report its tool errors (mm, deg): pick-and-place "
                        "(a 2 kg payload held from the grasp to the release), circle-at-speed "
                        "(default none)")
    _add_move(p)
    _add_execution(p)
    p.add_argument("--overwrite", action="store_true",
                   help="replace a study (and its tunes) done in DIR with another budget or "
                        "other settings (default: refuse; the same command resumes)")
    p.add_argument("--json", action="store_true", help="print study.json's content")
    p.set_defaults(func=cmd_study)

    p = sub.add_parser(
        "perf", help="speed benchmark: the loop against MuJoCo's own cost",
        description="Measure µs per control step of a bare mj_step loop, mj_step + "
                    "mj_inverse, the library's loop with each controller, the fuzzy engine "
                    "against scikit-fuzzy, and offscreen rendering; print the table with the "
                    "machine and whether each target is met (same as scripts/perf.py).",
    )
    p.add_argument("--quick", action="store_true",
                   help="fewer repeats (a rough look in a few seconds)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--out", type=Path, metavar="FILE",
                   help="also write the JSON report to FILE (refused if it exists unless "
                        "--overwrite)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.set_defaults(func=cmd_perf)
    return parser


def cmd_simulate(args: argparse.Namespace) -> int:
    from pumactl.io import prepare_output_dir
    from pumactl.sim.serial import simulate

    args.controller = _controller(args, args.controller)
    config = _config(args)
    gains = _gains(args).get(args.controller, {})
    if args.video and args.out is None:
        raise UsageError("pumactl simulate: --video needs --out DIR")
    if args.decimate < 1:
        raise _usage(args, f"--decimate must be an integer >= 1, got {args.decimate}")
    if args.decimate > 1 and args.out is None:
        raise _usage(args, "--decimate needs --out DIR (it thins the saved log)")
    scenario = _scenario(args, args.scenario)
    from pumactl.replay import OUTPUT_NAMES as REPLAY_FILES

    outputs = ["run.npz", "run.csv", "run.json", "tracking.png", "tool_path.png",
               "signals.png", "index.html", *REPLAY_FILES] + (["run.mp4"] if args.video else [])
    if args.out is not None:
        # what the run's outputs need, checked before the run, not after it
        _check_writable_dir(args.out, "simulate", "--out")
        if args.video:
            _check_can_render(args)
        prepare_output_dir(args.out, outputs, overwrite=args.overwrite)
    progress = None if args.json else _progress_bar("simulate")
    try:
        result = simulate(args.controller, scenario, config, gains=gains,
                          progress=progress)
    finally:
        if progress is not None:
            progress.close()
    files: dict[str, str] = {}
    if args.out is not None:
        saved = result.decimate(args.decimate)
        files["npz"] = str(saved.save_npz(args.out / "run.npz"))
        files["csv"] = str(saved.save_csv(args.out / "run.csv"))
        files["meta"] = str(_write_run_meta(args.out / "run.json", result, args))
        files.update(_simulate_extras(result, args))
    report = result.report()
    if files:
        report["files"] = files
    if args.json:
        _print_json(args, report)
    else:
        print(metrics_table(report))
        for kind, path in files.items():
            print(f"wrote {kind}: {path}")
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    from pumactl.io import prepare_output_dir
    from pumactl.matrix import (
        MATRIX_FILES,
        bench_report,
        rows_to_markdown,
        run_matrix,
        tool_rows_to_markdown,
        write_matrix,
    )

    args.controllers = [_controller(args, c, "--controllers") for c in args.controllers]
    config = _config(args)
    params = _gains(args, args.controllers)
    from pumactl.replay import OUTPUT_NAMES as REPLAY_FILES

    prepare_output_dir(args.out, [*MATRIX_FILES, "index.html", *REPLAY_FILES],
                       overwrite=args.overwrite)
    total = len(args.controllers) * len(args.scenarios)
    bar = _run_bar("bench", total, disable=args.json)
    runs: list[Any] = []  # for the 3D replay
    try:
        rows = run_matrix(args.controllers, [_scenario(args, s) for s in args.scenarios],
                          config, params=params,
                          progress=lambda done, n, label: bar.update_to(done, label),
                          on_result=runs.append)
    finally:
        bar.close()
    files = {k: str(v) for k, v in write_matrix(rows, args.out, overwrite=True).items()}
    files["html"] = str(bench_report(args.out, rows, runs=runs, command=args.argv))
    if args.json:
        _print_json(args, {"rows": rows, "files": files})
    else:
        print(rows_to_markdown(rows), end="")
        print("\nErrors at the tool:\n" + tool_rows_to_markdown(rows), end="")
        for kind, path in files.items():
            print(f"wrote {kind}: {path}")
    return EXIT_OK


def cmd_reproduce(args: argparse.Namespace) -> int:
    from pumactl.controllers.registry import PAPER_CONTROLLERS
    from pumactl.reproduce import reproduce

    config = _config(args)
    extra = [_controller(args, c, "--with") for c in args.extra]
    params = _gains(args, [*PAPER_CONTROLLERS, *extra])
    info = reproduce(args.out, duration_s=args.duration, hold_s=args.hold,
                     hardware=config.hardware, controller_params=params, extra=extra,
                     video=not args.no_video, overwrite=args.overwrite, command=args.argv,
                     progress=lambda msg: print(f"pumactl reproduce: {msg}", file=sys.stderr))
    print(info["verdict"])
    print(f"wrote {len(info['files'])} files; open {info['out'] / 'index.html'} in a browser "
          f"(or read {info['out'] / 'index.md'})")
    return EXIT_OK


def cmd_video(args: argparse.Namespace) -> int:
    from pumactl.controllers.registry import PAPER_CONTROLLERS, label
    from pumactl.sim.serial import simulate

    config = _config(args)
    controllers = list(PAPER_CONTROLLERS) if args.compare else \
        [_controller(args, args.controller)]
    params = _gains(args, controllers)
    if args.out is None:  # a name that says what the video shows
        args.out = Path("out") / video_name(controllers[0], args.scenario, args.compare)
    if args.out.suffix.lower() not in (".mp4", ".mov", ".mkv"):
        raise UsageError(f"pumactl video: --out must end in .mp4, .mov or .mkv, got {args.out}")
    for opt, value in (("--width", args.width), ("--height", args.height)):
        if value <= 0 or value % 2:
            raise UsageError(f"pumactl video: {opt} must be a positive even number of "
                             f"pixels, got {value}")
    if not (args.fps >= 1 and args.fps <= 240):
        raise UsageError(f"pumactl video: --fps must be in [1, 240] frames/s, got {args.fps}")
    if args.camera not in ("wide", "side", "wrist", "free"):  # before the runs, not after
        raise UsageError(f"pumactl video: --camera must be wide, side, wrist or free, got "
                         f"{args.camera!r}")
    _check_writable_dir(args.out.parent, "video", "--out")
    if args.out.exists() and not args.overwrite:
        from pumactl.io import OutputExistsError

        raise OutputExistsError(f"{args.out} already exists; pass --overwrite or choose "
                                "another --out")
    _check_can_render(args)
    from pumactl import render

    scenario = _scenario(args, args.scenario)
    def say(msg: str) -> None:  # one line per slow stage; the frames get a bar on a terminal
        print(f"pumactl video: {msg}", file=sys.stderr, flush=True)

    say(f"simulating {', '.join(label(c) for c in controllers)} in {args.scenario}")
    runs = [simulate(c, scenario, config, gains=params.get(c)) for c in controllers]
    n_frames = len(render.frame_times(runs[0].time_s, args.fps))
    say(f"rendering {n_frames} frames of {len(runs)} panel{'s' if len(runs) > 1 else ''} "
        f"({args.width} × {args.height} px each) into {args.out}")
    options = render.VideoOptions(fps=args.fps, width=args.width, height=args.height,
                                  camera=args.camera, shadows=not args.no_shadows,
                                  inset=args.inset, framing=not args.fixed_camera)
    if args.compare:
        path = render.render_comparison_video(args.out, runs, options,
                                              overwrite=args.overwrite, progress=True)
    else:
        r = runs[0]
        path = render.render_run_video(args.out, r.time_s, r.q, r.q_d,
                                       controller=label(r.controller),
                                       scenario=r.scenario_name, tool_m=r.tool_m,
                                       options=options,
                                       overwrite=args.overwrite, progress=True)
    print(f"wrote video: {path}")
    return EXIT_OK


def video_name(controller: str, scenario: str, compare: bool) -> str:
    """``pumactl video``'s default file name: ``compare_SCENARIO.mp4`` or
    ``CONTROLLER_SCENARIO.mp4`` (characters other than letters, digits, ``.+-`` become
    ``_``, e.g. for ``package.module:ClassName``)."""
    stem = f"compare_{scenario}" if compare else f"{controller}_{scenario}"
    return re.sub(r"[^\w.+-]", "_", stem) + ".mp4"


def cmd_view(args: argparse.Namespace) -> int:
    import math

    from pumactl import viewer
    from pumactl.controllers.registry import BUILTIN

    config = _config(args)
    if not (math.isfinite(args.rate) and 0.0 < args.rate <= viewer.MAX_RATE):
        raise _usage(args, f"--rate must be in (0, {viewer.MAX_RATE:g}] simulated seconds per "
                           f"wall second, got {args.rate}")
    if args.replay is not None:
        from pumactl.sim.result import SimResult

        if not args.replay.is_file():
            raise _usage(args, f"--replay {args.replay}: no such file")
        try:
            result = SimResult.load_npz(args.replay)
        except ValueError as exc:  # ours, but damaged: wrong shapes, NaN angles
            raise _usage(args, f"--replay: {one_line(exc)}") from None
        except Exception as exc:  # not an npz of ours: zipfile, KeyError, ...
            raise _usage(args, f"--replay {args.replay} is not a run saved by pumactl "
                               f"simulate --out ({type(exc).__name__})") from None
        viewer.replay(result, rate=args.rate, once=args.once)
        return EXIT_OK
    # the gain flags go to every controller C can switch to that has the parameter
    controller = _controller(args, args.controller)
    gains = _gains(args, list(BUILTIN) + ([] if controller in BUILTIN else [controller]))
    loop = viewer.LiveLoop(controller, _scenario(args, args.scenario),
                           duration_s=config.duration_s, hold_s=config.hold_s,
                           dt_s=config.dt_s, control_every=config.control_every, gains=gains,
                           q0=config.q0, qf=config.qf, hardware=config.hardware,
                           reference=config.reference)
    viewer.run_live(loop, rate=args.rate, once=args.once)
    return EXIT_OK


def cmd_surface(args: argparse.Namespace) -> int:
    import numpy as np

    from pumactl import plots
    from pumactl.controllers import fuzzy
    from pumactl.io import prepare_output_dir
    from pumactl.reproduce import plot_flc_slices

    # the same names as pumactl reproduce gives the same figures
    names = ["flc_surface.png", "membership_functions.png", "table1_rules.png",
             "flc_surface_slices.png"]
    out = prepare_output_dir(args.out, names, overwrite=args.overwrite)
    table = fuzzy.PAPER_RULE_TABLE if args.rules == "paper" else fuzzy.DIAGONAL_RULE_TABLE
    grid = np.linspace(-1.0, 1.0, 81)
    law = fuzzy.FuzzyLaw.matching_pd(rule_table=table)
    fx, fy = law.surface_slopes
    written = [
        plots.plot_control_surface(
            grid, grid, fuzzy.control_surface(grid, grid, table), out / names[0],
            f"FLC control surface ({args.rules} rule table; slopes at 0: "
            f"f_x = {fx:.4f}, f_y = {fy:.4f})", units=("", "", ""), overwrite=True),
        plots.plot_membership_functions(
            *fuzzy.membership_functions(), out / names[1],
            "Membership functions of e, Δe and u (normalised)", "normalised value",
            overwrite=True),
        plots.plot_rule_table(table, out / names[2], title=f"FLC rule base ({args.rules})",
                              overwrite=True),
        plot_flc_slices(out / names[3], table, args.rules),
    ]
    for path in written:
        print(f"wrote {path}")
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    from pumactl import sweep

    # load user laws first: the map names below are built from the registry
    args.controllers = [_controller(args, c, "--controllers") for c in args.controllers]
    _check_timing(args)
    if args.dt != sweep.DT_S or args.control_every != 1:
        raise UsageError("pumactl sweep: every sweep run uses dt = 0.001 s and control every "
                         "step; --dt and --control-every are not sweep options")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"pumactl sweep: --workers must be >= 1, got {args.workers}")
    if args.x == args.y:
        raise UsageError(f"pumactl sweep: --x and --y must differ, both are {args.x}")
    if args.metric not in sweep.COLUMNS:
        metrics = [c for c in sweep.COLUMNS if c.endswith(("_rad", "_nm", "_rad_s"))]
        raise UsageError(f"pumactl sweep: unknown --metric {args.metric!r}; valid: "
                         f"{', '.join(metrics[:7])}, ... (any metric column of sweep.csv)")
    if args.address is not None and args.backend != "ray":
        raise UsageError(f"pumactl sweep: --address is for --backend ray, not {args.backend}")
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"pumactl sweep: --out must be a directory, {str(args.out)!r} is a file")
    from pumactl.sweep import outputs

    figure_path = sweep.scatter_path if args.random is not None else sweep.heatmap_path
    maps = [figure_path(args.out, c, x=args.x, y=args.y, metric=args.metric).name
            for c in args.controllers]
    axes = {"payload_kg": args.payload_kg, "disturbance_scale": args.disturbance_scale,
            "mass_error": args.mass_error, "gain_scale": args.gain_scale,
            "noise_scale": args.noise_scale}
    if args.random is not None:
        if args.random < 1:
            raise UsageError(f"pumactl sweep: --random must be >= 1, got {args.random}")
        if args.random > sweep.MAX_RANDOM_SAMPLES:
            raise UsageError(
                f"pumactl sweep: --random {args.random} is more than "
                f"{sweep.MAX_RANDOM_SAMPLES} samples in one go; sample i does not depend on "
                "N, so grow N in steps (each rerun on the same --out skips what is done)")
        ranges = {k: (min(v), max(v)) for k, v in axes.items()}
        if args.random * len(args.controllers) > 10_000:
            print(f"pumactl sweep: drawing {args.random} samples x {len(args.controllers)} "
                  "controllers and checking them against sweep.csv ...", file=sys.stderr)
        specs = sweep.random_sample(args.random, args.controllers, ranges, seed=args.seed,
                                    duration_s=args.duration, hold_s=args.hold)
    else:
        specs = sweep.grid(args.controllers, **axes, seed=args.seed,
                           duration_s=args.duration, hold_s=args.hold)
    specs = _with_hardware_and_params(args, specs)
    kind = "scatter plot" if args.random is not None else "heat map"
    # the figures and the page are this sweep's: a rerun of it (a resume) redraws them,
    # another sweep refuses to replace them without --overwrite
    settings = outputs.settings_of([s.key() for s in specs], x=args.x, y=args.y,
                                   metric=args.metric, figure=kind, figures=maps)
    outputs.check_outputs(args.out, settings, overwrite=args.overwrite)
    csv_path = args.out / "sweep.csv"
    rows = sweep.run_sweep(specs, csv_path, backend=args.backend, workers=args.workers,
                           address=args.address, progress=not args.json)
    draw = sweep.write_scatters if args.random is not None else sweep.write_heatmaps
    drawn = draw(rows, args.out, x=args.x, y=args.y, metric=args.metric, overwrite=True,
                 controllers=args.controllers)
    outputs.record_drawn(args.out, settings, drawn)
    page = outputs.sweep_report(args.out, rows, drawn, controllers=args.controllers,
                                metric=args.metric, kind=kind, command=args.argv)
    heatmaps = [str(p) for p in drawn]
    if args.json:
        _print_json(args, {"csv": str(csv_path), "rows": len(rows), "heatmaps": heatmaps,
                           "html": str(page)})
    else:
        print(f"{len(specs)} runs in {csv_path} ({len(rows)} rows)")
        for path in heatmaps:
            print(f"wrote {kind}: {path}")
        print(f"wrote page: {page}")
    return EXIT_OK


def _constraints(args: argparse.Namespace) -> Any:
    """The :class:`~pumactl.constraints.Constraints` of the tune/study bound options."""
    from pumactl.constraints import Constraints

    for opt, value in (("--chatter-share", args.chatter_share),
                       ("--chatter-bound", args.chatter_bound),
                       ("--saturation-bound", args.saturation_bound)):
        if value is not None and not (value > 0 and value < float("inf")):
            raise _usage(args, f"{opt} must be a finite number > 0, got {value}")
    if args.damping_min is not None and not (0 <= args.damping_min < float("inf")):
        raise _usage(args, f"--damping-min must be a finite number >= 0, got "
                           f"{args.damping_min}")
    return Constraints(chatter_share=args.chatter_share, damping_min=args.damping_min,
                       saturation=args.saturation_bound, chatter_nm=args.chatter_bound)


def cmd_tune(args: argparse.Namespace) -> int:
    from pumactl.tune import parse_train, tune

    args.controller = _controller(args, args.controller)
    if args.out is None:  # as bench and study have theirs
        args.out = Path("out") / re.sub(r"[^\w.+-]", "_", f"tune_{args.controller}")
    _check_timing(args)
    if args.trials is not None and args.trials < 1:
        raise _usage(args, f"--trials must be >= 1, got {args.trials}")
    if args.seed < 0:
        raise _usage(args, f"--seed must be >= 0, got {args.seed}")
    if args.batch < 1:
        raise _usage(args, f"--batch must be >= 1, got {args.batch}")
    if args.workers is not None and args.workers < 1:
        raise _usage(args, f"--workers must be >= 1, got {args.workers}")
    constraints = _constraints(args)
    try:
        train = parse_train(args.train)
    except ValueError as exc:
        raise _usage(args, f"--train: {one_line(exc)}") from None
    from pumactl.hardware import get_hardware

    try:
        hardware = get_hardware(args.hardware)
    except ValueError as exc:
        raise _usage(args, f"--hardware: {one_line(exc)}") from None
    from pumactl.controllers.registry import get_controller
    from pumactl.gain_structure import expand
    from pumactl.tune import default_trials

    n = args.trials or default_trials(len(expand(get_controller(args.controller).tunable,
                                                 args.gains)))
    from pumactl.params_file import load_params

    starts = []
    for path in args.start_from:
        try:
            starts.append(load_params(path, [args.controller])[1])
        except ValueError as exc:
            raise _usage(args, f"--start-from: {one_line(exc)}") from None
    bar = _run_bar("tune", n, disable=args.json)
    try:
        result = tune(args.controller, trials=n, seed=args.seed, out_dir=args.out,
                      hardware=hardware, train=train, scenarios=args.scenarios,
                      gains=args.gains, constraints=constraints, sampler=args.sampler,
                      duration_s=args.duration, hold_s=args.hold, backend=args.backend,
                      workers=args.workers, batch=args.batch, overwrite=args.overwrite,
                      progress=lambda d, n, b: bar.update_to(d, f"best {math.degrees(b):.4g} deg"),
                      start_from=starts)
    finally:
        bar.close()
    if args.json:
        _print_json(args, result.summary)
    else:
        s = result.summary
        ps = ", ".join(f"{k} = " + (f"{v:.6g}" if not isinstance(v, list) else
                                    "[" + ", ".join(f"{x:.6g}" for x in v) + "]")
                       for k, v in result.params.items())
        extra = len(s["start_points"])
        print(f"{result.controller} ({s['gains']} gains, {s['sampler']}, {s['train']} "
              f"training): best of {s['trials']} trials"
              + (f" and {extra} start point{'s' if extra > 1 else ''}" if extra else "")
              + (" (a start point: the search found nothing better)"
                 if s["best_is_start_point"] else "") + f": {ps}")
        feasible = "yes" if result.feasible else \
            "NO (no trial met the constraints; the least-violating one is reported)"
        # degrees, as the convergence plot; best_params.json keeps radians
        default = f"{math.degrees(result.default_objective):.6g} deg" \
            if result.summary["default_feasible"] else "infeasible"
        print(f"objective (mean RMS error) {math.degrees(result.objective):.6g} deg "
              f"(defaults: {default}); feasible: {feasible}; converged: "
              f"{'yes' if s['converged'] else 'no'}"
              + (f"; near a bound: {', '.join(s['near_bound'])}" if s["near_bound"] else ""))
        if result.summary["best_trial"] == 0:
            print(f"no trial beat the defaults (trial 0): the defaults are reported; more "
                  f"--trials (here {n}) or other --scenarios may find better")
        for kind, path in result.files.items():
            print(f"wrote {kind}: {path}")
    return EXIT_OK


def cmd_study(args: argparse.Namespace) -> int:
    from pumactl.study import study
    from pumactl.tune import parse_train

    _check_timing(args)
    for opt, value in (("--trials", args.trials), ("--test-size", args.test_size)):
        if value is not None and value < 1:
            raise _usage(args, f"{opt} must be >= 1, got {value}")
    if args.seed < 0:
        raise _usage(args, f"--seed must be >= 0, got {args.seed}")
    if args.workers is not None and args.workers < 1:
        raise _usage(args, f"--workers must be >= 1, got {args.workers}")
    constraints = _constraints(args)
    if args.train is not None:
        try:
            parse_train(args.train)
        except ValueError as exc:
            raise _usage(args, f"--train: {one_line(exc)}") from None
    data = study(args.out, quick=args.quick, trials=args.trials, test_size=args.test_size,
                 seed=args.seed, gains=args.gains, train=args.train,
                 controllers=args.controllers, constraints=constraints,
                 duration_s=args.duration, hold_s=args.hold,
                 backend=args.backend, workers=args.workers, overwrite=args.overwrite,
                 tasks=args.tasks, progress=None if args.json else
                 (lambda msg: print(f"pumactl study: {msg}", file=sys.stderr)))
    if args.json:
        _print_json(args, data)
    else:
        print(data["verdict"])
        print(f"wrote {args.out / 'study.json'}; open {args.out / 'index.html'} in a browser "
              f"(or read {args.out / 'index.md'}) ({data['wall_time_s']:.0f} s)")
    return EXIT_OK


def _with_hardware_and_params(args: argparse.Namespace, specs: list[Any]) -> list[Any]:
    """The sweep's specs on ``--hardware`` with the ``--params``/gain-flag base parameters
    (which ``gain_scale`` then multiplies)."""
    import dataclasses

    from pumactl.hardware import get_hardware

    try:
        hw = get_hardware(args.hardware)
    except ValueError as exc:
        raise _usage(args, f"--hardware: {one_line(exc)}") from None
    per = _gains(args, args.controllers)
    if hw == get_hardware("ideal") and not per:
        return specs
    return [dataclasses.replace(s, hardware=hw, params=per.get(s.controller, {}))
            for s in specs]


def cmd_perf(args: argparse.Namespace) -> int:
    from pumactl import perf
    from pumactl.io import OutputExistsError, atomic_write_text, json_text

    if args.out is not None and args.out.is_dir():
        raise UsageError(f"pumactl perf: --out must be a file, {str(args.out)!r} is a directory")
    if args.out is not None and args.out.exists() and not args.overwrite:
        raise OutputExistsError(f"{args.out} already exists; pass --overwrite or choose "
                                "another --out")
    if args.out is not None:
        _check_writable_dir(args.out.parent, "perf", "--out")
    report = perf.run_perf(quick=args.quick,
                           progress=None if args.json else perf.show_progress)
    if args.out is not None:
        atomic_write_text(args.out, json_text(report, indent=1))
    if args.json:
        _print_json(args, report)
    else:
        print(perf.format_table(report))
    return EXIT_OK


def _check_can_render(args: argparse.Namespace) -> None:
    """An OpenGL backend and ffmpeg are there: a video fails before the runs, not after."""
    from pumactl._gl import RenderError, ensure_gl_backend

    try:
        ensure_gl_backend()
        from pumactl.render import ffmpeg_exe

        ffmpeg_exe()
    except RenderError as exc:
        raise _usage(args, f"cannot write a video here: {one_line(exc)}") from None


def _check_writable_dir(folder: Path, command: str, opt: str) -> None:
    """Create ``folder`` and check it can take a file now, not after a long run."""
    import os

    if folder.exists() and not folder.is_dir():
        raise UsageError(f"pumactl {command}: {opt}: {str(folder)!r} is not a directory")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"pumactl {command}: {opt}: cannot create {str(folder)!r}: "
                         f"{exc.strerror}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"pumactl {command}: {opt}: {str(folder)!r} is not writable")


def _simulate_extras(result: Any, args: argparse.Namespace) -> dict[str, str]:
    """Figure (and video) for ``simulate --out``; filled in by the plotting/rendering code."""
    files: dict[str, str] = {}
    try:
        from pumactl import plots
    except ImportError:  # pragma: no cover - plots ships with the package
        return files
    files["figure"] = str(plots.plot_tracking_and_error_overview(
        result, args.out / "tracking.png", overwrite=args.overwrite))
    files["tool_figure"] = str(plots.plot_tool_path(
        result, args.out / "tool_path.png", overwrite=args.overwrite))
    if result.signals:  # a torque law's internal signals (its signals())
        files["signals"] = str(plots.plot_signals(result, args.out / "signals.png",
                                                  overwrite=args.overwrite))
    if args.video:
        from pumactl.controllers.registry import label
        from pumactl.render import render_run_video

        files["video"] = str(render_run_video(
            args.out / "run.mp4", result.time_s, result.q, result.q_d,
            controller=label(result.controller), scenario=result.scenario_name,
            tool_m=result.tool_m, overwrite=args.overwrite))
    files["html"] = str(_simulate_page(result, args))
    return files


def _simulate_page(result: Any, args: argparse.Namespace) -> Path:
    """``index.html`` of ``simulate --out``: the metrics, the 3D replay, the figure, the
    video (with ``--video``) and the files, from the report blocks."""
    import html

    from pumactl import replay
    from pumactl.controllers.registry import label
    from pumactl.report_html import Section, figure, file_links, provenance, write_report
    from pumactl.report_html import video as video_block

    replay.write_replay(args.out, [result])
    r = result.report()
    sections = [
        Section("Metrics", f"<pre>{html.escape(metrics_table(r))}</pre>"),
        Section("Replay in 3D", replay.replay_html(
            "Drag to turn the view, scroll to zoom, play or move the time slider; the "
            "translucent cyan arm is the reference pose, the table e = q_d − q per joint.")),
        Section("Tracking", figure("tracking.png", "joint angles and errors", wide=True)),
    ]
    if args.video:
        sections.append(Section("Video", video_block("run.mp4")))
    sections.append(Section("Files", file_links(["run.npz", "run.csv", "run.json"])))
    lead = (f"{r['duration_s']:g} s move + {r['hold_s']:g} s hold at dt = {r['dt_s']:g} s. "
            "Errors are `e = q_d − q`.")
    return write_report(args.out, f"pumactl simulate: {label(result.controller)} in "
                        f"{result.scenario_name}", sections, lead=lead,
                        info=provenance(args.argv))


def _write_run_meta(path: Path, result: Any, args: argparse.Namespace) -> Path:
    """``run.json`` beside the log: settings, parameters, hardware, command and versions."""
    from pumactl.io import atomic_write_text, json_text
    from pumactl.provenance import provenance

    meta = {**result.report(), "scenario_detail": result.scenario,
            "decimate": args.decimate, "provenance": provenance()}
    meta.pop("metrics", None)
    return atomic_write_text(path, json_text(meta, indent=1))


def metrics_table(report: dict[str, Any]) -> str:
    """A short human-readable table of a run's metrics (errors in degrees, torque in N·m)."""
    import math

    deg = 180.0 / math.pi
    rows = [
        ("RMS error [deg]", "rms_error_rad", deg),
        ("max |e| [deg]", "max_abs_error_rad", deg),
        ("IAE [deg·s]", "iae_rad_s", deg),
        ("steady-state e [deg]", "steady_state_error_rad", deg),
        ("final e [deg]", "final_error_rad", deg),
        ("RMS torque [N·m]", "rms_torque_nm", 1.0),
        ("peak torque [N·m]", "peak_torque_nm", 1.0),
    ]
    head = (f"{report['controller']} in scenario {report['scenario']!r}: "
            f"{report['duration_s']:g} s move + {report['hold_s']:g} s hold, "
            f"dt {report['dt_s']:g} s")
    lines = [head, f"{'':22s}" + "".join(f"{j:>11s}" for j in report["joints"])
             + f"{'overall':>11s}"]
    for label, key, scale in rows:
        vals = report["metrics"][key]
        lines.append(f"{label:22s}" + "".join(f"{v * scale:11.4g}" for v in vals)
                     + f"{report['overall'][key] * scale:11.4g}")
    tool = report.get("tool")
    if tool:
        where = ("flange" if not any(tool["tool_m"]) else
                 "tool point " + ",".join(f"{x * 1e3:g}" for x in tool["tool_m"]) + " mm")
        lines.append(f"at the {where}:{'RMS':>11s}{'max':>11s}{'final':>11s}")
        for label, kind in (("position error [mm]", "position_error_mm"),
                            ("orientation error [deg]", "orientation_error_deg")):
            lines.append(f"  {label:24s}" + "".join(
                f"{tool[f'{k}_{kind}']:11.4g}" for k in ("rms", "max", "final")))
    ref = report.get("reference")
    if ref:
        lines.insert(1, f"reference: {ref.get('label', ref['kind'])}")
    return "\n".join(lines)


class _Bar:
    """A tqdm progress bar on stderr driven by ``(done, total)`` callbacks."""

    def __init__(self, desc: str) -> None:
        self.desc = desc
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.desc, unit="step", unit_scale=True,
                            leave=False, file=sys.stderr, disable=None)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class _RunBar:
    """A tqdm bar over runs (stderr); ``disable`` for --json."""

    def __init__(self, desc: str, total: int, disable: bool) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc=desc, unit="run", file=sys.stderr,
                        disable=True if disable else None)

    def update_to(self, done: int, label: str = "") -> None:
        self.bar.set_postfix_str(label, refresh=False)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        self.bar.close()


def _run_bar(desc: str, total: int, disable: bool = False) -> _RunBar:
    return _RunBar(desc, total, disable)


def _progress_bar(desc: str) -> _Bar:
    return _Bar(desc)


class Terminated(SystemExit):
    """SIGTERM (e.g. from ``timeout`` or ``kill``): clean up, one line, exit 143."""

    def __init__(self) -> None:
        super().__init__(EXIT_TERMINATED)


def _on_sigterm(signum: int, frame: Any) -> None:
    import signal

    if sigterm.deferred(signum, frame):  # inside an import or a pool worker's start
        return
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once: let the clean-up run
    raise Terminated()


def _by_sigterm(exc: BaseException | None) -> bool:
    """Whether ``exc`` was caused by a :class:`Terminated` (or the sweep's
    ``SweepTerminated``) that an extension wrapped, e.g. pybind11's
    ``ImportError("initialization failed")``."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, SystemExit) and exc.code == EXIT_TERMINATED:
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _warning_line(message: Any, category: type, filename: str, lineno: int,
                  file: Any = None, line: str | None = None) -> None:
    """Show a warning as one line on stderr (not Python's two-line format)."""
    print(f"pumactl: warning: {one_line(message)}", file=file or sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pumactl`` console script."""
    import signal
    import threading
    import warnings

    restore_sigterm = None
    hook = sys.unraisablehook
    if threading.current_thread() is threading.main_thread() \
            and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        restore_sigterm = signal.signal(signal.SIGTERM, _on_sigterm)

        def unraisable(info: Any) -> None:
            # SIGTERM landed inside a callback Python cannot raise from (a weakref or
            # __del__): re-arm and deliver it again, so it is raised where it can be.
            if isinstance(info.exc_value, Terminated):
                import os

                signal.signal(signal.SIGTERM, _on_sigterm)
                os.kill(os.getpid(), signal.SIGTERM)
                return
            hook(info)

        sys.unraisablehook = unraisable
    shown = warnings.showwarning
    warnings.showwarning = _warning_line
    # A terminal or pipe whose encoding cannot show "°" or "·" (PYTHONIOENCODING=ascii, a C
    # locale): escape such characters instead of failing after the run with the table lost.
    errors = {s: _set_errors(s, "backslashreplace") for s in (sys.stdout, sys.stderr)}
    try:
        return _main(argv)
    finally:
        for stream, old in errors.items():
            _set_errors(stream, old)
        warnings.showwarning = shown
        sys.unraisablehook = hook
        if restore_sigterm is not None:
            signal.signal(signal.SIGTERM, restore_sigterm)


def _set_errors(stream: Any, errors: str | None) -> str | None:
    """Set a text stream's encoding error handler; the old one (``None``: not settable)."""
    old = getattr(stream, "errors", None)
    if errors is None or old is None or old == errors or old == "surrogateescape" \
            or not callable(getattr(stream, "reconfigure", None)):
        return None
    try:
        stream.reconfigure(errors=errors)
    except (ValueError, OSError, AttributeError):
        return None
    return old


def _main(argv: Sequence[str] | None) -> int:
    import contextlib

    try:  # every import inside: Ctrl-C at any moment is one line and exit 130
        parser = build_parser()
        args = parser.parse_args(argv)
        # the command line as given (for the provenance of reports), also when called as
        # main([...]) from Python
        args.argv = ["pumactl", *(sys.argv[1:] if argv is None else argv)]
        if args.command is None:
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        _check_out(args)
        if getattr(args, "json", False):
            # stdout holds the one JSON document: anything else printed meanwhile (a user
            # law's print) goes to stderr
            args.stdout = sys.stdout
            with contextlib.redirect_stdout(sys.stderr):
                return int(args.func(args))
        return int(args.func(args))
    except UsageError as exc:
        print(f"{exc.prog or _prog(argv)}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # e.g. piped into `head`
        return EXIT_OK
    except KeyboardInterrupt:
        print(f"{_prog(argv)}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SystemExit as exc:  # Terminated, or the sweep's SweepTerminated (both 143)
        if exc.code != EXIT_TERMINATED:
            raise
        return _terminated(argv)
    except Exception as exc:
        if _by_sigterm(exc):  # a SIGTERM an extension wrapped (sigterm.SIGTERM_DEFER_MAX_S)
            return _terminated(argv)
        if isinstance(exc, (ValueError, OutputExistsError, ImportError)):
            # bad input; or an optional dependency missing: says what to install
            print(f"{_prog(argv)}: error: {one_line(exc)}", file=sys.stderr)
            return EXIT_USAGE
        return _failed(argv, exc)  # a failed run: one line, no traceback


def _terminated(argv: Sequence[str] | None) -> int:
    print(f"{_prog(argv)}: terminated", file=sys.stderr)
    return EXIT_TERMINATED


def _failed(argv: Sequence[str] | None, exc: BaseException) -> int:
    print(f"{_prog(argv)}: failed: {type(exc).__name__}: {one_line(exc)}", file=sys.stderr)
    return EXIT_FAILED


def _print_json(args: argparse.Namespace, obj: Any) -> None:
    """Print ``obj`` as the one strict JSON document (RFC 8259) of a ``--json`` command on
    the real stdout (what the command's code printed meanwhile went to stderr)."""
    from pumactl.io import json_text

    out = getattr(args, "stdout", None) or sys.stdout
    print(json_text(obj), file=out, flush=True)


def _check_out(args: argparse.Namespace) -> None:
    """``--out`` must not lead through an existing file (``file/sub``): bad usage (2), not a
    failed run after the work is done."""
    out = getattr(args, "out", None)
    if not isinstance(out, Path):
        return
    for parent in out.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise _usage(args, f"--out {str(out)!r}: {str(parent)!r} is not a directory")
            break


def _prog(argv: Sequence[str] | None) -> str:
    """``pumactl COMMAND`` for messages (``pumactl`` when no command was given)."""
    words = list(sys.argv[1:] if argv is None else argv)
    command = next((w for w in words if not w.startswith("-")), None)
    return f"pumactl {command}" if command and re.fullmatch(r"[a-z-]+", command) else "pumactl"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
