"""The fast engine for any accepted ``.fis`` system: scikit-fuzzy's ``compute()``, vectorised.

:class:`FisEngine` evaluates a :class:`~pumactl.controllers.fuzzy.fis.FisSystem` for all
lanes at once with the operations scikit-fuzzy 0.5 performs, in NumPy, so that a MATLAB user's
system (Gaussian sets, product AND, bisector...) runs in the loop at about a hundred times
scikit-fuzzy's speed with its numbers (agreement ~1e-15, tested). Per lane:

1. inputs clipped to the universe [-1, 1], memberships by linear interpolation of the sampled
   sets (``interp_membership``);
2. each rule's strength: the file's AND (``fmin``/product) or OR (``fmax``/probor) of its
   antecedents (NOT = ``1 − μ``, don't-care left out), times its weight; per output set the
   clip level is the ``fmax`` of the strengths of its rules;
3. the output universe upsampled as ``find_memberships`` does: the grid plus, for every set
   that some rule names, the linearly interpolated points where its sampled values cross its
   clip level (``_interp_universe_fast``; the sets here are unimodal, so at most two per set
   — checked at construction); the aggregate ``max_k min(c_k, μ_k(x))`` sampled there;
4. ``defuzz`` on those samples: centroid and bisector with scikit-fuzzy's own piecewise
   rectangle/triangle/trapezoid formulas (including its bisector's quirk of reading the
   running area of a skipped zero-height segment as 0), ``mom``/``som``/``lom`` on the
   distinct sample points.

A lane whose every rule has zero strength has no output (scikit-fuzzy returns none): the
engine raises ``RuntimeError`` there, as :class:`SkfuzzyEngine` does. A NaN input gives NaN.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl.controllers.fuzzy.rules import N_POINTS, validate_n_joints, validate_n_points

__all__ = ["FisEngine"]

_EPS = np.finfo(float).eps


class FisEngine:
    """Vectorised scikit-fuzzy evaluation of a ``.fis`` system (see the module).

    Args:
        fis: the :class:`~pumactl.controllers.fuzzy.fis.FisSystem`.
        n_points: universe grid size (as for the other engines).
        n_joints: lanes per :meth:`evaluate` call.

    Raises:
        ValueError: bad ``n_points``/``n_joints``, or an output set whose samples are not
            unimodal (impossible for the accepted set types).
    """

    name = "fast"

    def __init__(self, fis: Any, n_points: int = N_POINTS, *, n_joints: int = 6) -> None:
        self.fis = fis
        self.rule_table = fis.rule_table()
        self.n_points: int = validate_n_points(n_points)
        self.n_joints: int = validate_n_joints(n_joints)
        n = self.n_points
        self._universe = np.linspace(-1.0, 1.0, n)
        self._mf_in = [np.stack(list(fis.membership_arrays(v, n).values())) for v in fis.inputs]
        out_mf = np.stack(list(fis.membership_arrays(fis.output, n).values()))
        used = sorted({r.consequent - 1 for r in fis.rules})
        self._used = np.array(used)
        self._mf_out = out_mf[self._used]                   # (K, n): sets some rule names
        for k, row in zip(used, self._mf_out, strict=True):
            peak = int(np.argmax(row))
            if np.any(np.diff(row[:peak + 1]) < 0) or np.any(np.diff(row[peak:]) > 0):
                raise ValueError(f"output set {fis.output.mfs[k].name!r} is not unimodal on "
                                 f"the grid; the fast engine needs unimodal sets")
        self._rules = fis.rules
        self._rule_row = np.array([used.index(r.consequent - 1) for r in fis.rules])
        self._and = np.fmin if fis.and_method == "min" else np.multiply
        self._or = np.fmax if fis.or_method == "max" else _probor
        self._method = fis.defuzz_method

    def evaluate(self, e_norm: ArrayLike, de_norm: ArrayLike,
                 out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Crisp normalised output for every lane (see the module).

        Raises:
            RuntimeError: no rule fired in some lane.
        """
        lanes = self.n_joints
        u = self._universe
        inputs = [np.clip(np.broadcast_to(np.asarray(v, dtype=np.float64), (lanes,)), -1.0, 1.0)
                  for v in (e_norm, de_norm)]
        nan = np.isnan(inputs[0]) | np.isnan(inputs[1])
        mu = [np.stack([np.interp(x, u, row, left=0.0, right=0.0) for row in mfs])
              for x, mfs in zip(inputs, self._mf_in, strict=True)]
        cuts = np.zeros((len(self._used), lanes))
        for r, row in zip(self._rules, self._rule_row, strict=True):
            terms = [mu[i][abs(k) - 1] if k > 0 else 1.0 - mu[i][abs(k) - 1]
                     for i, k in enumerate(r.antecedent) if k != 0]
            strength = terms[0] if len(terms) == 1 else (
                self._and(terms[0], terms[1]) if r.connection == "and"
                else self._or(terms[0], terms[1]))
            np.fmax(cuts[row], strength * r.weight, out=cuts[row])
        x, y = self._aggregate(cuts)
        result = self._defuzz(x, y)
        result[nan] = np.nan
        if out is None:
            return result
        out[...] = result
        return out

    def _aggregate(self, cuts: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """The upsampled universe (lanes, m) sorted, and the aggregate sampled on it."""
        u, mf = self._universe, self._mf_out
        lanes = cuts.shape[1]
        n = u.size
        points = np.full((lanes, 2 * len(mf)), u[0])  # absent points: a duplicate of u[0]
        for k, row in enumerate(mf):
            c = cuts[k]
            above = row[None, :] >= c[:, None]
            zero = c == 0.0               # scikit-fuzzy's special case: a zero cut uses > 0
            if zero.any():
                above[zero] = row > 0.0
            flips = above[:, 1:] ^ above[:, :-1]
            has = flips.any(axis=1)
            first = np.argmax(flips, axis=1)
            last = n - 2 - np.argmax(flips[:, ::-1], axis=1)
            idx = np.concatenate([first, last])
            level = np.concatenate([c, c])
            with np.errstate(divide="ignore", invalid="ignore"):
                p = u[idx] + (level - row[idx]) * (u[idx + 1] - u[idx]) \
                    / (row[idx + 1] - row[idx])
            p = p.reshape(2, lanes)
            points[:, 2 * k] = np.where(has, p[0], u[0])
            points[:, 2 * k + 1] = np.where(has, p[1], u[0])
        x = np.sort(np.concatenate([np.broadcast_to(u, (lanes, n)), points], axis=1), axis=1)
        y = np.zeros_like(x)
        for k, row in enumerate(mf):
            np.maximum(y, np.minimum(cuts[k][:, None], np.interp(x, u, row)), out=y)
        return x, y

    def _defuzz(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        method = self._method
        if method in ("centroid", "bisector"):
            empty = y.sum(axis=1) == 0
            if np.any(empty):
                lane = int(np.argmax(empty))
                raise RuntimeError(f"no rule fired in lane {lane}: the fuzzy system has no "
                                   f"output there (scikit-fuzzy returns none)")
            x1, x2, y1, y2 = x[:, :-1], x[:, 1:], y[:, :-1], y[:, 1:]
            valid = ~(((y1 == 0.0) & (y2 == 0.0)) | (x1 == x2))
            rect = y1 == y2
            up = (y1 == 0.0) & (y2 != 0.0)
            down = (y2 == 0.0) & (y1 != 0.0)
            width = x2 - x1
            area = np.where(rect, width * y1, np.where(
                up, 0.5 * width * y2, np.where(down, 0.5 * width * y1,
                                               0.5 * width * (y1 + y2))))
            area = np.where(valid, area, 0.0)
            if method == "centroid":
                with np.errstate(divide="ignore", invalid="ignore"):
                    trap = (2.0 / 3.0 * width * (y2 + 0.5 * y1)) / (y1 + y2) + x1
                moment = np.where(rect, 0.5 * (x1 + x2), np.where(
                    up, 2.0 / 3.0 * width + x1, np.where(down, 1.0 / 3.0 * width + x1, trap)))
                moment = np.where(valid, moment, 0.0)
                return (moment * area).sum(axis=1) / np.fmax(area.sum(axis=1), _EPS)
            return self._bisector(x, y, valid, area)
        top = y == y.max(axis=1, keepdims=True)
        if method == "som":
            return np.where(top, x, np.inf).min(axis=1)
        if method == "lom":
            return np.where(top, x, -np.inf).max(axis=1)
        first = np.ones_like(top)                        # mom: each distinct point once
        first[:, 1:] = x[:, 1:] != x[:, :-1]
        pick = top & first
        return (np.where(pick, x, 0.0)).sum(axis=1) / pick.sum(axis=1)

    @staticmethod
    def _bisector(x: NDArray, y: NDArray, valid: NDArray, area: NDArray) -> NDArray:
        """scikit-fuzzy's ``bisector`` per lane, on the distinct points of ``x``."""
        lanes = x.shape[0]
        distinct = np.ones_like(valid)             # a segment of zero width is a duplicate
        distinct[:, :] = x[:, 1:] != x[:, :-1]
        total = area.sum(axis=1)
        running = np.cumsum(area, axis=1)
        accum = np.where(valid, running, 0.0)       # skfuzzy keeps 0 for skipped segments
        half = total / 2.0
        hit = (accum >= half[:, None]) & distinct
        index = np.argmax(hit, axis=1)
        rows = np.arange(lanes)
        # the previous *distinct* segment's accumulated area (0 for the first, and 0 when it
        # is a skipped zero-height segment, as in scikit-fuzzy)
        pos = np.where(distinct, np.arange(distinct.shape[1])[None, :], -1)
        prev_of = np.maximum.accumulate(pos, axis=1)
        prev = np.where(index > 0, prev_of[rows, np.maximum(index - 1, 0)], -1)
        sub = half - np.where(prev >= 0, accum[rows, np.maximum(prev, 0)], 0.0)
        x1, x2 = x[rows, index], x[rows, index + 1]
        y1, y2 = y[rows, index], y[rows, index + 1]
        w = x2 - x1
        with np.errstate(divide="ignore", invalid="ignore"):
            rect = sub / y1 + x1
            up = x1 + np.sqrt(2.0 * sub * w / y2)
            down = x2 - np.sqrt(w * w - (2.0 * sub * w / y1))
            m = (y2 - y1) / w
            trap = x1 - (y1 - np.sqrt(y1 * y1 + 2.0 * m * sub)) / m
        return np.where(y1 == y2, rect, np.where(
            (y1 == 0.0) & (y2 != 0.0), up, np.where((y2 == 0.0) & (y1 != 0.0), down, trap)))


def _probor(a: Any, b: Any) -> Any:
    return a + b - a * b
