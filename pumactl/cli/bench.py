"""``pumactl bench``: the controller × scenario matrix. Its options (:func:`add_parser`) and its
handler (:func:`run`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from pumactl.cli import options, output, settings
from pumactl.cli.errors import EXIT_OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl bench`` and its options to ``sub``."""
    from pumactl.controllers.registry import PAPER_CONTROLLERS
    from pumactl.scenarios import SCENARIOS

    CONTROLLERS = options.builtin_descriptions()  # noqa: N806

    p = sub.add_parser(
        "bench", help="the controller x scenario matrix: tables and a bar chart",
        description="Run every controller in every scenario; write results.csv, "
                    "results.json, results.md, rms_error_bars.png and index.html (the report "
                    "for a browser) to --out.",
    )
    p.add_argument("--controllers", type=options.controller_list,
                   default=list(PAPER_CONTROLLERS), metavar="A,B",
                   help=f"comma-separated controllers (default {','.join(PAPER_CONTROLLERS)}; "
                        f"all built-in: {','.join(CONTROLLERS)}; or package.module:Class)")
    from pumactl.scenarios import PAPER_SCENARIOS

    p.add_argument("--scenarios", type=options.name_list(list(SCENARIOS), "scenario"),
                   default=list(PAPER_SCENARIOS), metavar="A,B",
                   help="comma-separated scenarios (default the paper's four: "
                        f"{','.join(PAPER_SCENARIOS)}; all: {','.join(SCENARIOS)})")
    options.add_timing(p)
    options.add_scenario_options(p)
    options.add_gains(p)
    options.add_params(p)
    p.add_argument("--out", type=Path, default=Path("out/bench"), metavar="DIR",
                   help="output directory (default out/bench)")
    p.add_argument("--overwrite", action="store_true", help="replace existing files in --out")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object {\"rows\": [...], \"files\": {...}} on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl bench`` with the parsed ``args``; its exit status."""
    from pumactl.io import prepare_output_dir
    from pumactl.matrix import (
        MATRIX_FILES,
        bench_report,
        rows_to_markdown,
        run_matrix,
        tool_rows_to_markdown,
        write_matrix,
    )

    args.controllers = [settings.controller(args, c, "--controllers") for c in args.controllers]
    config = settings.config(args)
    params = settings.gains(args, args.controllers)
    from pumactl.replay import OUTPUT_NAMES as REPLAY_FILES

    prepare_output_dir(args.out, [*MATRIX_FILES, "index.html", *REPLAY_FILES],
                       overwrite=args.overwrite)
    output.hold_out(args, args.out)
    total = len(args.controllers) * len(args.scenarios)
    bar = output.run_bar("bench", total, disable=args.json)
    runs: list[Any] = []  # for the 3D replay
    try:
        rows = run_matrix(args.controllers, [settings.scenario(args, s) for s in args.scenarios],
                          config, params=params,
                          progress=lambda done, n, label: bar.update_to(done, label),
                          on_result=runs.append)
    finally:
        bar.close()
    files = {k: str(v) for k, v in write_matrix(rows, args.out, overwrite=True).items()}
    files["html"] = str(bench_report(args.out, rows, runs=runs, command=args.argv))
    if args.json:
        output.print_json(args, {"rows": rows, "files": files})
    else:
        print(rows_to_markdown(rows), end="")
        print("\nErrors at the tool:\n" + tool_rows_to_markdown(rows), end="")
        for kind, path in files.items():
            print(f"wrote {kind}: {path}")
    return EXIT_OK
