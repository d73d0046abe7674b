"""The fast engine: the fuzzy system in closed form, and the helpers built on any engine.

:class:`FuzzyEngine` computes the number scikit-fuzzy's ``compute()`` returns in closed form.
Everything before its final (2, 51)·(51, n) product runs in one call of a small compiled
kernel (``_features.c``, built by ``setup.py``; about 2 µs per six-joint call in all) or, where
no compiler was there at install, as ~35 NumPy calls (about 12 µs); the two give the same
numbers bit for bit (``backend``, tested). It reproduces what ``compute()`` does, including
the part that is not the textbook centroid: scikit-fuzzy samples the aggregated output set on
the universe grid plus the points where each output set crosses its own clip level, and takes
the centroid of the *piecewise-linear interpolant* of those samples. Where two clipped sets of
neighbouring labels cross between grid points, that interpolant cuts the corner (a chord), and
the answer moves by up to ~1e-5 from the exact centroid (``n_points=601``); the engine adds
that chord correction exactly, so it agrees with scikit-fuzzy to about 1e-14. One deliberate
difference: a NaN input gives NaN here, where scikit-fuzzy ignores it (see
:mod:`pumactl.controllers.fuzzy.skfuzzy_system`).

Both engines satisfy :class:`Engine` (``evaluate(e_norm, de_norm, out=None)`` for all joints
at once); :func:`make_engine` picks one by name, :func:`surface_slopes` measures the slopes
of either at the origin, :func:`control_surface` evaluates the surface on a grid.
"""

from __future__ import annotations

import os
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import finite_float, short_repr
from pumactl.controllers.fuzzy.rules import (
    LABELS,
    N_POINTS,
    PAPER_RULE_TABLE,
    RuleTable,
    validate_n_joints,
    validate_n_points,
    validate_rule_table,
)
from pumactl.controllers.fuzzy.skfuzzy_system import SkfuzzyEngine

DEFAULT_SLOPE_STEP: float = 1e-6
"""Step h (normalised units) used to measure surface slopes at the origin.

The surface is not smooth at the origin: along an axis it is ``f ≈ f_x·x + b·x|x|`` (for
the paper's table b ≈ −7.5), so a plain central difference has an O(h) error (5e-6
relative at h = 1e-6), and its form changes whenever a crossing point moves into the next
grid cell, every 1/(3·(n_points − 1)/6) of normalised input (3.3e-3 for n_points = 601).
The slopes are therefore measured with one Richardson step, ``2·D(h) − D(2h)`` where D is
the central difference, which cancels the O(h) term. Measured for the paper's table
(n_points = 601): f_x = f_y = 1.50498333 to within 1e-8 relative for every h from 1e-7 to
1e-5, 6e-7 at 1e-4, 6e-5 at 1e-3; below ~1e-8 round-off takes over. 1e-6 sits in the flat
part.
"""

_W = 1.0 / 3.0  # vertex spacing of the sets on the normalised universe

WIDE_LANES = 64
"""From this many lanes on, :class:`FuzzyEngine` uses its wide formulation (same numbers bit
for bit; cheaper per element, dearer per call)."""


# --------------------------------------------------------------------------- engines

class Engine(Protocol):
    """What :class:`~pumactl.controllers.fuzzy.law.FuzzyLaw` needs from an engine."""

    name: str
    rule_table: RuleTable
    n_points: int
    n_joints: int

    def evaluate(self, e_norm: ArrayLike, de_norm: ArrayLike,
                 out: NDArray[np.float64] | None = None) -> NDArray[np.float64]: ...


# ufuncs bound at module level: one global lookup each on the hot path
_mul = np.multiply
_add = np.add
_sub = np.subtract
_div = np.divide
_min = np.minimum
_max = np.maximum
_floor = np.floor
_fmod = np.fmod
_sign = np.sign
_abs = np.absolute
_einsum = np.einsum


def _c(x: float) -> NDArray[np.float64]:
    # 0-d array constant: a ufunc takes it faster than a Python float.
    return np.array(x, dtype=np.float64)


class FuzzyEngine:
    """Closed-form evaluation of the fuzzy system, equal to scikit-fuzzy's ``compute()``.

    Per joint, with ``x`` = clipped normalised input and ``3x + 3 = i + p``: the inputs belong
    to sets ``i, i+1`` with degrees ``1 − p, p`` (same for ``de`` with ``j, q``), so at most 4
    rules fire; their strengths (min) are max-accumulated per output label into clip levels
    ``c_k``. The aggregated set ``A(x) = max_k min(c_k, T_k(x))`` is piecewise linear, and
    on each interval between neighbouring vertices only two sets overlap, so

    * ``∫A`` and ``∫x·A`` follow in closed form from ``c_k`` (set areas minus the pairwise
      overlaps ``min(c_k, c_k+1, t, 1 − t)``);
    * scikit-fuzzy integrates the linear interpolant of ``A`` sampled on the grid plus the
      clip-crossing points, which differs from ``A`` only where two neighbouring clipped sets
      cross between samples (e.g. a flank meeting a lower plateau); there the interpolant
      is the chord, and the triangle between chord and ``A`` is added in closed form.

    With ``(n_points − 1) % 12 == 0`` the crossing of two unclipped flanks (at a midpoint)
    is a grid point, so only a flank meeting a lower plateau needs the chord term; its two
    neighbouring samples are the grid point on the plateau side and the nearest of the next
    grid point and the two clip points of that interval.

    The NumPy backend does it in ~35 NumPy calls on preallocated, contiguous (≤ 51,
    n_joints) arrays, with no Python loop over joints or grid points; the C backend does the
    same operations per lane in one call; nothing is allocated when ``out`` is given.
    Agreement with scikit-fuzzy: ~1e-14 absolute (≤ 2e-14 over 16 800 random inputs, in and
    out of range, four tables).

    Args:
        rule_table: 7×7 output labels (see :func:`validate_rule_table`).
        n_points: grid size of the universes (see :func:`validate_n_points`).
        n_joints: number of independent (e, de) pairs per :meth:`evaluate` call (6 for the
            arm; larger to evaluate a control surface in one call).
        exact_lanes: make every lane's result independent of ``n_joints`` (bit for bit):
            the final (2, 51)·(51, n) product runs through ``np.einsum`` instead of BLAS
            ``dgemm``, whose summation order depends on the matrix width (measured: last-bit
            differences between widths). The batched controllers (:mod:`pumactl.sim.lockstep`)
            need it, so that a run's result does not depend on which runs share its batch.
            For ``n_joints < 2`` einsum's order differs again, so it is refused there.
        backend: ``"auto"`` (default: the compiled feature kernel when it was built, else
            NumPy), ``"c"`` (the compiled kernel; an error if it is missing) or ``"numpy"``.
            Both give the same features bit for bit and share the final product, so the
            results do not depend on it (tested); ``"c"`` costs ~1 µs per six-joint call
            instead of ~11 µs. ``PUMACTL_FUZZY_BACKEND=numpy`` in the environment makes
            ``"auto"`` pick NumPy.

    Raises:
        ValueError: bad ``rule_table``, ``n_points``, ``n_joints`` or ``backend``, or
            ``backend="c"`` without the compiled kernel.
    """

    name = "fast"

    def __init__(self, rule_table: Any = PAPER_RULE_TABLE, n_points: int = N_POINTS, *,
                 n_joints: int = 6, exact_lanes: bool = False,
                 backend: str = "auto") -> None:
        self.rule_table: RuleTable = validate_rule_table(rule_table)
        self.n_points: int = validate_n_points(n_points)
        self.n_joints: int = validate_n_joints(n_joints)
        n = self.n_joints
        if exact_lanes and n < 2:
            raise ValueError(f"exact_lanes needs n_joints >= 2, got {n}")
        self.exact_lanes = bool(exact_lanes)
        m = (self.n_points - 1) // 6  # grid cells between neighbouring vertices (even)
        self._m = m
        idx = [[LABELS.index(c) for c in row] for row in self.rule_table]

        # One-hot rule outputs per input cell, laid out [rule r, label, cell]: for cell
        # 7·i + j (inputs in sets i, i+1 and j, j+1) rule r = 2·di + dj is rule
        # (i + di, j + dj); rules beyond PB (only reached with degree 0 at x = +1) stay zero.
        onehot = np.zeros((4, 7, 49))
        for i in range(7):
            for j in range(7):
                for r, (di, dj) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
                    if i + di < 7 and j + dj < 7:
                        onehot[r, idx[i + di][j + dj], 7 * i + j] = 1.0
        self._onehot = onehot

        # Linear map from the features (rows of F, all in grid units: C = M·c) to the area
        # and the first moment of the sampled aggregated set. Rows of F:
        #   0:7 C (clip level per label), 7:13 H (pair overlap level), 13:20 C², 20:26 H²,
        #   26:33 C³, 33:39 Q, 39:45 S·Q·X, 45:51 S·Q·(DR − DL)   (see evaluate).
        w = _W
        v = (np.arange(7) - 3.0) / 3.0         # vertices (exactly antisymmetric)
        mid = (np.arange(6) - 2.5) / 3.0        # midpoints between neighbouring vertices
        wk = np.full(7, w)
        wk[[0, 6]] = w / 2.0                     # the shoulders are half triangles
        sig = np.zeros(7)
        sig[0], sig[6] = 1.0, -1.0               # shoulder moment offset sign
        coef = np.zeros((2, 51))
        # set k clipped at c: area W·(2c − c²), moment v·area ± (w²/6)(3c − 3c² + c³)
        coef[0, 0:7] = 2.0 * wk / m
        coef[1, 0:7] = 2.0 * wk * v / m + sig * (w * w / 6.0) * 3.0 / m
        coef[0, 13:20] = -wk / m**2
        coef[1, 13:20] = -wk * v / m**2 - sig * (w * w / 6.0) * 3.0 / m**2
        coef[1, 26:33] = sig * (w * w / 6.0) / m**3
        # overlap of sets k, k+1, min(c_k, c_k+1, t, 1 − t) with h = min(c_k, c_k+1, 1/2):
        # area w·(h − h²), centred on the midpoint (subtracted: max = sum − overlap)
        coef[0, 7:13] = -w / m
        coef[1, 7:13] = -w * mid / m
        coef[0, 20:26] = w / m**2
        coef[1, 20:26] = w * mid / m**2
        # chord correction: area (w/2)·Q/M², centroid mid + w·S·(X + (DR − DL)/3)/M
        coef[0, 33:39] = (w / 2.0) / m**2
        coef[1, 33:39] = (w / 2.0) * mid / m**2
        coef[1, 39:45] = (w / 2.0) * w / m**3
        coef[1, 45:51] = (w / 2.0) * w / (3.0 * m**3)
        self._coef = coef

        # Preallocated buffers; every array the hot path touches is contiguous (a ufunc on
        # a strided or broadcast view costs 3-5 times more than on a contiguous block, so
        # the memberships that meet in rule r = 2·di + dj, mu[di, e] and mu[dj, de], are
        # gathered (one take) into blocks laid out like the one-hot table, repeated over
        # the 7 labels, instead of being broadcast).
        u = np.empty((2, n))
        fl_1 = np.ones((3, n))                   # rows 0, 1: floor(3x); row 2 stays 1
        fl = fl_1[:2]
        p = np.empty((2, n))
        k = np.empty(n)
        cell = np.zeros(n, dtype=np.intp)
        mu = np.empty((2, 2, n))                 # [set offset, variable, joint]
        wgt = np.empty((4, 7, n))                # [rule 2·di + dj, label (repeated), joint]
        mu_pair = np.empty((2, 4, 7, n))         # [variable, rule, label (repeated), joint]
        lanes = np.arange(n)
        mu_index = np.empty((2, 4, 7, n), dtype=np.intp)  # into mu.ravel(): (2·o + v)·n + j
        for r, (di, dj) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
            mu_index[0, r] = (2 * di + 0) * n + lanes
            mu_index[1, r] = (2 * dj + 1) * n + lanes
        self._mu_index = mu_index
        g = np.empty((4, 7, n))
        g2 = np.empty((2, 7, n))
        f_ext = np.zeros((52, n))               # row 51: where rules beyond PB write
        f = f_ext[:51]
        # Wide engines (many lanes, the batch): per-call overhead no longer dominates, the
        # element count does, so the clip levels come from a scatter-max per rule (4·n
        # elements) instead of the one-hot products (28·n, see evaluate), and fmod(h, 1)
        # from h − floor(h) (exact for h ≥ 0). Both give the same numbers bit for bit.
        self._wide = n >= WIDE_LANES
        lab = np.full((4, 49), 51, dtype=np.intp)   # output row of rule r in cell 7i + j
        for i in range(7):
            for j in range(7):
                for r, (di, dj) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
                    if i + di < 7 and j + dj < 7:
                        lab[r, 7 * i + j] = idx[i + di][j + dj]
        self._wide_bufs = (lab, np.empty((4, n), dtype=np.intp), np.arange(n),
                           np.empty((4, n)), np.empty(n), f_ext.reshape(-1), f[0:7],
                           _c(float(n)).astype(np.intp))
        scratch = np.empty((6, 6, n))
        am = np.empty((2, n))
        self._views = (
            u, u[0], u[1], fl, fl_1, p, k, cell,
            mu[0], mu[1], mu.reshape(-1), mu_pair, mu_pair[0], mu_pair[1],
            wgt, g, g[0:2], g[2:4], g2, g2[0], g2[1],
            f[0:7], f[0:13], f[13:26], f[13:20], f[26:33], f[0:6], f[1:7], f[7:13],
            f[33:39], f[39:45], f[45:51], *scratch, f, am, am[0], am[1],
        )
        self._cell_weights = np.array([7.0, 1.0, 24.0])  # cell = 7·fl_e + fl_de + 24
        self._consts = (_c(3.0), _c(-3.0), _c(float(m)), _c(m / 2.0), _c(1.0), _c(-2.0))
        self._f, self._am = f, am
        # The compiled feature kernel (see _features.c): the same f, bit for bit, in one call.
        self.backend: str = resolve_backend(backend)
        """``"c"`` (the compiled feature kernel) or ``"numpy"`` (~35 NumPy calls)."""
        self._labels = bytes(255 if v == 51 else int(v) for v in lab.T.reshape(-1))
        if self.backend == "c":  # evaluate(): its inputs copied in, then this kernel
            self._x_in = np.empty((2, n))
            self._y_in = np.empty(n)
            self._run_in = self.kernel(self._x_in[0], self._x_in[1], self._y_in)

    def _bind_c(self, x_e: NDArray[np.float64], x_de: NDArray[np.float64]) -> Any:
        from pumactl.controllers.fuzzy._features import Features

        return Features(x_e, x_de, self._f, self._labels, float(self._m))

    def kernel(self, x_e: NDArray[np.float64], x_de: NDArray[np.float64],
               out: NDArray[np.float64]) -> Any:
        """A prebound ``run()`` that writes ``f(x_e, x_de)`` into ``out`` on every call,
        reading the *current* contents of ``x_e`` and ``x_de`` (what the controllers'
        step kernels call; :meth:`evaluate` without argument parsing or copies).

        Args:
            x_e, x_de: C-contiguous float64 arrays of ``n_joints`` normalised inputs (kept
                and read on each call; rebinding them means a new kernel).
            out: C-contiguous float64 array of ``n_joints`` that receives the output.

        Raises:
            ValueError: an array of the wrong shape, type or layout.
        """
        n = self.n_joints
        for name, arr in (("x_e", x_e), ("x_de", x_de), ("out", out)):
            if not isinstance(arr, np.ndarray) or arr.dtype != np.float64 \
                    or arr.shape != (n,) or not arr.flags.c_contiguous:
                raise ValueError(f"{name} must be a C-contiguous float64 array of shape "
                                 f"({n},), got {short_repr(arr)}")
        if not out.flags.writeable:
            raise ValueError("out must be writable")
        if self.backend != "c":
            evaluate = self._evaluate_numpy

            def run_numpy() -> None:
                evaluate(x_e, x_de, out)

            return run_numpy
        features, am = self._bind_c(x_e, x_de), self._am
        area, moment = am[0], am[1]
        f, coef, exact = self._f, self._coef, self.exact_lanes
        if exact:
            def run_exact() -> None:
                features()
                _einsum("ij,jk->ik", coef, f, out=am)
                _div(moment, area, out)

            return run_exact
        dot = coef.dot

        def run() -> None:
            features()
            dot(f, am)
            _div(moment, area, out)

        return run

    def evaluate(self, e_norm: ArrayLike, de_norm: ArrayLike,
                 out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Crisp normalised output ``f(e_norm, de_norm)`` for every joint.

        Args:
            e_norm: normalised errors ``e / S_e``, shape (n_joints,) (a scalar broadcasts);
                clipped to [-1, 1].
            de_norm: normalised error rates ``ė / S_de``, shape (n_joints,); clipped.
            out: optional float64 array of shape (n_joints,) that receives the result (then
                nothing is allocated); a new array if ``None``.

        Returns:
            ``out`` (or the new array): outputs in [-8/9, 8/9] (the centroids of NB/PB
            alone). NaN where an input is NaN.
        """
        if self.backend != "c":
            return self._evaluate_numpy(e_norm, de_norm, out)
        x = self._x_in
        x[0] = e_norm
        x[1] = de_norm
        self._run_in()
        if out is None:
            return self._y_in.copy()
        out[...] = self._y_in
        return out

    def _evaluate_numpy(self, e_norm: ArrayLike, de_norm: ArrayLike,
                        out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """:meth:`evaluate` in NumPy (the ``"numpy"`` backend)."""
        (u, u0, u1, fl, fl_1, p, k, cell, mu0, mu1, mu_flat, mu_pair, mue, mud, wgt, g, g_lo,
         g_hi, g2, g2a, g2b, c, ch, ch2, c2, c3, ca, cb, h, q, sqx, sqd,
         dl, d, s, x, dr, r3, f, am, area, moment) = self._views
        three, mthree, m, half_m, one, mtwo = self._consts
        if out is None:
            out = np.empty(self.n_joints)
        # Hot path (~35 NumPy calls on 6-wide arrays, so call overhead is most of the cost):
        # ufuncs take ``out`` positionally (np.minimum/np.maximum as a 1-tuple: NumPy 2.4
        # deprecates their positional out), gathers and products are ndarray methods (the
        # np.take / np.matmul entry points cost about as much again as the work), and no
        # operand is broadcast.
        # Fuzzification: 3x clipped to [-3, 3] is (i − 3) + p with i the lower set, degrees
        # (1 − p, p) of sets i, i+1; everything from here on is in grid units (× M).
        _mul(e_norm, three, u0)
        _mul(de_norm, three, u1)
        uo = (u,)
        _max(u, mthree, out=uo)
        _min(u, three, out=uo)
        _floor(u, fl)
        _sub(u, fl, p)
        self._cell_weights.dot(fl_1, k)  # 7·i + j, 0..48 (small integers: exact)
        cell[...] = k
        _mul(p, m, mu1)
        _sub(m, mu1, mu0)
        # Strengths (min) of the 4 rules that can fire (repeated over the 7 labels),
        # max-accumulated per output label (max is exact, so the pairing order is free).
        if self._wide:
            lab, row, lanes, w4, cur, f_flat, c_rows, n_lanes = self._wide_bufs
            _min(mu0[0], mu0[1], out=(w4[0],))   # rule (i, j)
            _min(mu0[0], mu1[1], out=(w4[1],))   # rule (i, j+1)
            _min(mu1[0], mu0[1], out=(w4[2],))   # rule (i+1, j)
            _min(mu1[0], mu1[1], out=(w4[3],))   # rule (i+1, j+1)
            lab.take(cell, 1, row, "clip")        # output label (row of f) of each rule
            _mul(row, n_lanes, row)
            _add(row, lanes, row)                 # flat index into f
            c_rows[...] = 0.0
            for r in range(4):  # within one rule every lane writes its own element
                idx_r = row[r]
                f_flat.take(idx_r, 0, cur)
                _max(cur, w4[r], out=(cur,))
                f_flat.put(idx_r, cur)
        else:
            mu_flat.take(self._mu_index, 0, mu_pair, "clip")
            _min(mue, mud, out=(wgt,))
            self._onehot.take(cell, 2, g, "clip")
            _mul(g, wgt, g)
            _max(g_lo, g_hi, out=(g2,))
            _max(g2a, g2b, out=(c,))
        # Pair overlap levels H = min(C_k, C_k+1, M/2), then C², H², C³.
        ho = (h,)
        _min(ca, cb, out=ho)
        _min(h, half_m, out=ho)
        _mul(ch, ch, ch2)
        _mul(c2, c, c3)
        # Chord correction where the clipped sets k, k+1 cross (between grid points). In the
        # orientation where the lower clip level L = H < M/2 is on the left, the crossing is
        # at L (grid units from vertex k): DL back to the grid point below, DR forward to
        # the nearest of the next grid point, the higher set's clip point and the lower
        # set's far clip point (M − L); Q = DL·DR is twice the chord-triangle area and
        # S = sign(C_k+1 − C_k) undoes the orientation for the moment.
        if self._wide:
            _floor(h, dl)
            _sub(h, dl, dl)
        else:
            _fmod(h, one, dl)
        _sub(cb, ca, d)
        _sign(d, s)
        _abs(d, d)
        _sub(h, half_m, x)
        _sub(one, dl, dr)
        dro = (dr,)
        _min(dr, d, out=dro)
        _mul(x, mtwo, r3)
        _min(dr, r3, out=dro)           # 0 when L >= M/2: the crossing is a grid point
        _mul(dl, dr, q)
        _mul(s, q, s)
        _mul(s, x, sqx)
        _sub(dr, dl, dr)
        _mul(s, dr, sqd)
        # (area, moment) and the centroid; ndarray.dot makes the same BLAS dgemm call as
        # np.matmul (bit-identical), with less overhead.
        if self.exact_lanes:
            _einsum("ij,jk->ik", self._coef, f, out=am)
        else:
            self._coef.dot(f, am)
        _div(moment, area, out)
        return out



BACKENDS: tuple[str, ...] = ("auto", "c", "numpy")
"""Values of :class:`FuzzyEngine`'s ``backend``."""


def compiled_kernel_error() -> str | None:
    """Why the compiled feature kernel cannot be used (``None`` when it can)."""
    try:
        from pumactl.controllers.fuzzy import _features  # noqa: F401
    except ImportError as exc:
        return (f"the compiled fuzzy feature kernel is not built ({exc}); reinstall pumactl "
                "with a C compiler present (pip install -e .)")
    return None


def resolve_backend(backend: Any = "auto") -> str:
    """The backend a :class:`FuzzyEngine` made with ``backend`` uses: ``"c"`` or ``"numpy"``
    (``"auto"`` honours ``PUMACTL_FUZZY_BACKEND``).

    Raises:
        ValueError: an unknown ``backend`` or environment value, or ``"c"`` without the
            compiled kernel.
    """
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {short_repr(backend)}")
    if backend == "numpy":
        return "numpy"
    if backend == "auto":
        forced = os.environ.get("PUMACTL_FUZZY_BACKEND", "")
        if forced not in ("", "auto", "c", "numpy"):
            raise ValueError(f"PUMACTL_FUZZY_BACKEND must be 'auto', 'c' or 'numpy', got "
                             f"{forced!r}")
        if forced == "numpy":
            return "numpy"
        if forced != "c":
            return "numpy" if compiled_kernel_error() else "c"
    error = compiled_kernel_error()  # "c", asked for here or in the environment
    if error:
        raise ValueError(f"backend='c': {error}")
    return "c"


def make_engine(engine: str, rule_table: Any = PAPER_RULE_TABLE, n_points: int = N_POINTS,
                *, n_joints: int = 6) -> FuzzyEngine | SkfuzzyEngine:
    """Build an engine by name.

    Args:
        engine: ``"fast"`` (:class:`FuzzyEngine`) or ``"skfuzzy"`` (:class:`SkfuzzyEngine`).
        rule_table: 7×7 output labels.
        n_points: grid size of the universes.
        n_joints: (e, de) pairs per call.

    Raises:
        ValueError: unknown ``engine`` (lists the valid names) or bad other arguments.
    """
    if engine == "fast":
        return FuzzyEngine(rule_table, n_points, n_joints=n_joints)
    if engine == "skfuzzy":
        return SkfuzzyEngine(rule_table, n_points, n_joints=n_joints)
    raise ValueError(f"engine must be 'fast' or 'skfuzzy', got {short_repr(engine)}")


def surface_slopes(engine: Engine, h: float = DEFAULT_SLOPE_STEP) -> tuple[float, float]:
    """Normalised slopes of the control surface at the origin, measured by finite differences.

    With the central difference ``D(h) = (f(h, 0) − f(−h, 0)) / 2h`` (and likewise in de),
    ``f_x = 2·D(h) − D(2h)``: one Richardson step, because the surface has an ``x|x|`` term
    at the origin (see :data:`DEFAULT_SLOPE_STEP`). Evaluated on lanes of ``engine``.

    Args:
        engine: a :class:`FuzzyEngine` or :class:`SkfuzzyEngine` with ``n_joints >= 4``.
        h: step in normalised units, 0 < h ≤ 0.01.

    Returns:
        ``(f_x, f_y)``: ∂f/∂e_norm and ∂f/∂de_norm at (0, 0) (dimensionless).

    Raises:
        ValueError: bad ``h`` or an engine with fewer than 4 lanes.
    """
    h = check_step(h)
    n = int(engine.n_joints)
    if n < 4:
        raise ValueError(f"engine must evaluate at least 4 lanes per call, has {n}")
    d = []
    for step in (h, 2.0 * h):
        e = np.zeros(n)
        de = np.zeros(n)
        e[0], e[1], de[2], de[3] = step, -step, step, -step
        f = engine.evaluate(e, de)
        d.append(((f[0] - f[1]) / (2.0 * step), (f[2] - f[3]) / (2.0 * step)))
    return float(2.0 * d[0][0] - d[1][0]), float(2.0 * d[0][1] - d[1][1])


def check_step(h: Any) -> float:
    h = finite_float("h", h, positive=True)
    if h > 0.01:
        raise ValueError(f"h must be <= 0.01 (normalised units), got {h}")
    return h


def control_surface(e_norm_grid: ArrayLike, de_norm_grid: ArrayLike,
                    rule_table: Any = PAPER_RULE_TABLE,
                    n_points: int = N_POINTS) -> NDArray[np.float64]:
    """The normalised control surface ``f(e, de)`` on a grid (fast engine, one call).

    Args:
        e_norm_grid: (m,) normalised errors.
        de_norm_grid: (k,) normalised error rates.
        rule_table: 7×7 output labels.
        n_points: grid size of the universes.

    Returns:
        (m, k) array, ``[i, j] = f(e_norm_grid[i], de_norm_grid[j])`` (rows follow the
        error, like the rule table).

    Raises:
        ValueError: grids that are not 1-D finite arrays, or bad table / n_points.
    """
    grids = []
    for name, grid in (("e_norm_grid", e_norm_grid), ("de_norm_grid", de_norm_grid)):
        try:
            arr = np.asarray(grid, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a 1-D array of numbers, got {short_repr(grid)}") \
                from None
        if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be a non-empty 1-D array of finite numbers, got "
                             f"{short_repr(grid)}")
        grids.append(arr)
    e, de = np.meshgrid(grids[0], grids[1], indexing="ij")
    engine = FuzzyEngine(rule_table, n_points, n_joints=e.size)
    return engine.evaluate(e.ravel(), de.ravel()).reshape(e.shape)


__all__ = [
    "BACKENDS", "DEFAULT_SLOPE_STEP", "Engine", "FuzzyEngine", "compiled_kernel_error",
    "control_surface", "make_engine", "resolve_backend", "surface_slopes",
]
