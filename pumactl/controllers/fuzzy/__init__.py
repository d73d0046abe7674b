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
* :class:`FuzzyEngine` computes the same number in closed form (about 2 µs per six-joint
  call with its compiled feature kernel ``_features.c``, about 12 µs on its NumPy path; the
  same numbers bit for bit), including scikit-fuzzy's clip-point upsampling and chord
  centroid; it agrees with scikit-fuzzy to about 1e-14.

One concept per module; the notes on scikit-fuzzy 0.5.0's behaviour stand beside the code
they concern:

* :mod:`~pumactl.controllers.fuzzy.rules`: labels, rule tables, universes, membership
  functions and their validation;
* :mod:`~pumactl.controllers.fuzzy.skfuzzy_system`: the scikit-fuzzy ``ControlSystem`` and
  :class:`SkfuzzyEngine`;
* :mod:`~pumactl.controllers.fuzzy.engine`: the :class:`Engine` interface, the closed-form
  :class:`FuzzyEngine`, :func:`make_engine`, :func:`surface_slopes`, :func:`control_surface`;
* :mod:`~pumactl.controllers.fuzzy.law`: :class:`FuzzyLaw`, the outer-loop law.

Every name is re-exported here, so ``from pumactl.controllers.fuzzy import X`` works for all
of them.
"""

from __future__ import annotations

from pumactl.controllers.fuzzy.engine import (
    DEFAULT_SLOPE_STEP,
    Engine,
    FuzzyEngine,
    control_surface,
    make_engine,
    surface_slopes,
)
from pumactl.controllers.fuzzy.law import DEFAULT_E_SCALE_RAD, FuzzyLaw
from pumactl.controllers.fuzzy.rules import (
    DIAGONAL_RULE_TABLE,
    LABELS,
    N_POINTS,
    PAPER_RULE_TABLE,
    RuleTable,
    membership_functions,
    validate_n_joints,
    validate_n_points,
    validate_rule_table,
)
from pumactl.controllers.fuzzy.skfuzzy_system import SkfuzzyEngine, build_control_system

__all__ = [
    "DEFAULT_E_SCALE_RAD", "DEFAULT_SLOPE_STEP", "DIAGONAL_RULE_TABLE", "LABELS", "N_POINTS",
    "PAPER_RULE_TABLE", "Engine", "FuzzyEngine", "FuzzyLaw", "RuleTable", "SkfuzzyEngine",
    "build_control_system", "control_surface", "make_engine", "membership_functions",
    "surface_slopes", "validate_n_joints", "validate_n_points", "validate_rule_table",
]
