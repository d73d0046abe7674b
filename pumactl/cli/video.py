"""``pumactl video``: an MP4 of a run or of the three controllers. Its options (:func:`add_parser`)
and its handler (:func:`run`).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from pumactl.cli import options, output, settings
from pumactl.cli.errors import EXIT_OK, UsageError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl video`` and its options to ``sub``."""
    from pumactl.scenarios import DEFAULT_SCENARIOS, SCENARIOS

    p = sub.add_parser(
        "video", help="an MP4 of a run (or of all three controllers side by side)",
        description="Simulate and render an MP4 with a translucent ghost arm at the "
                    "reference pose and an overlay (time, controller, scenario, error).",
    )
    p.add_argument("--controller", type=options.controller_name, default="pd", metavar="NAME",
                   help="controller to show (default pd; see simulate --help); ignored with "
                        "--compare")
    p.add_argument("--compare", action="store_true",
                   help="render PD-CTC, PID-CTC and FLC side by side")
    p.add_argument("--scenario", choices=list(SCENARIOS), default=None,
                   metavar="NAME", help=f"scenario (default {DEFAULT_SCENARIOS['video']})")
    options.add_timing(p)
    options.add_scenario_options(p)
    options.add_gains(p)
    options.add_params(p)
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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl video`` with the parsed ``args``; its exit status."""
    from pumactl.controllers.registry import PAPER_CONTROLLERS, label
    from pumactl.sim.serial import simulate

    config = settings.config(args)
    settings.scenario_name(args)
    controllers = list(PAPER_CONTROLLERS) if args.compare else \
        [settings.controller(args, args.controller)]
    params = settings.gains(args, controllers)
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
    output.check_writable_dir(args.out.parent, "video", "--out")
    if args.out.exists() and not args.overwrite:
        from pumactl.io import OutputExistsError

        raise OutputExistsError(f"{args.out} already exists; pass --overwrite or choose "
                                "another --out")
    output.check_can_render(args)
    output.hold_out(args, args.out.parent)  # one video at a time into a folder
    from pumactl import render

    scenario = settings.scenario(args, args.scenario)
    def say(msg: str) -> None:  # one line per slow stage; the frames get a bar on a terminal
        print(f"pumactl video: {msg}", file=sys.stderr, flush=True)

    say(f"simulating {', '.join(label(c) for c in controllers)} in {args.scenario}"
        f"{settings.scenario_note(args)}")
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
        # the run's labels, tool point, payload and, on a path that grasps, when it is held
        path = render.render_result_video(args.out, runs[0], options,
                                          overwrite=args.overwrite, progress=True)
    print(f"wrote video: {path}")
    return EXIT_OK


def video_name(controller: str, scenario: str, compare: bool) -> str:
    """``pumactl video``'s default file name: ``compare_SCENARIO.mp4`` or
    ``CONTROLLER_SCENARIO.mp4`` (a plugin's colon as ``-``:
    :func:`~pumactl.controllers.registry.file_stem`; other characters than letters, digits,
    ``.+-`` as ``_``)."""
    from pumactl.controllers.registry import file_stem

    stem = f"compare_{scenario}" if compare else f"{file_stem(controller)}_{scenario}"
    return re.sub(r"[^\w.+-]", "_", stem) + ".mp4"
