"""The definition of the fuzzy system: labels, rule tables, universes and membership functions.

Everything here is data and its validation; no engine. The sets and the grid are the ones
both engines (:mod:`pumactl.controllers.fuzzy.skfuzzy_system` and
:mod:`pumactl.controllers.fuzzy.engine`) evaluate: 7 triangular sets ``NB NM NS ZE PS PM PB``
on the normalised universe ``np.linspace(-1, 1, n_points)`` (conventions in
:mod:`pumactl.controllers.fuzzy`).

scikit-fuzzy 0.5.0 behaviour worth knowing (checked against its source): the membership
arrays are ``trimf`` evaluated on the integer grid index (vertex ``k`` at index
``k·(n_points − 1)/6``), not on the float grid. On the float ``linspace`` grid, round-off
leaves 1e-16 residues at some support ends (e.g. PS at x = 0); scikit-fuzzy then turns a
1e-16 activation into a spurious upsampling point anywhere in the next grid cell, which moves
its output by up to ~4e-6 for inputs within one cell of such a point. On the index grid every
vertex and support end is exact and that artefact is gone (:func:`membership_functions`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from pumactl._validate import short_repr

RuleTable = tuple[tuple[str, ...], ...]
"""A 7×7 rule table: ``table[i][j]`` is the output label for e = LABELS[i], de = LABELS[j]."""

LABELS: tuple[str, ...] = ("NB", "NM", "NS", "ZE", "PS", "PM", "PB")
"""The 7 linguistic labels, negative big to positive big (index 0..6)."""

N_POINTS: int = 601
"""Default grid size of every universe (``np.linspace(-1, 1, N_POINTS)``, step 1/300).

``(N_POINTS − 1)`` is divisible by 12, so every set vertex (multiples of 1/3) and every
midpoint between neighbouring vertices (where two unclipped flanks cross) is a grid point.
"""

PAPER_RULE_TABLE: RuleTable = (
    ("NB", "NB", "NB", "NB", "NB", "NB", "NB"),
    ("NM", "NM", "NM", "NM", "NM", "NM", "NM"),
    ("NS", "NS", "NS", "NS", "NS", "NS", "NS"),
    ("NS", "NS", "NS", "ZE", "PS", "PS", "PS"),
    ("PS", "PS", "PS", "PS", "PS", "PS", "PS"),
    ("PM", "PM", "PM", "PM", "PM", "PM", "PM"),
    ("PB", "PB", "PB", "PB", "PB", "PB", "PB"),
)
"""The paper's Table 1 (rows: error NB..PB, columns: change of error NB..PB).

The blank cells of the published table (lost in the source) are filled with the row's
label, which every legible cell of those rows shows. Only the ZE row names Δe-dependent
outputs, so for |e_norm| ≥ 1/3 the output depends on Δe only through the largest Δe
membership (AND = min caps every rule by it): ∂f/∂de = 0 wherever that membership is at
least the e memberships, e.g. whenever Δe is within 1/6 of a vertex and e is midway between
two, and small elsewhere. Only near e = 0 does the law really use Δe: the paper's design.
"""

DIAGONAL_RULE_TABLE: RuleTable = tuple(
    tuple(LABELS[min(6, max(0, i + j - 3))] for j in range(7)) for i in range(7)
)
"""The usual PD-like table: output index ``clip((i − 3) + (j − 3), −3, 3) + 3``."""

# --------------------------------------------------------------------------- validation

def validate_rule_table(rule_table: Any) -> RuleTable:
    """Check a rule table and return it as a tuple of 7 tuples of 7 plain strings.

    Args:
        rule_table: 7 rows (error NB..PB) of 7 output labels (change of error NB..PB), each
            one of :data:`LABELS`; any nested sequence (lists, tuples, a 2-D string array).

    Returns:
        The table as ``tuple[tuple[str, ...], ...]``.

    Raises:
        ValueError: naming ``rule_table``: not 7×7, an entry that is not a string, or an
            unknown label (the message lists the valid labels).
    """
    expected = (f"a 7x7 table (rows: error NB..PB, columns: change of error NB..PB) of "
                f"labels from {LABELS}")
    if isinstance(rule_table, (str, bytes)) or not _is_sized_iterable(rule_table):
        raise ValueError(f"rule_table must be {expected}, got {short_repr(rule_table)}")
    rows = list(rule_table)
    if len(rows) != 7:
        raise ValueError(f"rule_table must be {expected}, got {len(rows)} rows: "
                         f"{short_repr(rule_table)}")
    out: list[tuple[str, ...]] = []
    for i, row in enumerate(rows):
        if isinstance(row, (str, bytes)) or not _is_sized_iterable(row):
            raise ValueError(f"rule_table must be {expected}; row {i} ({LABELS[i]}) is "
                             f"{short_repr(row)}")
        cells = list(row)
        if len(cells) != 7:
            raise ValueError(f"rule_table must be {expected}; row {i} ({LABELS[i]}) has "
                             f"{len(cells)} entries: {short_repr(row)}")
        for j, cell in enumerate(cells):
            if not isinstance(cell, str):
                raise ValueError(f"rule_table must be {expected}; entry [{i}][{j}] is not a "
                                 f"string: {short_repr(cell)}")
            if cell not in LABELS:
                raise ValueError(f"rule_table entry [{i}][{j}] = {cell!r} is not a known "
                                 f"label; valid labels: {', '.join(LABELS)}")
        out.append(tuple(str(c) for c in cells))
    return tuple(out)


def _is_sized_iterable(value: Any) -> bool:
    try:
        len(value)
        iter(value)
    except TypeError:
        return False
    return True


def validate_n_points(n_points: Any) -> int:
    """Check a universe grid size and return it as an ``int``.

    Args:
        n_points: number of grid points of ``np.linspace(-1, 1, n_points)``.

    Returns:
        ``n_points`` as an int.

    Raises:
        ValueError: naming ``n_points`` unless it is an integer ≥ 13 with
            ``(n_points − 1) % 12 == 0`` (every vertex and every midpoint between
            neighbouring vertices on the grid; e.g. 13, 121, 601, 1201).
    """
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)):
        raise ValueError(f"n_points must be an integer, got {short_repr(n_points)}")
    n = int(n_points)
    if n < 13 or (n - 1) % 12 != 0:
        raise ValueError(
            f"n_points must be an integer >= 13 with (n_points - 1) divisible by 12, so that "
            f"every set vertex and every midpoint between neighbouring vertices is a grid "
            f"point (e.g. 121, 601, 1201); got {n}"
        )
    return n


def validate_n_joints(n_joints: Any) -> int:
    """Return ``n_joints`` (lanes per engine call) as an int, or raise ``ValueError``."""
    if isinstance(n_joints, bool) or not isinstance(n_joints, (int, np.integer)) \
            or n_joints < 1:
        raise ValueError(f"n_joints must be a positive integer, got {short_repr(n_joints)}")
    return int(n_joints)


# ----------------------------------------------------------------- membership functions

def membership_functions(
    n_points: int = N_POINTS,
) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
    """The universe grid and the 7 membership functions (for plotting Figs 7, 8 and 10).

    The same sets are used for ``e``, ``de`` and ``u`` (all normalised).

    Args:
        n_points: grid size (see :func:`validate_n_points`).

    Returns:
        ``(universe, mfs)``: the (n_points,) grid ``np.linspace(-1, 1, n_points)`` and a dict
        label → (n_points,) membership degrees in [0, 1], in the order NB..PB. Each array is
        ``skfuzzy.trimf`` evaluated on the integer grid index with vertices at multiples of
        ``(n_points − 1)/6`` (the shoulders NB = ``[-1, -1, -2/3]``, PB = ``[2/3, 1, 1]`` in
        universe units), which makes vertices exactly 1 and support ends exactly 0.

    Raises:
        ValueError: bad ``n_points``.
    """
    import skfuzzy  # scikit-fuzzy is a slow import: only when it is used

    n = validate_n_points(n_points)
    m = (n - 1) // 6
    universe = np.linspace(-1.0, 1.0, n)
    index = np.arange(n, dtype=np.float64)
    mfs: dict[str, NDArray[np.float64]] = {}
    for k, label in enumerate(LABELS):
        abc = [max(0, (k - 1) * m), k * m, min(n - 1, (k + 1) * m)]
        mfs[label] = skfuzzy.trimf(index, abc)
    return universe, mfs


__all__ = [
    "DIAGONAL_RULE_TABLE", "LABELS", "N_POINTS", "PAPER_RULE_TABLE", "RuleTable",
    "membership_functions", "validate_n_joints", "validate_n_points", "validate_rule_table",
]
