"""``pumactl sweep``: many runs over payload, disturbance, model error and gains. Its options
(:func:`add_parser`) and its handler (:func:`run`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pumactl.cli import options, output, settings
from pumactl.cli.errors import EXIT_OK, UsageError, one_line, usage


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl sweep`` and its options to ``sub``."""
    from pumactl.controllers.registry import PAPER_CONTROLLERS

    CONTROLLERS = options.builtin_descriptions()  # noqa: N806

    from pumactl.sweep import SAMPLE_FIELDS

    p = sub.add_parser(
        "sweep", help="many runs over payload, disturbance, model error and gains",
        description="Run a grid (or a seeded random sample) of scenarios for each "
                    "controller; append one row per run to DIR/sweep.csv (an interrupted "
                    "sweep resumes where it stopped: finished runs are never redone or "
                    "lost) and draw heat maps of a metric over two axes per controller.",
    )
    p.add_argument("--controllers", type=options.controller_list,
                   default=list(PAPER_CONTROLLERS), metavar="A,B",
                   help=f"comma-separated controllers (default {','.join(PAPER_CONTROLLERS)}; "
                        f"all built-in: {','.join(CONTROLLERS)}; or package.module:Class)")
    axes = p.add_argument_group(
        "grid axes", "comma-separated values; the grid is their cartesian product")
    axes.add_argument("--payload-kg", type=options.number_list, default=[0, 2, 4, 6, 8, 10],
                      metavar="LIST",
                      help="payload mass on link 6 at [0,0,0.1] m [kg], 0..10 "
                           "(default 0,2,4,6,8,10)")
    axes.add_argument("--disturbance-scale", type=options.number_list,
                      default=[0, 0.1, 0.2, 0.3, 0.4, 0.5], metavar="LIST",
                      help="constant joint torque as a fraction of the move's peak torque, "
                           "0..0.5; 0.1 is the paper's tau_d (default 0,0.1,...,0.5)")
    axes.add_argument("--mass-error", type=options.number_list, default=[0.0], metavar="LIST",
                      help="nominal-model mass/inertia error, -0.2..0.2 (0.2: the controller "
                           "believes the links 20%% heavier) (default 0)")
    axes.add_argument("--gain-scale", type=options.number_list, default=[1.0], metavar="LIST",
                      help="factor on every default gain, 0.1..10 (default 1)")
    axes.add_argument("--noise-scale", type=options.number_list, default=[0.0], metavar="LIST",
                      help="seeded 5 Hz band-limited torque noise, RMS as a fraction of peak "
                           "torque, 0..0.5 (default 0)")
    options.add_gains(p)
    options.add_params(p)
    p.add_argument("--random", type=int, metavar="N",
                   help="instead of the grid, N seeded random samples with every axis drawn "
                        "uniformly in the range of its LIST (min..max)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random sample (default 0)")
    options.add_timing(p)
    options.add_execution(p, "batch: many runs in lockstep on mujoco.batch, every core, the "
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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl sweep`` with the parsed ``args``; its exit status."""
    from pumactl import sweep

    # load user laws first: the map names below are built from the registry
    args.controllers = [settings.controller(args, c, "--controllers") for c in args.controllers]
    settings.check_timing(args)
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
    sweep.check_laws(specs)  # bad parameters (a --fis that is no .fis): before any file
    output.hold_out(args, args.out)
    kind = "scatter plot" if args.random is not None else "heat map"
    # the figures and the page are this sweep's: a rerun of it (a resume) redraws them,
    # another sweep refuses to replace them without --overwrite
    drawn_by = outputs.settings_of([s.key() for s in specs], x=args.x, y=args.y,
                                   metric=args.metric, figure=kind, figures=maps)
    outputs.check_outputs(args.out, drawn_by, overwrite=args.overwrite)
    csv_path = args.out / "sweep.csv"
    rows = sweep.run_sweep(specs, csv_path, backend=args.backend, workers=args.workers,
                           address=args.address, progress=not args.json)
    draw = sweep.write_scatters if args.random is not None else sweep.write_heatmaps
    drawn = draw(rows, args.out, x=args.x, y=args.y, metric=args.metric, overwrite=True,
                 controllers=args.controllers)
    outputs.record_drawn(args.out, drawn_by, drawn)
    page = outputs.sweep_report(args.out, rows, drawn, controllers=args.controllers,
                                metric=args.metric, kind=kind, command=args.argv)
    heatmaps = [str(p) for p in drawn]
    if args.json:
        output.print_json(args, {"csv": str(csv_path), "rows": len(rows), "heatmaps": heatmaps,
                           "html": str(page)})
    else:
        print(f"{len(specs)} runs in {csv_path} ({len(rows)} rows)")
        for path in heatmaps:
            print(f"wrote {kind}: {path}")
        print(f"wrote page: {page}")
    return EXIT_OK


def _with_hardware_and_params(args: argparse.Namespace, specs: list[Any]) -> list[Any]:
    """The sweep's specs on ``--hardware`` with the ``--params``/gain-flag base parameters
    (which ``gain_scale`` then multiplies)."""
    import dataclasses

    from pumactl.hardware import get_hardware

    try:
        hw = get_hardware(args.hardware)
    except ValueError as exc:
        raise usage(args, f"--hardware: {one_line(exc)}") from None
    per = settings.gains(args, args.controllers)
    if hw == get_hardware("ideal") and not per:
        return specs
    return [dataclasses.replace(s, hardware=hw, params=per.get(s.controller, {}))
            for s in specs]
