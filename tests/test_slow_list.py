"""The fast subset's list (``tests/slow_tests.txt``) names only tests that exist: a renamed or
deleted test must leave the list too, or the fast subset silently grows."""

from __future__ import annotations

import re
from pathlib import Path

from conftest import slow_ids

ROOT = Path(__file__).resolve().parents[1]


def test_every_line_of_the_slow_list_names_a_test_function_or_module() -> None:
    stale = []
    for entry in sorted(slow_ids()):
        path, _, name = entry.partition("::")
        file = ROOT / path
        if not file.is_file():
            stale.append(entry)
            continue
        function = name.split("[")[0]
        if function and not re.search(rf"^def {re.escape(function)}\(", file.read_text(
                encoding="utf-8"), re.M):
            stale.append(entry)
    assert stale == [], f"tests/slow_tests.txt names tests that do not exist: {stale[:5]}"


def test_the_slow_marker_is_declared_for_the_fast_subset() -> None:
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert 'markers = ["slow:' in text
