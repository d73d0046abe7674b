"""``pumactl tune``: tune one controller's parameters. Its options (:func:`add_parser`) and its
handler (:func:`run`).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from pumactl.cli import options, output, settings
from pumactl.cli.errors import EXIT_OK, one_line, usage


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl tune`` and its options to ``sub``."""
    from pumactl.scenarios import PAPER_SCENARIOS

    CONTROLLERS = options.builtin_descriptions()  # noqa: N806

    from pumactl.constraints import CHATTER_SHARE, DAMPING_MIN, SATURATION_BOUND
    from pumactl.gain_structure import GAIN_STRUCTURES
    from pumactl.tune import (
        COORDS,
        DEFAULT_BATCH,
        TPE_MAX_PARAMS,
        TRIAL_CAP_FACTOR,
        TRIALS_BASE,
        TRIALS_PER_PARAM,
    )

    p = sub.add_parser(
        "tune", help="tune one controller's parameters with Optuna (resumable)",
        description="Tune the parameters the registry declares tunable for a controller "
                    "(log scale, within the declared bounds; --gains: one value for all "
                    "joints, one per group arm j1-j3 / wrist j4-j6, or one per joint; pd, pid, "
                    "flc, fpid, dob and osc in natural coordinates wn, zeta [, wi], the "
                    "damping bound as zeta's lower edge) with Optuna (TPE up to "
                    f"{TPE_MAX_PARAMS} search parameters, CMA-ES with restarts of growing "
                    "population above, until a restart re-finds the best within 0.5 %), to "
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
    p.add_argument("--controller", type=options.controller_name, required=True, metavar="NAME",
                   help="controller to tune: " + ", ".join(CONTROLLERS) +
                        ", or package.module:ClassName with a 'tunable' attribute")
    p.add_argument("--gains", choices=list(GAIN_STRUCTURES), default="scalar",
                   help="gain structure (default scalar: one value per tunable for all "
                        "joints; groups: arm and wrist; joint: one per joint)")
    p.add_argument("--train", default="paper", metavar="paper|random:N",
                   help="training set: paper (the --scenarios, default the paper's four) or "
                        "random:N (N >= 4 scenarios drawn like the study's test set, each "
                        "disturbance kind and move family in every set, seeds disjoint from "
                        "it; random:N+paper adds the paper's four)")
    p.add_argument("--trials", type=int, metavar="N",
                   help=f"completed trials, >= 1 (trial 0 is the defaults; default "
                        f"{TRIALS_BASE} + {TRIALS_PER_PARAM} per search parameter; for ipop "
                        f"the cap, default {TRIAL_CAP_FACTOR} x that: it stops when its "
                        "restarts converge)")
    p.add_argument("--sampler", choices=["auto", "tpe", "ipop", "cmaes"], default="auto",
                   help=f"search (default auto: tpe up to {TPE_MAX_PARAMS} search "
                        "parameters, ipop above: CMA-ES restarted with a doubled population "
                        "until a converged restart finds the best again within 0.5 %% "
                        "without improving it by 0.5 %%; cmaes: one CMA-ES run "
                        "of --trials)")
    p.add_argument("--coords", choices=list(COORDS), default="auto",
                   help="search coordinates (default auto: natural where the law has them, "
                        "wn and zeta per group and wi for PID-type laws, the damping bound as "
                        "zeta's lower edge; raw: the declared tunables)")
    p.add_argument("--seed", type=int, default=0, help="seed of the search (default 0)")
    p.add_argument("--start-from", type=Path, action="append", metavar="FILE.json",
                   dest="start_from", default=[],
                   help="parameters (a best_params.json, e.g. of a --gains scalar tune, or a "
                        "plain {param: value} file) evaluated as an extra trial after the "
                        "search, projected onto --gains; counts for the best, does not steer "
                        "the search (repeatable)")
    p.add_argument("--scenarios", type=options.name_list(["nominal", "disturbance", "payload",
                                              "disturbance+payload", "step", "sine"],
                                             "scenario"),
                   default=list(PAPER_SCENARIOS), metavar="A,B",
                   help="training scenarios of --train paper (default the paper's four: "
                        f"{','.join(PAPER_SCENARIOS)}; also step, sine)")
    options.add_move(p)
    from pumactl.hardware import HARDWARE

    p.add_argument("--hardware", default="puma", metavar="NAME|FILE.json",
                   help=f"hardware profile of the training runs: {', '.join(HARDWARE)} or a "
                        "JSON file (default puma: with ideal hardware only the parameter "
                        "bounds limit the gains)")
    p.add_argument("--chatter-share", type=options.bound_or_off, default=CHATTER_SHARE, metavar="F",
                   help="largest torque chatter of any joint in any training run as a fraction "
                        f"of that joint's torque limit (default {CHATTER_SHARE:g}; off: none)")
    p.add_argument("--chatter-bound", type=options.bound_or_off, default=None, metavar="NM",
                   help="largest overall RMS torque chatter of any training run [N·m] (the "
                        "first study's bound, 1; default off)")
    p.add_argument("--damping-min", type=options.bound_or_off, default=DAMPING_MIN, metavar="Z",
                   help="smallest damping ratio of the linearised nominal loop (default "
                        f"{DAMPING_MIN:g}; off: none)")
    p.add_argument("--saturation-bound", type=float, default=SATURATION_BOUND, metavar="F",
                   help="largest share of samples at a torque limit in any training run "
                        f"(default {SATURATION_BOUND:g})")
    p.add_argument("--batch", type=int, default=DEFAULT_BATCH, metavar="K",
                   help=f"TPE trials proposed per round, run together (default "
                        f"{DEFAULT_BATCH}; CMA-ES rounds are its generations)")
    options.add_execution(p, "batch runs each round's runs in lockstep; see sweep --help")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default out/tune_CONTROLLER; an existing tune with "
                        "the same settings resumes)")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh when DIR holds a tune with other settings")
    p.add_argument("--json", action="store_true",
                   help="print best_params.json's content as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl tune`` with the parsed ``args``; its exit status."""
    from pumactl.controllers.registry import file_stem
    from pumactl.tune import parse_train, tune

    args.controller = settings.controller(args, args.controller)
    if args.out is None:  # as bench and study have theirs
        args.out = Path("out") / f"tune_{file_stem(args.controller)}"
    settings.check_timing(args)
    if args.trials is not None and args.trials < 1:
        raise usage(args, f"--trials must be >= 1, got {args.trials}")
    if args.seed < 0:
        raise usage(args, f"--seed must be >= 0, got {args.seed}")
    if args.batch < 1:
        raise usage(args, f"--batch must be >= 1, got {args.batch}")
    if args.workers is not None and args.workers < 1:
        raise usage(args, f"--workers must be >= 1, got {args.workers}")
    constraints = settings.constraints(args)
    try:
        train = parse_train(args.train)
    except ValueError as exc:
        raise usage(args, f"--train: {one_line(exc)}") from None
    from pumactl.hardware import get_hardware

    try:
        hardware = get_hardware(args.hardware)
    except ValueError as exc:
        raise usage(args, f"--hardware: {one_line(exc)}") from None
    from pumactl.tune import default_budget

    n = args.trials or default_budget(args.controller, args.gains, sampler=args.sampler)
    from pumactl.params_file import load_params

    starts = []
    for path in args.start_from:
        try:
            starts.append(load_params(path, [args.controller], bounds=True)[1])
        except ValueError as exc:
            raise usage(args, f"--start-from: {one_line(exc)}") from None
    bar = output.run_bar("tune", n, disable=args.json, unit="trial")
    try:
        result = tune(args.controller, trials=n, seed=args.seed, out_dir=args.out,
                      hardware=hardware, train=train, scenarios=args.scenarios,
                      gains=args.gains, constraints=constraints, sampler=args.sampler,
                      duration_s=args.duration, hold_s=args.hold, backend=args.backend,
                      workers=args.workers, batch=args.batch, overwrite=args.overwrite,
                      progress=lambda d, n, b: bar.update_to(d, f"best {math.degrees(b):.4g} deg"),
                      start_from=starts, coords=args.coords)
    finally:
        bar.close()
    if args.json:
        output.print_json(args, result.summary)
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
        search = s.get("search")
        restarts = "" if search is None else (
            f" ({len(search['restarts'])} restarts, best per restart and how it ended: "
            + ", ".join(f"{math.degrees(r['best']):.4g} deg {r['end'] or 'running'}"
                        + (f" + polish ({r['polish']['trials']} trials)" if "polish" in r
                           else "")
                        for r in search["restarts"])
            + "; " + (f"stopped at the cap of {n} trials" if search["stop"] == "cap"
                      else "the last found the best again within 0.5 % and gained < 0.5 %")
            + ")")
        print(f"objective (mean RMS error) {math.degrees(result.objective):.6g} deg "
              f"(defaults: {default}); feasible: {feasible}; converged: "
              f"{'yes' if s['converged'] else 'no'}{restarts}"
              + (f"; near a bound: {', '.join(s['near_bound'])}" if s["near_bound"] else ""))
        if result.summary["best_trial"] == 0:
            print(f"no trial beat the defaults (trial 0): the defaults are reported; more "
                  f"--trials (here {n}) or other --scenarios may find better")
        for kind, path in result.files.items():
            print(f"wrote {kind}: {path}")
    return EXIT_OK
