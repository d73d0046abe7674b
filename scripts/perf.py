"""Benchmark the step loop, the fuzzy engines and rendering (see :mod:`pumactl.perf`).

Usage::

    .venv/bin/python scripts/perf.py [--json] [--quick] [--out FILE]
        [--repeats N] [--steps N]

Prints the table of :func:`pumactl.perf.format_table` (or, with ``--json``, the report of
:func:`pumactl.perf.run_perf`); ``--out FILE`` also writes the JSON report to ``FILE``.
Progress goes to stderr. Exit code 0, or 2 for a bad argument.
"""

from __future__ import annotations

import sys

from pumactl.perf import main

if __name__ == "__main__":
    sys.exit(main())
