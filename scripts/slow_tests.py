"""Write tests/slow_tests.txt, the tests the fast subset (``pytest -m "not slow"``) leaves out,
from the durations of a whole run.

Usage::

    .venv/bin/python -m pytest -q -n 2 --dist loadgroup --durations=0 > durations.log
    .venv/bin/python scripts/slow_tests.py durations.log [--threshold S] [--module-setup S]
        [--keep]

A test is slow when its setup + call + teardown took at least ``--threshold`` seconds
(default 5: measured under a load of ~16 on the shared 2-core machine, about 0.8 s quiet); a
whole module is slow when one test's *setup* took ``--module-setup`` seconds or more (default
20): a module-scoped fixture (a reproduce run, a wheel build) that would otherwise move to the
next test of the module. Tests added since the log are fast until the list is made again, or
until a run of the fast subset itself (``-m "not slow" --durations=0``) is given with
``--keep``, which adds its slow tests to the list instead of replacing it.
"""

from __future__ import annotations

import argparse
import re
from collections import defaultdict
from pathlib import Path

LIST = Path(__file__).resolve().parents[1] / "tests" / "slow_tests.txt"
_LINE = re.compile(r"^(\d+(?:\.\d+)?)s (setup|call|teardown)\s+(\S+)$")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("log", type=Path, help="output of pytest --durations=0")
    parser.add_argument("--threshold", type=float, default=5.0, metavar="S")
    parser.add_argument("--module-setup", type=float, default=20.0, metavar="S")
    parser.add_argument("--keep", action="store_true",
                        help="add to the current list instead of replacing it")
    args = parser.parse_args()
    per_test: dict[str, float] = defaultdict(float)
    modules: set[str] = set()
    for line in args.log.read_text(encoding="utf-8").splitlines():
        m = _LINE.match(line.strip())
        if not m:
            continue
        seconds, phase, nodeid = float(m.group(1)), m.group(2), m.group(3)
        # pytest-xdist before 3.9 appended "@group" to the ids of --dist loadgroup
        if "@" in nodeid and nodeid.rfind("@") > nodeid.rfind("]"):
            nodeid = nodeid[:nodeid.rfind("@")]
        per_test[nodeid] += seconds
        if phase == "setup" and seconds >= args.module_setup:
            modules.add(nodeid.split("::")[0])
    if not per_test:
        raise SystemExit(f"{args.log}: no '--durations=0' lines found")
    slow = sorted(n for n, s in per_test.items()
                  if s >= args.threshold and n.split("::")[0] not in modules)
    kept: list[str] = []
    if args.keep and LIST.is_file():
        kept = [line for line in LIST.read_text(encoding="utf-8").splitlines()
                if line.strip() and not line.startswith("#")]
        modules |= {k for k in kept if "::" not in k}
        slow = sorted(set(slow) | {k for k in kept if "::" in k})
    fast = sum(s for n, s in per_test.items()
               if n not in slow and n.split("::")[0] not in modules)
    old_head = [line for line in (LIST.read_text(encoding="utf-8").splitlines()
                                  if kept else []) if line.startswith("#")]
    head = [*old_head, f"# made by scripts/slow_tests.py from a --durations=0 log (--threshold "
            f"{args.threshold:g} s, --module-setup {args.module_setup:g} s): the tests that",
            '# `pytest -m "not slow"` leaves out; a line is a test id or a whole module',
            f"# {len(modules)} modules, {len(slow)} tests; the rest took {fast:.0f} s of "
            f"{sum(per_test.values()):.0f} s in that run" + (" (added to the list above)"
                                                            if kept else "")]
    LIST.write_text("\n".join([*head, *sorted(modules), *slow]) + "\n", encoding="utf-8")
    print(f"wrote {LIST}: {len(modules)} modules, {len(slow)} tests")


if __name__ == "__main__":
    main()
