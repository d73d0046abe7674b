"""Print docs/tool-space.md's closing table: every built-in law with its default parameters on
the study's two tool-space tasks (``pumactl.tasks``: circle-at-speed on the nominal plant,
pick-and-place holding a 2 kg payload from the grasp to the release) on ``puma`` hardware,
errors at the flange in mm and degrees, RMS / max; then the wall time.

Usage: ``python scripts/tool_space_table.py [LAW,LAW,...]`` (default the eleven built-ins).
The same runs as ``pumactl bench --path circle-at-speed --scenarios nominal --hardware puma``
and ``pumactl bench --path pick-and-place --scenarios payload --payload-kg 2 --hardware puma``.
"""

import sys
import time

from pumactl.tasks import defaults_table

LAWS = ("pd", "pid", "flc", "fpid", "smc", "adaptive", "pbc", "dob", "pdg", "osc", "cpd")


def main(laws: str | None = None) -> None:
    names = LAWS if laws is None else tuple(n.strip() for n in laws.split(",") if n.strip())
    t0 = time.perf_counter()
    table = defaults_table(names)
    print(table, end="")
    print(f"\n{len(names)} laws x 2 tasks in {time.perf_counter() - t0:.1f} s wall")


if __name__ == "__main__":
    main(*sys.argv[1:2])
