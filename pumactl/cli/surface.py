"""``pumactl surface``: the FLC's control surface and membership functions. Its options
(:func:`add_parser`) and its handler (:func:`run`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pumactl.cli import output
from pumactl.cli.errors import EXIT_OK


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``pumactl surface`` and its options to ``sub``."""
    p = sub.add_parser(
        "surface", help="the FLC control surface and its membership functions",
        description="Draw the fuzzy controller's control surface (3-D and heat map) and "
                    "membership functions on the normalised universes.",
    )
    p.add_argument("--rules", choices=["paper", "diagonal"], default="paper",
                   help="rule table: the paper's Table 1 or the PD-like diagonal table "
                        "(default paper)")
    p.add_argument("--out", type=Path, default=Path("out/surface"), metavar="DIR",
                   help="output directory (default out/surface)")
    p.add_argument("--overwrite", action="store_true", help="replace existing files in --out")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``pumactl surface`` with the parsed ``args``; its exit status."""
    import numpy as np

    from pumactl import plots
    from pumactl.controllers import fuzzy
    from pumactl.io import prepare_output_dir
    from pumactl.reproduce import plot_flc_slices

    # the same names as pumactl reproduce gives the same figures
    names = ["flc_surface.png", "membership_functions.png", "table1_rules.png",
             "flc_surface_slices.png"]
    out = prepare_output_dir(args.out, names, overwrite=args.overwrite)
    output.hold_out(args, out)
    table = fuzzy.PAPER_RULE_TABLE if args.rules == "paper" else fuzzy.DIAGONAL_RULE_TABLE
    grid = np.linspace(-1.0, 1.0, 81)
    law = fuzzy.FuzzyLaw.matching_pd(rule_table=table)
    fx, fy = law.surface_slopes
    written = [
        plots.plot_control_surface(
            grid, grid, fuzzy.control_surface(grid, grid, table), out / names[0],
            f"FLC control surface ({args.rules} rule table; slopes at 0: "
            f"f_x = {fx:.4f}, f_y = {fy:.4f})", units=("", "", ""), overwrite=True),
        plots.plot_membership_functions(
            *fuzzy.membership_functions(), out / names[1],
            "Membership functions of e, Δe and u (normalised)", "normalised value",
            overwrite=True),
        plots.plot_rule_table(table, out / names[2], title=f"FLC rule base ({args.rules})",
                              overwrite=True),
        plot_flc_slices(out / names[3], table, args.rules),
    ]
    for path in written:
        print(f"wrote {path}")
    return EXIT_OK
