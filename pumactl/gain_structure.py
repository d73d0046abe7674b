"""Gain structure: how many values a law's tunable parameters get across the six joints.

A law declares its tunables once, as scalars (:attr:`ControllerEntry.tunable`: pd ``kp, kv``;
flc ``e_scale, de_scale, u_scale``; a user law whatever it declares). A *gain structure*
says which joints share a value:

==========  =============================  ==============================================
structure   groups of joints               search parameters per tunable ``p``
==========  =============================  ==============================================
``scalar``  (j1–j6)                        ``p`` (one value for all six joints)
``groups``  arm (j1–j3), wrist (j4–j6)     ``p__arm``, ``p__wrist``
``joint``   each joint alone               ``p__j1`` … ``p__j6``
==========  =============================  ==============================================

:func:`expand` turns a law's tunables into the search parameters of a structure (same range
and scale as the tunable they come from), :func:`assemble` turns the searched values back
into the law's keywords (a number for ``scalar``, six numbers otherwise) and :func:`flatten`
goes the other way (a law's keywords to the search parameters of a structure). Nothing here
knows a particular law: any law's declared tunables expand alike.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["GAIN_STRUCTURES", "SearchParam", "assemble", "expand", "flatten", "groups_of"]

GAIN_STRUCTURES: dict[str, tuple[tuple[str, tuple[int, ...]], ...]] = {
    "scalar": (("", (0, 1, 2, 3, 4, 5)),),
    "groups": (("arm", (0, 1, 2)), ("wrist", (3, 4, 5))),
    "joint": tuple((f"j{i + 1}", (i,)) for i in range(6)),
}
"""Each structure's groups: ``(suffix, joint indices)`` (0-based joint indices)."""

_SEP = "__"


@dataclass(frozen=True)
class SearchParam:
    """One search parameter: a tunable of the law restricted to a group of joints.

    Attributes:
        name: the search name (``kp`` for ``scalar``, ``kp__arm``, ``kp__j5``...).
        tunable: the law's :class:`~pumactl.controllers.registry.Tunable` it comes from
            (its range and scale apply).
        joints: the 0-based joints this value applies to.
    """

    name: str
    tunable: Any
    joints: tuple[int, ...]


def groups_of(structure: str) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """The groups of ``structure``.

    Raises:
        ValueError: an unknown structure (lists the valid ones).
    """
    try:
        return GAIN_STRUCTURES[structure]
    except (KeyError, TypeError):
        raise ValueError(f"gain structure must be one of {', '.join(GAIN_STRUCTURES)}, got "
                         f"{structure!r}") from None


def expand(tunables: Sequence[Any], structure: str) -> list[SearchParam]:
    """The search parameters of ``tunables`` under ``structure``, tunable by tunable, group
    by group (``scalar`` keeps the tunables' own names; a tunable with ``per_joint`` false, a
    scalar of the whole law, stays one parameter under every structure)."""
    out = []
    groups = groups_of(structure)
    for t in tunables:
        for suffix, joints in (groups if getattr(t, "per_joint", True) else
                               GAIN_STRUCTURES["scalar"]):
            out.append(SearchParam(t.name + (_SEP + suffix if suffix else ""), t, joints))
    return out


def assemble(values: Mapping[str, float], tunables: Sequence[Any], structure: str
             ) -> dict[str, Any]:
    """The law's keywords from the searched ``values``: ``{p: x}`` for ``scalar``,
    ``{p: [6 floats]}`` otherwise (each joint the value of its group).

    Raises:
        ValueError: a search parameter missing from ``values``.
    """
    out: dict[str, Any] = {}
    per: dict[str, list[float]] = {}
    for sp in expand(tunables, structure):
        if sp.name not in values:
            raise ValueError(f"missing value for search parameter {sp.name!r}")
        x = float(values[sp.name])
        if structure == "scalar" or not getattr(sp.tunable, "per_joint", True):
            out[sp.tunable.name] = x
            continue
        row = per.setdefault(sp.tunable.name, [float("nan")] * 6)
        for j in sp.joints:
            row[j] = x
    out.update(per)
    return out


def flatten(params: Mapping[str, Any], tunables: Sequence[Any], structure: str
            ) -> dict[str, float]:
    """The search values of ``structure`` from a law's keywords (a number or six per
    tunable): each group's value is the geometric mean of its joints' values for a log-scale
    tunable, the arithmetic mean otherwise (exact when the joints of a group share it).

    Raises:
        ValueError: a tunable missing from ``params`` or not one or six finite numbers.
    """
    out = {}
    for sp in expand(tunables, structure):
        name = sp.tunable.name
        if name not in params:
            raise ValueError(f"missing parameter {name!r}")
        arr = np.broadcast_to(np.asarray(params[name], dtype=np.float64), (6,)) \
            if np.ndim(params[name]) == 0 or np.size(params[name]) == 6 else None
        if arr is None or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be a finite number or 6 finite numbers, got "
                             f"{params[name]!r}")
        sel = arr[list(sp.joints)]
        if np.all(sel == sel[0]):
            out[sp.name] = float(sel[0])
        elif sp.tunable.log:
            out[sp.name] = float(np.exp(np.mean(np.log(sel))))
        else:
            out[sp.name] = float(np.mean(sel))
    return out


