"""The option groups and value types that several ``pumactl`` commands share (the move, the
timing, the hardware, the gains, the scenario and the tool-space reference, where the runs
execute), and the argparse parser class they all use.

Angles on the command line are in degrees only where an option says so; everything else is SI
(seconds, radians, N·m, kg). This module loads no numpy: what an option needs is imported when
the parser is built.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from pumactl.cli.errors import UsageError

_NUMBER = r"(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?"


class Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit status 2, and that reads
    ``-0.2,0.2`` or ``-90,0,45`` after an option as a value, not as an option."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(
            rf"^-{_NUMBER}(\s*,\s*-?{_NUMBER})*,?$")

    def error(self, message: str) -> NoReturn:
        raise UsageError(message, prog=self.prog)


def floats(text: str) -> float | list[float]:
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


def bound_or_off(text: str) -> float | None:
    """``"off"`` (or ``"none"``) -> None, else the number (range-checked by the command)."""
    if text.strip().lower() in ("off", "none"):
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'off', got {text!r}") from None


def add_move(p: argparse.ArgumentParser, paper: str = "") -> None:
    """``--duration`` and ``--hold``, defaults from :class:`~pumactl.config.RunConfig`."""
    from pumactl.config import DEFAULT_DURATION_S, DEFAULT_HOLD_S

    p.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, metavar="S",
                   help=f"length of the move q0 -> qf along jtraj [s] (default "
                        f"{DEFAULT_DURATION_S:g}{paper})")
    p.add_argument("--hold", type=float, default=DEFAULT_HOLD_S, metavar="S",
                   help=f"time qf is held after the move [s] (default {DEFAULT_HOLD_S:g})")


def add_timing(p: argparse.ArgumentParser, hardware: bool = True) -> None:
    from pumactl.config import DEFAULT_DT_S

    add_move(p)
    p.add_argument("--dt", type=float, default=DEFAULT_DT_S, metavar="S",
                   help=f"physics time step [s] (default {DEFAULT_DT_S:g})")
    p.add_argument("--control-every", type=int, default=1, metavar="N",
                   help="control period in physics steps, zero-order hold (default 1)")
    if hardware:
        add_hardware(p)


def add_execution(p: argparse.ArgumentParser, backend_help: str = "see sweep --help",
                   ray_address: bool = False) -> None:
    """Where the runs of a many-run command (sweep, tune, study) execute: ``--backend``,
    ``--workers`` and, for the sweep and the study, Ray's ``--address``."""
    from pumactl.sweep import BACKENDS

    p.add_argument("--backend", choices=list(BACKENDS), default="batch",
                   help=f"how the runs execute (default batch; {backend_help})")
    p.add_argument("--workers", type=int, metavar="N",
                   help="processes for the pool or threads for the batch (default: every "
                        "usable core)")
    if ray_address:
        p.add_argument("--address", metavar="ADDR",
                       help="Ray cluster address: auto, HOST:PORT, ray://HOST:10001 or local "
                            "(default: $RAY_ADDRESS, else start a local Ray)")


def add_hardware(p: argparse.ArgumentParser) -> None:
    from pumactl.hardware import HARDWARE

    p.add_argument("--hardware", default="ideal", metavar="NAME|FILE.json",
                   help="actuator and sensor profile: " + ", ".join(HARDWARE) +
                        " (default ideal: exact q and qd, unlimited torque, no delay; "
                        "puma: torque limits, encoder quantisation, q noise, estimated "
                        "velocity, one period of delay), or a JSON file with the same fields "
                        "(see the README)")


def add_params(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", type=Path, action="append", metavar="FILE.json",
                   help="controller parameters: a best_params.json written by `pumactl tune` "
                        "(applies to its controller) or a plain {\"param\": value} object "
                        "(applies to the one controller of the run); may be repeated")


def add_gains(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "gains", "a number for all joints or 6 comma-separated values; defaults in the README"
    )
    g.add_argument("--kp", type=floats, metavar="X",
                   help="proportional gain Kp [1/s^2; pdg: N*m/rad]")
    g.add_argument("--kv", type=floats, metavar="X", help="derivative gain Kv [1/s]")
    g.add_argument("--ki", type=floats, metavar="X", help="integral gain Ki [1/s^3] (pid, fpid)")
    g.add_argument("--e-scale", type=floats, metavar="RAD",
                   help="FLC error universe half-width S_e [rad] (flc, fpid)")
    g.add_argument("--fis", metavar="FILE.fis",
                   help="the fuzzy system from a MATLAB Fuzzy Logic Toolbox .fis file (flc, "
                        "fpid): inputs e, de, output u; its range half-widths are the "
                        "default scalings (a file on normalised [-1, 1] ranges: give the "
                        "gains too, e.g. --kp 100 --kv 20 for the built-in's)")
    g.add_argument("--set", type=assignment, action="append", dest="set_params",
                   metavar="NAME=VALUE",
                   help="set any parameter the law declares (may be repeated); VALUE a "
                        "number, 6 comma-separated numbers (per joint), a JSON value or a "
                        "word. Applies to every chosen law that has NAME, an error if none "
                        "has. The laws' parameters: " + law_params_help())


def assignment(text: str) -> tuple[str, Any]:
    """``"kd=5"`` -> ``("kd", 5)``: the value a JSON value (``5``, ``[1, 2]``, ``null``,
    ``"x"``), else comma-separated numbers (one, or 6 per joint), else the word as given."""
    import json
    import math

    name, eq, value = text.partition("=")
    name, value = name.strip(), value.strip()
    if not eq or not name.isidentifier() or not value:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE (e.g. kd=5 or kp=1,2,3,4,5,6), "
                                         f"got {text!r}")
    try:
        parsed = json.loads(value, parse_constant=lambda c: math.nan)
    except ValueError:
        try:
            parsed = floats(value)
        except argparse.ArgumentTypeError:
            parsed = value
    numbers = parsed if isinstance(parsed, list) else [parsed]
    if any(isinstance(v, float) and not math.isfinite(v) for v in numbers):
        raise argparse.ArgumentTypeError(f"{name}: expected finite numbers, got {value!r}")
    return name, parsed


def law_params_help() -> str:
    """``"pd: kp, kv; pid: kp, kv, ki, integral_limit; ..."``: each built-in law's declared
    parameters (its factory's keywords), for ``--help``."""
    from pumactl.controllers.registry import BUILTIN

    return "; ".join(f"{k}: {', '.join(v.accepted_params() or ('any',))}"
                     for k, v in BUILTIN.items())


def number_list(text: str) -> list[float]:
    """``"0,2.5,5"`` -> [0.0, 2.5, 5.0]."""
    try:
        values = [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"expected at least one number, got {text!r}")
    return values


def degrees6(text: str) -> list[float]:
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


def pose_mm_deg(text: str) -> list[float]:
    """``"X,Y,Z[,R,P,Y]"`` in mm and degrees."""
    return _numbers(text, (3, 6), "X,Y,Z [mm] or X,Y,Z,ROLL,PITCH,YAW [mm, deg]")


JOINTS_PREFIX = "q="
"""What marks joint angles in ``--to`` (``q=0,-90,90,0,0,0``, degrees), beside a pose."""


def target(text: str) -> tuple[str, list[float]]:
    """``--to``'s value: ``("pose", [X, Y, Z(, R, P, Y)])`` [mm, deg] from ``X,Y,Z[,R,P,Y]``,
    or ``("joints", q)`` [rad] from a named pose (``qr``) or ``q=DEG,...``."""
    from pumactl.model import POSES

    text = text.strip()
    if text in POSES:
        return "joints", degrees6(text)
    if text.lower().startswith(JOINTS_PREFIX):
        return "joints", degrees6(text[len(JOINTS_PREFIX):])
    try:
        return "pose", pose_mm_deg(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected X,Y,Z [mm], X,Y,Z,ROLL,PITCH,YAW [mm, deg], a named pose "
            f"({', '.join(POSES)}) or q=DEG,... (6 joint angles), got {text!r}") from None


def xyz_mm(text: str) -> list[float]:
    return _numbers(text, (3,), "X,Y,Z [mm]")


def xyz_m(text: str) -> list[float]:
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


INTERPOLATIONS = ("joint", "line")
"""What --interp takes (:data:`pumactl.references.INTERPOLATIONS`, repeated here: this module
loads no numpy)."""


def add_scenario_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "scenario and pose", "change the chosen scenario's plant and the move (degrees here)")
    g.add_argument("--payload-kg", type=float, metavar="KG",
                   help="payload on link 6 instead of the scenario's [kg], 0..50 (0: none)")
    g.add_argument("--payload-pos", type=xyz_m, metavar="X,Y,Z",
                   help="payload position in the link-6 frame [m] (default the paper's "
                        "0,0,0.1)")
    g.add_argument("--payload-at", choices=PAYLOAD_AT, metavar="WHEN",
                   help="when the plant carries the payload: always, or grasp (from the "
                        "path's grasp to its release; --path pick-and-place). Default: grasp "
                        "on a path that grasps, else always")
    g.add_argument("--disturbance-scale", type=float, metavar="F",
                   help="constant joint torque instead of the scenario's disturbance, as a "
                        "fraction of the move's peak torque, 0..5 (0.1 is the paper's tau_d)")
    g.add_argument("--q0", type=degrees6, metavar="DEG,...",
                   help="start pose, 6 angles in degrees or a named pose qz, qr, qs, qn, qf "
                        "(default the zero pose qz; qn with --to)")
    g.add_argument("--qf", type=degrees6, metavar="DEG,...",
                   help="goal pose, 6 angles in degrees or a named pose (default "
                        "90,-90,90,45,66,15, the paper's qf)")
    g = p.add_argument_group(
        "tool-space reference", "instead of jtraj(q0, qf): a path of the tool (base frame: "
        "x forward, z up, origin on the joint-1 axis at shoulder height; mm and degrees), "
        "followed through closed-form IK; or joint via points")
    g.add_argument("--to", type=target, metavar="X,Y,Z[,R,P,Y]|POSE|q=DEG,...",
                   help="move from q0 to this tool pose [mm, deg roll-pitch-yaw; default the "
                        "start's orientation], a named pose (qz, qr, qs, qn, qf) or joint "
                        "angles q=DEG,... in --duration")
    g.add_argument("--interp", choices=INTERPOLATIONS, metavar="joint|line",
                   help="how --to and --pose-waypoints move: line (the tool on straight "
                        "lines, ctraj) or joint (jtraj to the IK solution on the branch, "
                        "mstraj through the via poses' solutions); default line to a pose, "
                        "joint to joint angles")
    g.add_argument("--path", metavar="KIND[:K=V,...]",
                   help="follow a tool path: circle[:r=,x=,y=,z=,plane=,laps=,start=,roll=,"
                        "pitch=,yaw=] or square[:side=,x=,y=,z=,plane=,...] (mm, deg; default "
                        "r=100 or side=200 about 500,150,100 in plane xy, flange down) in "
                        "--duration; or the study's tasks pick-and-place, circle-at-speed")
    g.add_argument("--waypoints", type=Path, metavar="FILE.csv",
                   help="through joint via points (rows of 6 angles in degrees) at the PUMA's "
                        "joint speed limits with blends (mstraj-like), from q0")
    g.add_argument("--pose-waypoints", type=Path, metavar="FILE.csv|FILE.json",
                   help="through Cartesian via poses of the tool from q0 (rows X,Y,Z[,R,P,Y] "
                        "in mm and degrees; JSON: a list of those or of objects with x, y, z, "
                        "roll, pitch, yaw), followed through IK on one branch: straight lines "
                        "in --duration, or with --interp joint mstraj through their solutions")
    g.add_argument("--blend", type=float, metavar="S",
                   help="blend time at the via points of --waypoints or --pose-waypoints "
                        "--interp joint [s] (default 0.5)")
    g.add_argument("--tool", type=xyz_mm, metavar="X,Y,Z",
                   help="tool point in the flange frame [mm] whose path --to/--path give and "
                        "whose errors (mm, deg) are reported (default the flange)")
    g.add_argument("--branch", metavar="NAME",
                   help="IK branch of --to/--path/--pose-waypoints: lun ... rdf or "
                        "left-up-noflip ... (default q0's for --to and --pose-waypoints, luf "
                        "for --path)")


def controller_name(text: str) -> str:
    from pumactl.controllers.registry import BUILTIN, is_plugin_name

    text = text.strip()
    if text in BUILTIN or is_plugin_name(text):
        return text
    raise argparse.ArgumentTypeError(
        f"unknown controller {text!r}; valid: {', '.join(BUILTIN)}, or "
        "package.module:ClassName for your own law")


def task_list(text: str) -> list[str]:
    from pumactl.tasks import parse_tasks

    try:
        names = parse_tasks(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("tasks: ")) from None
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated tasks, got {text!r}")
    return names


def controller_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated controllers, got {text!r}")
    return [controller_name(n) for n in names]


def name_list(valid: Sequence[str], kind: str) -> Callable[[str], list[str]]:
    """An option type: comma-separated names, each one of ``valid`` (``kind`` names them in
    the error)."""
    def parse(text: str) -> list[str]:
        names = [n.strip() for n in text.split(",") if n.strip()]
        bad = [n for n in names if n not in valid]
        if not names or bad:
            raise argparse.ArgumentTypeError(
                f"unknown {kind} {(bad or [text])[0]!r}; valid: {', '.join(valid)}")
        return names
    return parse


def builtin_descriptions() -> dict[str, str]:
    """Built-in controller name → its one-line description (the registry's)."""
    from pumactl.controllers.registry import BUILTIN

    return {k: v.description for k, v in BUILTIN.items()}


def controller_help() -> str:
    """``"pd: ...; pid: ..."``: every built-in controller with its description."""
    return "; ".join(f"{k}: {v}" for k, v in builtin_descriptions().items())
