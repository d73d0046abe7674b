"""The paper's fuzzy-logic outer-loop law (Mamdani, 7×7 rules) and two engines for it.

The fuzzy controller replaces the PD term of computed-torque control,
``tau = M(q)·(qdd_d + u) + N(q, qd)``, by ``u = S_u · f(e / S_e, ė / S_de)`` per joint, where
``f`` is a Mamdani fuzzy system on normalised universes.

Conventions:

* error ``e = q_d − q`` [rad], error rate ``ė = qd_d − qd`` [rad/s] (the paper's ``Δe``),
  output ``u`` [rad/s²]; a positive error gives a positive ``u`` (it pushes ``q`` toward
  ``q_d``);
* every fuzzy variable (inputs ``e``, ``de``; output ``u``) lives on the *normalised*
  universe [-1, 1], discretised as ``np.linspace(-1, 1, n_points)``; the physical scalings
  ``S_e`` [rad], ``S_de`` [rad/s], ``S_u`` [rad/s²] are applied by :class:`FuzzyLaw`;
* normalised inputs outside [-1, 1] are clipped to the nearest bound (scikit-fuzzy's
  ``clip_to_bounds=True``), so a large error saturates at the NB/PB rules;
* 7 triangular sets ``NB NM NS ZE PS PM PB`` with vertices at -1, -2/3, …, 1 and each set
  reaching zero at its neighbours' vertices; NB and PB are shoulders (``trimf`` with
  ``[-1, -1, -2/3]`` and ``[2/3, 1, 1]``) - the sets sum to 1 everywhere;
* rule ``(i, j)``: IF e is ``LABELS[i]`` AND de is ``LABELS[j]`` THEN u is ``table[i][j]``;
  AND = min, rule activation = min (clipping), aggregation = max, centroid defuzzification
  - scikit-fuzzy's defaults, which :func:`build_control_system` uses unchanged.

Engines (same interface, ``evaluate(e_norm, de_norm, out=None)`` for all joints at once):

* :class:`SkfuzzyEngine` runs ``skfuzzy.control.ControlSystemSimulation.compute()``: the
  reference, slow (tens to hundreds of ms per six-joint call).
* :class:`FuzzyEngine` computes the same number in closed form (about 12 µs per
  six-joint call, pure NumPy). It reproduces what ``compute()`` does, including the part
  that is not the textbook centroid: scikit-fuzzy samples the aggregated output set on the
  universe grid plus the points where each output set crosses its own clip level, and takes
  the centroid of the *piecewise-linear interpolant* of those samples. Where two clipped
  sets of neighbouring labels cross between grid points, that interpolant cuts the corner
  (a chord), and the answer moves by up to ~1e-5 from the exact centroid (``n_points=601``);
  the engine adds that chord correction exactly, so it agrees with scikit-fuzzy to about
  1e-14.

scikit-fuzzy 0.5.0 behaviour worth knowing (checked against its source):

* The membership arrays are ``trimf`` evaluated on the integer grid index (vertex ``k`` at
  index ``k·(n_points − 1)/6``), not on the float grid. On the float ``linspace`` grid,
  round-off leaves 1e-16 residues at some support ends (e.g. PS at x = 0); scikit-fuzzy
  then turns a 1e-16 activation into a spurious upsampling point anywhere in the next grid
  cell, which moves its output by up to ~4e-6 for inputs within one cell of such a point.
  On the index grid every vertex and support end is exact and that artefact is gone.
* If no rule fires, ``compute()`` returns silently and ``output`` has no ``"u"`` key
  (``lenient=True`` swallows the empty-membership error). With a complete 7×7 table that
  cannot happen for a finite input: the sets of each input sum to 1, so some rule fires
  with strength ≥ 1/2. :class:`SkfuzzyEngine` raises ``RuntimeError`` if it ever did.
* A NaN input is *ignored* by scikit-fuzzy's ``np.fmin`` AND (e = NaN, de = 0 gives
  u ≈ 0); :class:`FuzzyEngine` returns NaN instead (NumPy may warn about the cast).
  ±inf is clipped like any out-of-range value by both.
* ``ControlSystem.rules`` builds a fresh ``RuleOrderGenerator`` on every access, so the
  rule order is re-resolved with NetworkX on every ``compute()`` (~25 ms for 49 rules);
  ``memoize_rule_order=True`` resolves it once (same rules, same order, bit-identical
  results, ~1.8 ms per compute).
* Simulations built on one ``ControlSystem`` share its input slot (the last value set on
  any of them is what the next ``compute()`` uses) and, with ``cache=True``, a cache flush
  in one simulation makes another return its *previous* output on a cache hit.
  :class:`SkfuzzyEngine` therefore sets each joint's inputs right before that joint's
  ``compute()`` and uses ``cache=False``.
"""

from __future__ import annotations

import functools
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import _short, finite_float, vector
from pumactl.controllers.base import OuterLoopLaw
from pumactl.controllers.linear import DEFAULT_KP, DEFAULT_KV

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

DEFAULT_E_SCALE_RAD: float = 1.0
"""Default error scaling S_e [rad]: the error that maps to the edge (PB) of the universe.

How it was chosen. The scalings are tied together by matching the PD defaults at the origin
(``S_u = Kp·S_e/f_x``, ``S_de = S_u·f_y/Kv``), so S_e alone sets where the fuzzy law departs
from the PD law and where it saturates: ``u_max = S_u·max|f| = Kp·S_e·0.889/f_x``
(f_x = 1.505 for the paper's table, so u_max ≈ 59·S_e rad/s²). The universe must cover the
errors and the corrective accelerations the paper's scenarios demand, or the FLC saturates
and the arm sags under the load: the 6 kg payload needs about 32 rad/s² on joint 5 (the
matched PD settles at e5 = 0.32 rad = 18.5°), the constant disturbance at most ~3.5 rad/s².
S_e = 1 rad gives u_max ≈ 59 rad/s², a margin of about 1.8 on the largest demand, and keeps
the largest PD error of those scenarios at a third of the universe.

Measured (``pumactl simulate --controller flc --scenario payload --e-scale X``, RMS error over
all joints, 5 s move + 1 s hold): S_e = 0.1 rad saturates (70° RMS, joint 5 falls by 270°);
0.25 → 34°; 0.5 → 18°; 1.0 → 9.4°; 2.0 → 10°. Under the constant disturbance the RMS error
is 0.82°, 0.67°, 0.60°, 0.57° and 0.55° for the same values. See the README's FLC section.
"""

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
        raise ValueError(f"rule_table must be {expected}, got {_short(rule_table)}")
    rows = list(rule_table)
    if len(rows) != 7:
        raise ValueError(f"rule_table must be {expected}, got {len(rows)} rows: "
                         f"{_short(rule_table)}")
    out: list[tuple[str, ...]] = []
    for i, row in enumerate(rows):
        if isinstance(row, (str, bytes)) or not _is_sized_iterable(row):
            raise ValueError(f"rule_table must be {expected}; row {i} ({LABELS[i]}) is "
                             f"{_short(row)}")
        cells = list(row)
        if len(cells) != 7:
            raise ValueError(f"rule_table must be {expected}; row {i} ({LABELS[i]}) has "
                             f"{len(cells)} entries: {_short(row)}")
        for j, cell in enumerate(cells):
            if not isinstance(cell, str):
                raise ValueError(f"rule_table must be {expected}; entry [{i}][{j}] is not a "
                                 f"string: {_short(cell)}")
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
        raise ValueError(f"n_points must be an integer, got {_short(n_points)}")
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
        raise ValueError(f"n_joints must be a positive integer, got {_short(n_joints)}")
    return int(n_joints)


# --------------------------------------------------------------------------- definition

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
    import skfuzzy

    n = validate_n_points(n_points)
    m = (n - 1) // 6
    universe = np.linspace(-1.0, 1.0, n)
    index = np.arange(n, dtype=np.float64)
    mfs: dict[str, NDArray[np.float64]] = {}
    for k, label in enumerate(LABELS):
        abc = [max(0, (k - 1) * m), k * m, min(n - 1, (k + 1) * m)]
        mfs[label] = skfuzzy.trimf(index, abc)
    return universe, mfs


@functools.cache
def _memoized_control_system_class() -> type:
    from skfuzzy import control as ctrl

    class RuleOrderMemoizedControlSystem(ctrl.ControlSystem):
        """A ``ControlSystem`` whose ``rules`` resolves the rule order once per graph."""

        @property
        def rules(self) -> Any:
            graph = self.graph
            if getattr(self, "_memo_graph", None) is not graph:
                self._memo_rules = tuple(ctrl.ControlSystem.rules.fget(self))
                self._memo_graph = graph
            return self._memo_rules

    return RuleOrderMemoizedControlSystem


def build_control_system(rule_table: Any = PAPER_RULE_TABLE, n_points: int = N_POINTS, *,
                         memoize_rule_order: bool = False) -> Any:
    """Build the fuzzy system with scikit-fuzzy.

    Antecedents ``e`` and ``de`` and consequent ``u`` on ``np.linspace(-1, 1, n_points)``,
    each with the 7 sets of :func:`membership_functions`; 49 rules
    ``e[LABELS[i]] & de[LABELS[j]] -> u[rule_table[i][j]]`` with scikit-fuzzy's defaults:
    AND = ``np.fmin``, max aggregation, centroid defuzzification.

    Args:
        rule_table: 7×7 output labels (see :func:`validate_rule_table`).
        n_points: grid size (see :func:`validate_n_points`).
        memoize_rule_order: return a ``ControlSystem`` subclass that resolves the rule order
            once instead of on every ``compute()`` (identical results, ~14× faster).

    Returns:
        A ``skfuzzy.control.ControlSystem``.

    Raises:
        ValueError: bad ``rule_table`` or ``n_points``.
    """
    from skfuzzy import control as ctrl

    table = validate_rule_table(rule_table)
    universe, mfs = membership_functions(n_points)
    e = ctrl.Antecedent(universe, "e")
    de = ctrl.Antecedent(universe, "de")
    u = ctrl.Consequent(universe, "u")  # defuzzify_method="centroid" is the default
    for var in (e, de, u):
        for label, mf in mfs.items():
            var[label] = mf
    rules = [
        ctrl.Rule(e[LABELS[i]] & de[LABELS[j]], u[table[i][j]],
                  label=f"e={LABELS[i]},de={LABELS[j]}")
        for i in range(7) for j in range(7)
    ]
    cls = _memoized_control_system_class() if memoize_rule_order else ctrl.ControlSystem
    return cls(rules)


# --------------------------------------------------------------------------- engines

class Engine(Protocol):
    """What :class:`FuzzyLaw` needs from an engine."""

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

    All of it is ~35 NumPy calls on preallocated, contiguous (≤ 51, n_joints) arrays, with
    no Python loop over joints or grid points; nothing is allocated when ``out`` is given.
    Agreement with scikit-fuzzy: ~1e-14 absolute (≤ 2e-14 over 16 800 random inputs, in and
    out of range, four tables).

    Args:
        rule_table: 7×7 output labels (see :func:`validate_rule_table`).
        n_points: grid size of the universes (see :func:`validate_n_points`).
        n_joints: number of independent (e, de) pairs per :meth:`evaluate` call (6 for the
            arm; larger to evaluate a control surface in one call).

    Raises:
        ValueError: bad ``rule_table``, ``n_points`` or ``n_joints``.
    """

    name = "fast"

    def __init__(self, rule_table: Any = PAPER_RULE_TABLE, n_points: int = N_POINTS, *,
                 n_joints: int = 6) -> None:
        self.rule_table: RuleTable = validate_rule_table(rule_table)
        self.n_points: int = validate_n_points(n_points)
        self.n_joints: int = validate_n_joints(n_joints)
        n = self.n_joints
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
        f = np.zeros((51, n))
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
        self._coef.dot(f, am)
        _div(moment, area, out)
        return out


class SkfuzzyEngine:
    """The reference: scikit-fuzzy's ``ControlSystemSimulation.compute()``, joint by joint.

    One ``ControlSystem`` (:func:`build_control_system`) and one
    ``ControlSystemSimulation(cache=False)`` per joint on it. scikit-fuzzy keeps the input
    values per control system, not per simulation, so each joint's ``e`` and ``de`` are set
    immediately before that joint's ``compute()``; ``cache=False`` because a cache flush in
    one simulation makes the others return stale outputs (see the module notes). Slow:
    ~310 ms per six-joint call as scikit-fuzzy ships (the rule order is re-resolved with
    NetworkX twice per ``compute()`` with ``cache=False``), ~12 ms with
    ``memoize_rule_order=True``.

    Args:
        rule_table: 7×7 output labels (see :func:`validate_rule_table`).
        n_points: grid size of the universes (see :func:`validate_n_points`).
        n_joints: number of (e, de) pairs per :meth:`evaluate` call.
        memoize_rule_order: resolve the rule order once (bit-identical results).

    Raises:
        ValueError: bad ``rule_table``, ``n_points`` or ``n_joints``.
    """

    name = "skfuzzy"

    def __init__(self, rule_table: Any = PAPER_RULE_TABLE, n_points: int = N_POINTS, *,
                 n_joints: int = 6, memoize_rule_order: bool = False) -> None:
        from skfuzzy import control as ctrl

        self.rule_table: RuleTable = validate_rule_table(rule_table)
        self.n_points: int = validate_n_points(n_points)
        self.n_joints: int = validate_n_joints(n_joints)
        self.control_system = build_control_system(self.rule_table, self.n_points,
                                                   memoize_rule_order=memoize_rule_order)
        self.simulations = [ctrl.ControlSystemSimulation(self.control_system, cache=False)
                            for _ in range(self.n_joints)]

    def evaluate(self, e_norm: ArrayLike, de_norm: ArrayLike,
                 out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Crisp normalised output for every joint, computed by scikit-fuzzy.

        Args:
            e_norm: normalised errors, shape (n_joints,) (a scalar broadcasts); scikit-fuzzy
                clips them to [-1, 1].
            de_norm: normalised error rates, shape (n_joints,).
            out: optional float64 array of shape (n_joints,) for the result.

        Returns:
            ``out`` (or a new array).

        Raises:
            RuntimeError: no rule fired (impossible with a complete table and finite input).
        """
        n = self.n_joints
        e = np.broadcast_to(np.asarray(e_norm, dtype=np.float64), (n,))
        de = np.broadcast_to(np.asarray(de_norm, dtype=np.float64), (n,))
        if out is None:
            out = np.empty(n)
        for j, sim in enumerate(self.simulations):
            sim.input["e"] = float(e[j])
            sim.input["de"] = float(de[j])
            sim.compute()
            try:
                out[j] = sim.output["u"]
            except KeyError:
                raise RuntimeError(
                    f"no rule fired for e_norm={e[j]!r}, de_norm={de[j]!r} (joint {j}); "
                    f"scikit-fuzzy returned no output"
                ) from None
        return out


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
    raise ValueError(f"engine must be 'fast' or 'skfuzzy', got {_short(engine)}")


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
    h = _check_step(h)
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


def _check_step(h: Any) -> float:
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
            raise ValueError(f"{name} must be a 1-D array of numbers, got {_short(grid)}") \
                from None
        if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be a non-empty 1-D array of finite numbers, got "
                             f"{_short(grid)}")
        grids.append(arr)
    e, de = np.meshgrid(grids[0], grids[1], indexing="ij")
    engine = FuzzyEngine(rule_table, n_points, n_joints=e.size)
    return engine.evaluate(e.ravel(), de.ravel()).reshape(e.shape)


# --------------------------------------------------------------------------- the law

class FuzzyLaw(OuterLoopLaw):
    """The paper's fuzzy outer-loop law, ``u = S_u · f(clip(e / S_e), clip(ė / S_de))``.

    Per joint: ``e = q_d − q`` [rad] and ``ė = qd_d − qd`` [rad/s] are normalised by ``S_e``
    and ``S_de``, clipped to [-1, 1], fed to the fuzzy system ``f`` (Mamdani, see the module
    docstring) and the crisp output is scaled by ``S_u`` to ``u`` [rad/s²]. Near the origin
    it acts like a PD law with ``Kp = S_u/S_e·f_x`` and ``Kv = S_u/S_de·f_y``
    (:meth:`small_signal_gains`); :meth:`matching_pd` picks the scalings for given gains.

    Args:
        e_scale: ``S_e`` [rad], the error mapped to the universe edge; scalar or 6 values,
            > 0 and finite. Default :data:`DEFAULT_E_SCALE_RAD`.
        de_scale: ``S_de`` [rad/s]; scalar or 6 values, > 0. ``None``: chosen so that
            ``∂u/∂ė`` at the origin is :data:`~pumactl.controllers.linear.DEFAULT_KV`
            (20 s⁻¹) with the ``u_scale`` in use.
        u_scale: ``S_u`` [rad/s²]; scalar or 6 values, > 0. ``None``: chosen so that
            ``∂u/∂e`` at the origin is ``DEFAULT_KP`` (100 s⁻²). With both ``None`` the law
            is ``FuzzyLaw.matching_pd()`` (defaults).
        rule_table: 7×7 output labels; default the paper's Table 1
            (:data:`PAPER_RULE_TABLE`).
        n_points: universe grid size (default :data:`N_POINTS`).
        engine: ``"fast"`` (:class:`FuzzyEngine`, default) or ``"skfuzzy"``
            (:class:`SkfuzzyEngine`, the slow reference).

    Raises:
        ValueError: a scale that is not positive and finite or has the wrong length, a bad
            rule table, ``n_points`` or engine name.
    """

    name = "flc"

    def __init__(self, e_scale: ArrayLike = DEFAULT_E_SCALE_RAD,
                 de_scale: ArrayLike | None = None, u_scale: ArrayLike | None = None, *,
                 rule_table: Any = PAPER_RULE_TABLE, n_points: int = N_POINTS,
                 engine: Literal["fast", "skfuzzy"] | str = "fast") -> None:
        self.e_scale = vector("e_scale", e_scale, positive=True)
        de = None if de_scale is None else vector("de_scale", de_scale, positive=True)
        us = None if u_scale is None else vector("u_scale", u_scale, positive=True)
        self.engine = make_engine(engine, rule_table, n_points)
        self.rule_table: RuleTable = self.engine.rule_table
        self.n_points: int = self.engine.n_points
        self.surface_slopes: tuple[float, float] = surface_slopes(self.engine)
        """``(f_x, f_y)``: the normalised surface slopes at the origin (measured)."""
        fx, fy = self.surface_slopes
        if us is None:
            us = DEFAULT_KP * self.e_scale / _positive_slope("f_x", fx)
        if de is None:
            de = us * _positive_slope("f_y", fy) / DEFAULT_KV
        self.de_scale: NDArray[np.float64] = de
        self.u_scale: NDArray[np.float64] = us
        self._en = np.zeros(6)
        self._den = np.zeros(6)

    @classmethod
    def matching_pd(cls, kp: ArrayLike = DEFAULT_KP, kv: ArrayLike = DEFAULT_KV,
                    e_scale: ArrayLike = DEFAULT_E_SCALE_RAD, *,
                    rule_table: Any = PAPER_RULE_TABLE, n_points: int = N_POINTS,
                    engine: Literal["fast", "skfuzzy"] | str = "fast") -> FuzzyLaw:
        """A fuzzy law whose small-signal slopes at the origin equal the PD gains.

        With ``u = S_u·f(e/S_e, ė/S_de)``: ``∂u/∂e = S_u/S_e·f_x`` and
        ``∂u/∂ė = S_u/S_de·f_y`` at the origin, so ``S_u = Kp·S_e/f_x`` and
        ``S_de = S_u·f_y/Kv``, with ``f_x, f_y`` measured on the surface
        (:func:`surface_slopes`). Both slopes are positive for the paper's and the diagonal
        table (for the paper's, ``f_x = f_y``, so ``S_de = S_e·Kp/Kv``).

        Args:
            kp: ``∂u/∂e`` to match [s⁻²], scalar or 6 values, > 0.
            kv: ``∂u/∂ė`` to match [s⁻¹], scalar or 6 values, > 0.
            e_scale: ``S_e`` [rad] (kept as given), scalar or 6 values, > 0.
            rule_table: 7×7 output labels.
            n_points: universe grid size.
            engine: ``"fast"`` or ``"skfuzzy"``.

        Returns:
            The law; :meth:`small_signal_gains` reports the slopes it achieves. They hold
            for small errors only: with the paper's table the secant gain ``f(x, 0)/x``
            drops from f_x = 1.505 to ≈ 1 for 0.2 ≤ |x| ≤ 2/3 (x = e/S_e), so the law is
            about 2/3 as stiff as the PD beyond ~0.2·S_e, and it saturates at
            ``|u| = (8/9)·S_u`` for |x| ≥ 1.

        Raises:
            ValueError: bad gains or scales (naming the argument), or a rule table whose
                surface slopes at the origin are not positive (then no positive scaling can
                match a positive gain).
        """
        kp_v = vector("kp", kp, positive=True)
        kv_v = vector("kv", kv, positive=True)
        e_v = vector("e_scale", e_scale, positive=True)
        law = cls(e_v, 1.0, 1.0, rule_table=rule_table, n_points=n_points, engine=engine)
        de_v, u_v = _matching_scales(kp_v, kv_v, e_v, law.surface_slopes)
        law.de_scale = de_v
        law.u_scale = u_v
        return law

    def compute(self, e: NDArray[np.float64], de: NDArray[np.float64], dt: float,
                out: NDArray[np.float64]) -> NDArray[np.float64]:
        """Write ``u`` [rad/s²] for error ``e`` [rad] and rate ``de`` [rad/s] into ``out``.

        Stateless (``dt`` is unused); allocates nothing with the fast engine.

        Args:
            e: ``q_d − q`` [rad], shape (6,).
            de: ``qd_d − qd`` [rad/s], shape (6,).
            dt: control period [s] (unused).
            out: float64 array of shape (6,) that receives ``u``.

        Returns:
            ``out``.
        """
        en, den = self._en, self._den
        _div(e, self.e_scale, en)  # positional out: cheaper than out= on 6-wide arrays
        _div(de, self.de_scale, den)
        self.engine.evaluate(en, den, out)
        _mul(out, self.u_scale, out)
        return out

    def small_signal_gains(self, h: float = DEFAULT_SLOPE_STEP,
                           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Measured slopes of this law at zero error: ``(∂u/∂e [s⁻²], ∂u/∂ė [s⁻¹])``.

        Finite differences through :meth:`compute` itself, with steps ``h·S_e`` and
        ``h·S_de`` per joint and the Richardson step of :func:`surface_slopes`, so they show
        what the law actually does (compare with the PD gains ``Kp``, ``Kv``).

        Args:
            h: step in normalised units (see :data:`DEFAULT_SLOPE_STEP`), 0 < h ≤ 0.01.

        Returns:
            Two arrays of shape (6,).

        Raises:
            ValueError: bad ``h``.
        """
        h = _check_step(h)
        zero = np.zeros(6)
        up, dn = np.empty(6), np.empty(6)
        slopes = []
        for scale, first in ((self.e_scale, True), (self.de_scale, False)):
            d = []
            for step in (h, 2.0 * h):
                delta = step * scale
                self.compute(delta if first else zero, zero if first else delta, 0.0, up)
                self.compute(-delta if first else zero, zero if first else -delta, 0.0, dn)
                d.append((up - dn) / (2.0 * delta))
            slopes.append(2.0 * d[0] - d[1])
        return slopes[0], slopes[1]

    def params(self) -> dict[str, Any]:  # type: ignore[override]
        """Every scaling used (lists per joint), the rule table, engine and surface slopes."""
        fx, fy = self.surface_slopes
        return {
            "e_scale_rad": self.e_scale.tolist(),
            "de_scale_rad_per_s": self.de_scale.tolist(),
            "u_scale_rad_per_s2": self.u_scale.tolist(),
            "Kp_equivalent_per_s2": (self.u_scale / self.e_scale * fx).tolist(),
            "Kv_equivalent_per_s": (self.u_scale / self.de_scale * fy).tolist(),
            "surface_slopes_fx_fy": [fx, fy],
            "rule_table": [list(row) for row in self.rule_table],
            "n_points": self.n_points,
            "engine": self.engine.name,
        }


def _positive_slope(name: str, value: float) -> float:
    if not value > 0.0:
        raise ValueError(
            f"cannot match PD gains: the rule table's surface slope {name} at the origin must "
            f"be > 0 (then no positive scaling can give a positive gain), got {value:.6g}"
        )
    return value


def _matching_scales(kp: ArrayLike, kv: ArrayLike, e_scale: NDArray[np.float64],
                     slopes: tuple[float, float],
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(S_de, S_u)`` with ``S_u/S_e·f_x = Kp`` and ``S_u/S_de·f_y = Kv``."""
    fx = _positive_slope("f_x", slopes[0])
    fy = _positive_slope("f_y", slopes[1])
    u_scale = np.asarray(kp, dtype=np.float64) * e_scale / fx
    de_scale = u_scale * fy / np.asarray(kv, dtype=np.float64)
    return np.broadcast_to(de_scale, (6,)).copy(), np.broadcast_to(u_scale, (6,)).copy()


__all__ = [
    "DEFAULT_E_SCALE_RAD", "DEFAULT_SLOPE_STEP", "DIAGONAL_RULE_TABLE", "LABELS", "N_POINTS",
    "PAPER_RULE_TABLE", "Engine", "FuzzyEngine", "FuzzyLaw", "RuleTable", "SkfuzzyEngine",
    "build_control_system", "control_surface", "make_engine", "membership_functions",
    "surface_slopes", "validate_n_points", "validate_rule_table",
]

