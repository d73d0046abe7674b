"""``pumactl simulate``: run one controller in one scenario. Its options (:func:`add_parser`) and
its handler (:func:`run`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from pumactl.cli import options, output, settings
from pumactl.cli.errors import EXIT_OK, UsageError, usage


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl simulate`` and its options to ``sub``."""
    from pumactl.scenarios import DEFAULT_SCENARIOS, SCENARIOS

    ctrl_help = options.controller_help()

    p = sub.add_parser(
        "simulate", help="run one controller in one scenario",
        description="Run one closed-loop simulation and report its metrics. "
                    "Errors are e = q_d - q [rad].",
    )
    p.add_argument("--controller", type=options.controller_name, default="pd", metavar="NAME",
                   help=f"controller (default pd). {ctrl_help}; or "
                        "package.module:ClassName for your own OuterLoopLaw or TorqueLaw "
                        "(its keyword parameters through --params)")
    p.add_argument("--scenario", choices=list(SCENARIOS), default=None, metavar="NAME",
                   help="what the plant carries and what disturbs it (default "
                        f"{DEFAULT_SCENARIOS['simulate']}); one "
                        f"of: {', '.join(SCENARIOS)}")
    options.add_timing(p)
    options.add_scenario_options(p)
    options.add_gains(p)
    options.add_params(p)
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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl simulate`` with the parsed ``args``; its exit status."""
    from pumactl.io import prepare_output_dir
    from pumactl.sim.serial import simulate

    args.controller = settings.controller(args, args.controller)
    config = settings.config(args)
    gains = settings.gains(args).get(args.controller, {})
    if args.video and args.out is None:
        raise UsageError("pumactl simulate: --video needs --out DIR")
    if args.decimate < 1:
        raise usage(args, f"--decimate must be an integer >= 1, got {args.decimate}")
    if args.decimate > 1 and args.out is None:
        raise usage(args, "--decimate needs --out DIR (it thins the saved log)")
    scenario = settings.scenario(args, settings.scenario_name(args))
    from pumactl.replay import OUTPUT_NAMES as REPLAY_FILES

    outputs = ["run.npz", "run.csv", "run.json", "tracking.png", "tool_path.png",
               "signals.png", "index.html", *REPLAY_FILES] + (["run.mp4"] if args.video else [])
    if args.out is not None:
        # what the run's outputs need, checked before the run, not after it
        output.check_writable_dir(args.out, "simulate", "--out")
        if args.video:
            output.check_can_render(args)
        prepare_output_dir(args.out, outputs, overwrite=args.overwrite)
        output.hold_out(args, args.out)
    progress = None if args.json else output.progress_bar("simulate")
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
        output.print_json(args, report)
    else:
        print(output.metrics_table(report))
        if settings.scenario_note(args):
            print(f"scenario {args.scenario}{settings.scenario_note(args)}")
        for kind, path in files.items():
            print(f"wrote {kind}: {path}")
    return EXIT_OK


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
        from pumactl.render import render_result_video

        files["video"] = str(render_result_video(args.out / "run.mp4", result,
                                                 overwrite=args.overwrite))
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
        Section("Metrics", f"<pre>{html.escape(output.metrics_table(r))}</pre>"),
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
