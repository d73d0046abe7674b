"""Cost of the general ``.fis`` engine per control step (6 joints) against the rule count:
the measurement behind ``MAX_FIS_RULES`` in pumactl/controllers/fuzzy/fis.py (issue 30).

Run: ``python scripts/fis_rule_cost.py`` (the paper's 49 rules repeated with weight 0.5, so
the closed-form engine does not apply and the general one runs every rule).
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np

from pumactl.controllers.fuzzy.fis import _Parser

PAPER = Path(__file__).resolve().parents[1] / "tests" / "data" / "paper_flc.fis"


def main() -> None:
    head, rules = PAPER.read_text().split("[Rules]")
    lines = [ln for ln in rules.strip().splitlines() if ln.strip()]
    e, de, out = np.linspace(-0.5, 0.5, 6), np.linspace(0.3, -0.3, 6), np.zeros(6)
    for n in (49, 225, 625, 4900):
        body = "\n".join(lines[i % len(lines)].replace("(1)", "(0.5)") for i in range(n))
        text = re.sub(r"NumRules=\d+", f"NumRules={n}", head) + "[Rules]\n" + body + "\n"
        parser = _Parser("bench.fis", text)
        parser.max_rules = n  # past the bound: this measures why there is one
        engine = parser.system().engine("fast")
        engine.evaluate(e, de, out)
        k = 20
        t0 = time.perf_counter()
        for _ in range(k):
            engine.evaluate(e, de, out)
        print(f"{n:5d} rules  {type(engine).__name__}  "
              f"{(time.perf_counter() - t0) / k * 1e3:7.2f} ms per control step")


if __name__ == "__main__":
    main()
