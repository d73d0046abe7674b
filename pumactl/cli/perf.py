"""``pumactl perf``: the speed benchmark. Its options (:func:`add_parser`) and its handler
(:func:`run`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pumactl.cli import output
from pumactl.cli.errors import EXIT_OK, UsageError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl perf`` and its options to ``sub``."""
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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl perf`` with the parsed ``args``; its exit status."""
    from pumactl import perf
    from pumactl.io import OutputExistsError, atomic_write_text, json_text

    if args.out is not None and args.out.is_dir():
        raise UsageError(f"pumactl perf: --out must be a file, {str(args.out)!r} is a directory")
    if args.out is not None and args.out.exists() and not args.overwrite:
        raise OutputExistsError(f"{args.out} already exists; pass --overwrite or choose "
                                "another --out")
    if args.out is not None:
        output.check_writable_dir(args.out.parent, "perf", "--out")
        output.hold_out(args, args.out.parent)
    report = perf.run_perf(quick=args.quick,
                           progress=None if args.json else perf.show_progress)
    if args.out is not None:
        atomic_write_text(args.out, json_text(report, indent=1))
    if args.json:
        output.print_json(args, report)
    else:
        print(perf.format_table(report))
    return EXIT_OK
