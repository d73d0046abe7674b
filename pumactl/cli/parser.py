"""The ``pumactl`` parser: every command's own module (``pumactl/cli/COMMAND.py``) adds its
sub-parser, in the order ``pumactl --help`` lists them.

A command module has ``add_parser(sub)`` (its options, beside its handler, with
``func=run`` as the parser's default) and ``run(args) -> int`` (its exit status). A new
command is a new module here and one entry in :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse

from pumactl import __version__
from pumactl.cli import (
    bench,
    fk,
    ik,
    options,
    perf,
    reproduce,
    simulate,
    study,
    surface,
    sweep,
    tune,
    video,
    view,
)

COMMANDS = (simulate, bench, reproduce, video, view, surface, sweep, tune, study, perf, ik, fk)
"""The command modules in the order of ``pumactl --help``."""


def build_parser() -> argparse.ArgumentParser:
    """The ``pumactl`` parser with every command of :data:`COMMANDS`."""
    parser = options.Parser(
        prog="pumactl",
        description="PUMA 560 (AKB) in MuJoCo: computed-torque and fuzzy-logic control.",
    )
    parser.add_argument("--version", action="version", version=f"pumactl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=options.Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser
