"""The reference engine: the fuzzy system built and run with scikit-fuzzy.

:func:`build_control_system` builds the ``skfuzzy.control.ControlSystem`` (49 rules, the
library's defaults: AND = min, min activation, max aggregation, centroid defuzzification);
:class:`SkfuzzyEngine` runs ``ControlSystemSimulation.compute()`` joint by joint, the
reference the closed-form :class:`~pumactl.controllers.fuzzy.engine.FuzzyEngine` is checked
against. Slow: tens to hundreds of ms per six-joint call.

scikit-fuzzy 0.5.0 behaviour worth knowing (checked against its source):

* If no rule fires, ``compute()`` returns silently and ``output`` has no ``"u"`` key
  (``lenient=True`` swallows the empty-membership error). With a complete 7×7 table that
  cannot happen for a finite input: the sets of each input sum to 1, so some rule fires
  with strength ≥ 1/2. :class:`SkfuzzyEngine` raises ``RuntimeError`` if it ever did.
* A NaN input is *ignored* by scikit-fuzzy's ``np.fmin`` AND (e = NaN, de = 0 gives
  u ≈ 0); :class:`~pumactl.controllers.fuzzy.engine.FuzzyEngine` returns NaN instead (NumPy
  may warn about the cast). ±inf is clipped like any out-of-range value by both.
* ``ControlSystem.rules`` builds a fresh ``RuleOrderGenerator`` on every access, so the
  rule order is re-resolved with NetworkX on every ``compute()`` (~25 ms for 49 rules);
  ``memoize_rule_order=True`` resolves it once (same rules, same order, bit-identical
  results, ~1.8 ms per compute).
* Simulations built on one ``ControlSystem`` share its input slot (the last value set on
  any of them is what the next ``compute()`` uses) and, with ``cache=True``, a cache flush
  in one simulation makes another return its *previous* output on a cache hit.
  :class:`SkfuzzyEngine` therefore sets each joint's inputs right before that joint's
  ``compute()`` and uses ``cache=False``.

scikit-fuzzy is imported inside the functions, so importing this module does not load it.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl.controllers.fuzzy.rules import (
    LABELS,
    N_POINTS,
    PAPER_RULE_TABLE,
    RuleTable,
    membership_functions,
    validate_n_joints,
    validate_n_points,
    validate_rule_table,
)

# --------------------------------------------------------------------------- the system

@functools.cache
def memoized_control_system_class() -> type:
    from skfuzzy import control as ctrl  # scikit-fuzzy is a slow import: only when it is used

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
    from skfuzzy import control as ctrl  # scikit-fuzzy is a slow import: only when it is used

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
    cls = memoized_control_system_class() if memoize_rule_order else ctrl.ControlSystem
    return cls(rules)


# --------------------------------------------------------------------------- the engine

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
        fis: a :class:`~pumactl.controllers.fuzzy.fis.FisSystem` (a MATLAB ``.fis`` file)
            whose :meth:`~pumactl.controllers.fuzzy.fis.FisSystem.control_system` to run
            instead of the 7×7 table (``rule_table`` is then its table, or ``None`` when it
            has none; the rule order is memoized).

    Raises:
        ValueError: bad ``rule_table``, ``n_points`` or ``n_joints``.
    """

    name = "skfuzzy"

    def __init__(self, rule_table: Any = PAPER_RULE_TABLE, n_points: int = N_POINTS, *,
                 n_joints: int = 6, memoize_rule_order: bool = False,
                 fis: Any = None) -> None:
        from skfuzzy import control as ctrl  # scikit-fuzzy is a slow import: only when it is used

        self.n_points: int = validate_n_points(n_points)
        self.n_joints: int = validate_n_joints(n_joints)
        self._names = ("e", "de", "u")
        if fis is None:
            self.rule_table: RuleTable | None = validate_rule_table(rule_table)
            self.control_system = build_control_system(self.rule_table, self.n_points,
                                                       memoize_rule_order=memoize_rule_order)
        else:
            self.rule_table = fis.rule_table()
            self.control_system = fis.control_system(self.n_points)
            self._names = (fis.inputs[0].name, fis.inputs[1].name, fis.output.name)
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
        name_e, name_de, name_u = self._names
        e = np.broadcast_to(np.asarray(e_norm, dtype=np.float64), (n,))
        de = np.broadcast_to(np.asarray(de_norm, dtype=np.float64), (n,))
        if out is None:
            out = np.empty(n)
        for j, sim in enumerate(self.simulations):
            sim.input[name_e] = float(e[j])
            sim.input[name_de] = float(de[j])
            sim.compute()
            try:
                out[j] = sim.output[name_u]
            except KeyError:
                raise RuntimeError(
                    f"no rule fired for e_norm={e[j]!r}, de_norm={de[j]!r} (joint {j}); "
                    f"scikit-fuzzy returned no output"
                ) from None
        return out


__all__ = ["SkfuzzyEngine", "build_control_system"]
