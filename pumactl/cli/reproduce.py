"""``pumactl reproduce``: regenerate everything the paper shows. Its options (:func:`add_parser`)
and its handler (:func:`run`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pumactl.cli import options, output, settings
from pumactl.cli.errors import EXIT_OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl reproduce`` and its options to ``sub``."""
    p = sub.add_parser(
        "reproduce", help="regenerate everything the paper shows (figures, tables, video)",
        description="Run PD-CTC, PID-CTC and FLC in the paper's four scenarios and write "
                    "every figure, the rule table, the disturbance computation, the metrics "
                    "table, a verdict and a comparison video, linked from DIR/index.md and "
                    "DIR/index.html (a self-contained page for a browser).",
    )
    p.add_argument("--out", type=Path, default=Path("out/paper"), metavar="DIR",
                   help="output directory (default out/paper)")
    options.add_move(p, ", as in the paper")
    p.add_argument("--no-video", action="store_true",
                   help="skip the comparison video (the slowest part; rendered by one "
                        "process per core while the figures are drawn)")
    p.add_argument("--with", dest="extra", type=options.controller_name, action="append",
                   metavar="NAME", default=[],
                   help="also run this controller (fpid, or package.module:ClassName) and draw "
                        "it in the comparison figures and the results table; may be repeated")
    options.add_hardware(p)
    options.add_params(p)
    p.add_argument("--overwrite", action="store_true", help="replace existing files in --out")
    p.set_defaults(func=run, dt=0.001, control_every=1)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl reproduce`` with the parsed ``args``; its exit status."""
    from pumactl.controllers.registry import PAPER_CONTROLLERS
    from pumactl.reproduce import reproduce

    config = settings.config(args)
    extra = [settings.controller(args, c, "--with") for c in args.extra]
    params = settings.gains(args, [*PAPER_CONTROLLERS, *extra])
    output.hold_out(args, args.out)
    info = reproduce(args.out, duration_s=args.duration, hold_s=args.hold,
                     hardware=config.hardware, controller_params=params, extra=extra,
                     video=not args.no_video, overwrite=args.overwrite, command=args.argv,
                     progress=lambda msg: print(f"pumactl reproduce: {msg}", file=sys.stderr))
    print(info["verdict"])
    print(f"wrote {len(info['files'])} files; open {info['out'] / 'index.html'} in a browser "
          f"(or read {info['out'] / 'index.md'})")
    return EXIT_OK
