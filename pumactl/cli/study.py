"""``pumactl study``: tune every controller, test on held-out scenarios, report. Its options
(:func:`add_parser`) and its handler (:func:`run`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pumactl.cli import options, output, settings
from pumactl.cli.errors import EXIT_OK, one_line, usage


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl study`` and its options to ``sub``."""
    from pumactl.constraints import CHATTER_SHARE, DAMPING_MIN, SATURATION_BOUND
    from pumactl.gain_structure import GAIN_STRUCTURES
    from pumactl.stats import TIE_MARGIN
    from pumactl.step_check import FACTOR, QUICK_SIZE, SIZE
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
    p.add_argument("--gains", type=options.name_list(list(GAIN_STRUCTURES), "gain structure"),
                   default=["groups"], metavar="A,B",
                   help="gain structures to study, comma-separated (default groups; also "
                        "scalar, joint)")
    p.add_argument("--train", metavar="paper|random:N",
                   help=f"training set (default {FULL['train']}; --quick {QUICK['train']})")
    p.add_argument("--controllers", type=options.controller_list, default=list(STUDY_CONTROLLERS),
                   metavar="A,B", help="controllers to compare (default "
                                       f"{','.join(STUDY_CONTROLLERS)})")
    p.add_argument("--trials", type=int, metavar="N", help="trials per controller")
    p.add_argument("--test-size", type=int, metavar="N", help="held-out test scenarios")
    p.add_argument("--seed", type=int, default=0, help="seed of tunes and test set (default 0)")
    p.add_argument("--tune-seeds", type=int, metavar="N",
                   help=f"tunes per law, from seeds SEED, SEED+1, ..., each with its own "
                        f"training draw; a pair's verdict is the decision all agree on, else "
                        f"unsettled (default {FULL['tune_seeds']}; --quick "
                        f"{QUICK['tune_seeds']})")
    p.add_argument("--tie-margin", type=float, default=TIE_MARGIN, metavar="F",
                   help=f"two test runs' RMS errors within this fraction of each other are a "
                        f"tie, and the equivalence tests' margin (default {TIE_MARGIN:g}: "
                        f"1 %%; 0: ties only at equality)")
    p.add_argument("--chatter-share", type=options.bound_or_off, default=CHATTER_SHARE, metavar="F",
                   help=f"as for tune (default {CHATTER_SHARE:g})")
    p.add_argument("--chatter-bound", type=options.bound_or_off, default=None, metavar="NM",
                   help="as for tune (default off)")
    p.add_argument("--damping-min", type=options.bound_or_off, default=DAMPING_MIN, metavar="Z",
                   help=f"as for tune (default {DAMPING_MIN:g})")
    p.add_argument("--saturation-bound", type=float, default=SATURATION_BOUND, metavar="F",
                   help=f"as for tune (default {SATURATION_BOUND:g})")
    p.add_argument("--tasks", type=options.task_list, default=[], metavar="A,B",
                   help="also run every law, default and tuned, on these tool-space tasks on "
                        "puma hardware and report its tool errors (mm, deg): pick-and-place "
                        "(a 2 kg payload held from the grasp to the release), circle-at-speed "
                        "(default none)")
    options.add_move(p)
    p.add_argument("--physics-step-ms", type=float, default=1.0, metavar="MS",
                   help="physics step of every run [ms]: 1 (default) or a whole fraction of "
                        "the 1 ms control period (0.5, 0.25, ...: the controller still runs "
                        "every 1 ms)")
    p.add_argument("--step-check-size", type=int, metavar="N",
                   help=f"the physics-step check: the first N test scenarios again at a "
                        f"finer step, each law's median and the pairwise decisions compared, "
                        f"a change > 1 %% or a changed decision flagged (default {SIZE}; "
                        f"--quick {QUICK_SIZE}; 0: no check)")
    p.add_argument("--step-check-factor", type=int, default=FACTOR, metavar="K",
                   help=f"the check's physics step is the study's divided by K (default "
                        f"{FACTOR})")
    options.add_execution(p, "ray: each law's tunes a Ray task and the test runs chunks "
                          "of tasks on the cluster at --address, every file written here; pip "
                          "install 'pumactl[ray]'; see sweep --help for the others",
                          ray_address=True)
    p.add_argument("--overwrite", action="store_true",
                   help="replace a study (and its tunes) done in DIR with another budget or "
                        "other settings (default: refuse; the same command resumes)")
    p.add_argument("--json", action="store_true", help="print study.json's content")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl study`` with the parsed ``args``; its exit status."""
    from pumactl.study import study
    from pumactl.tune import parse_train

    settings.check_timing(args)
    for opt, value in (("--trials", args.trials), ("--test-size", args.test_size),
                       ("--tune-seeds", args.tune_seeds)):
        if value is not None and value < 1:
            raise usage(args, f"{opt} must be >= 1, got {value}")
    if args.seed < 0:
        raise usage(args, f"--seed must be >= 0, got {args.seed}")
    if args.workers is not None and args.workers < 1:
        raise usage(args, f"--workers must be >= 1, got {args.workers}")
    if not (0.0 <= args.tie_margin < 1.0):
        raise usage(args, f"--tie-margin must be a fraction in [0, 1), got {args.tie_margin:g}")
    dt_s, check = _step_options(args)
    _check_ray(args)
    constraints = settings.constraints(args)
    if args.train is not None:
        try:
            parse_train(args.train)
        except ValueError as exc:
            raise usage(args, f"--train: {one_line(exc)}") from None
    data = study(args.out, quick=args.quick, trials=args.trials, test_size=args.test_size,
                 seed=args.seed, gains=args.gains, train=args.train,
                 controllers=args.controllers, constraints=constraints,
                 duration_s=args.duration, hold_s=args.hold,
                 backend=args.backend, workers=args.workers, address=args.address,
                 overwrite=args.overwrite,
                 tasks=args.tasks, tune_seeds=args.tune_seeds, tie_margin=args.tie_margin,
                 dt_s=dt_s, step_check_size=check[0], step_check_factor=check[1],
                 progress=None if args.json else
                 (lambda msg: print(f"pumactl study: {msg}", file=sys.stderr)))
    if args.json:
        output.print_json(args, data)
    else:
        print(data["verdict"])
        print(f"wrote {args.out / 'study.json'}; open {args.out / 'index.html'} in a browser "
              f"(or read {args.out / 'index.md'}) ({data['wall_time_s']:.0f} s)")
    return EXIT_OK


def _step_options(args: argparse.Namespace) -> tuple[float, tuple[int | None, int]]:
    """``--physics-step-ms``, ``--step-check-size``, ``--step-check-factor`` checked (one
    error line naming the option, exit 2): ``(dt_s, (size, factor))``."""
    from pumactl.step_check import check_settings
    from pumactl.study import FULL, QUICK
    from pumactl.sweep.spec import physics_step

    try:
        dt_s = physics_step(args.physics_step_ms / 1000.0, "the physics step")
    except ValueError as exc:
        raise usage(args, f"--physics-step-ms {args.physics_step_ms:g}: {one_line(exc)}"
                    ) from None
    test_size = args.test_size or (QUICK if args.quick else FULL)["test_size"]
    size = args.step_check_size
    if size is not None and size < 0:
        raise usage(args, f"--step-check-size must be >= 0, got {size}")
    if size is not None and size > test_size:
        raise usage(args, f"--step-check-size {size} is more than the {test_size} test "
                          "scenarios (--test-size)")
    try:
        check_settings(0 if size is None else size, args.step_check_factor, dt_s, test_size)
    except ValueError as exc:
        raise usage(args, f"--step-check-factor {args.step_check_factor}: {one_line(exc)}"
                    ) from None
    return dt_s, (size, args.step_check_factor)


def _check_ray(args: argparse.Namespace) -> None:
    """``--backend ray`` and ``--address`` checked before anything is written: Ray installed,
    the address well formed and answering (:func:`pumactl.sweep.backends.check_ray_address`;
    ``$RAY_ADDRESS`` when ``--address`` is not given); each a usage error naming the option."""
    from pumactl.sweep.backends import check_ray_address, import_ray

    if args.address is not None and args.backend != "ray":
        raise usage(args, f"--address is for --backend ray, not --backend {args.backend}")
    if args.backend != "ray":
        return
    try:
        import_ray()
    except ImportError:
        raise usage(args, "--backend ray needs Ray, which is not installed: pip install "
                          "'pumactl[ray]' (or pip install ray); or use --backend batch") from None
    try:
        check_ray_address(args.address, "--address")
    except (ValueError, RuntimeError, ImportError) as exc:
        raise usage(args, one_line(exc)) from None
