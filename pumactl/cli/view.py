"""``pumactl view``: the closed loop live in MuJoCo's viewer, or a replay. Its options
(:func:`add_parser`) and its handler (:func:`run`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pumactl.cli import options, settings
from pumactl.cli.errors import EXIT_OK, one_line, usage


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl view`` and its options to ``sub``."""
    from pumactl.scenarios import DEFAULT_SCENARIOS, SCENARIOS

    ctrl_help = options.controller_help()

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
    p.add_argument("--controller", type=options.controller_name, default="pd", metavar="NAME",
                   help=f"controller to start with (default pd; C switches to the next "
                        f"built-in). {ctrl_help}; or package.module:ClassName for your own "
                        "OuterLoopLaw or TorqueLaw")
    p.add_argument("--scenario", choices=list(SCENARIOS), default=None,
                   metavar="NAME",
                   help="what the plant carries and what disturbs it at the start (default "
                        f"{DEFAULT_SCENARIOS['view']}; F and P toggle); one of: "
                        f"{', '.join(SCENARIOS)}")
    options.add_timing(p)
    options.add_scenario_options(p)
    options.add_gains(p)
    options.add_params(p)
    p.add_argument("--rate", type=float, default=1.0, metavar="X",
                   help="simulated seconds per wall-clock second, (0, 100] (default 1: real "
                        "time)")
    p.add_argument("--replay", type=Path, metavar="FILE.npz",
                   help="play a saved run (run.npz of pumactl simulate --out) instead")
    p.add_argument("--once", action="store_true",
                   help="close the window when the run (or the replay) reaches its end")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl view`` with the parsed ``args``; its exit status."""
    import math

    from pumactl import viewer
    from pumactl.controllers.registry import BUILTIN

    config = settings.config(args)
    if not (math.isfinite(args.rate) and 0.0 < args.rate <= viewer.MAX_RATE):
        raise usage(args, f"--rate must be in (0, {viewer.MAX_RATE:g}] simulated seconds per "
                           f"wall second, got {args.rate}")
    if args.replay is not None:
        from pumactl.sim.result import SimResult

        if not args.replay.is_file():
            raise usage(args, f"--replay {args.replay}: no such file")
        try:
            result = SimResult.load_npz(args.replay)
        except ValueError as exc:  # ours, but damaged: wrong shapes, NaN angles
            raise usage(args, f"--replay: {one_line(exc)}") from None
        except Exception as exc:  # not an npz of ours: zipfile, KeyError, ...
            raise usage(args, f"--replay {args.replay} is not a run saved by pumactl "
                               f"simulate --out ({type(exc).__name__})") from None
        viewer.replay(result, rate=args.rate, once=args.once)
        return EXIT_OK
    # the gain flags go to every controller C can switch to that has the parameter
    controller = settings.controller(args, args.controller)
    gains = settings.gains(args, list(BUILTIN) + ([] if controller in BUILTIN else [controller]))
    loop = viewer.LiveLoop(controller, settings.scenario(args, settings.scenario_name(args)),
                           duration_s=config.duration_s, hold_s=config.hold_s,
                           dt_s=config.dt_s, control_every=config.control_every, gains=gains,
                           q0=config.q0, qf=config.qf, hardware=config.hardware,
                           reference=config.reference)
    if settings.scenario_note(args):
        print(f"view: scenario {args.scenario}{settings.scenario_note(args)}", flush=True)
    viewer.run_live(loop, rate=args.rate, once=args.once)
    return EXIT_OK
