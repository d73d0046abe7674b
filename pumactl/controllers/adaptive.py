"""Slotine–Li adaptive control (J.-J. E. Slotine and W. Li, "On the adaptive control of robot
manipulators", IJRR 6(3):49-59, 1987; *Applied Nonlinear Control*, 1991, ch. 9.2) and its
fixed-parameter form, the passivity-based law.

With ``e = q_d − q`` [rad], ``ė = qd_d − qd`` [rad/s] and ``Λ`` [1/s] (diagonal):

    q̇_r = q̇_d + Λ·e,   q̈_r = q̈_d + Λ·ė                 reference velocity, acceleration
    s   = q̇_r − q̇ = ė + Λ·e                              [rad/s]
    τ   = Y(q, q̇, q̇_r, q̈_r)·â + J_m ⊙ q̈_r + f̂(q̇) + K_D·s     [N·m]
    â̇   = Γ·Yᵀ·s                                          (adapted entries of â only)

``Y`` is the (6, 60) regressor of ``M(q)·q̈_r + C(q, q̇)·q̇_r + g(q)`` in the 60 inertial
parameters with the Christoffel ``C`` (:mod:`pumactl.regressor`, on Pinocchio); ``J_m`` the
reflected motor inertia and ``f̂`` the nominal joint friction (viscous and MuJoCo's friction
loss, ``bias(q, q̇) − C(q, q̇)q̇ − g(q)`` of the nominal model; zero on the paper's
friction-free arm) are known and not adapted. ``â`` starts at the nominal model's ``θ``.

**Signs**: ``s`` is built from ``e = q_d − q``, so ``s > 0`` when the joint lags; the paper
writes ``s = q̃̇ + Λq̃`` with ``q̃ = q − q_d`` (``−s`` here), ``τ = Yâ − K_D·s`` and
``â̇ = −ΓYᵀs`` — the same law. With ``θ̃ = â − θ`` and a plant ``Mq̈ + Cq̇ + g = τ``,
``M·ṡ = −Y·θ̃ − (C + K_D)·s``, and ``V = ½sᵀMs + ½θ̃ᵀΓ⁻¹θ̃`` has ``V̇ = −sᵀK_D·s ≤ 0``
because ``Ṁ − 2C`` is skew (tested): ``s → 0``, hence ``e → 0``; ``â`` converges to the true
parameters only along directions the reference excites persistently.

**What adapts**: the 10 parameters (mass, first moments, inertia about the joint origin, see
:data:`pumactl.regressor.PARAM_NAMES`) of each link in ``links`` — by default link 6 alone,
which carries the payload; ``"all"`` adapts all 60. ``Γ`` is diagonal: ``gamma_m`` for the
masses, ``gamma_c`` for the first moments, ``gamma_i`` for the inertias; for a parameter in
unit ``P`` (kg, kg·m, kg·m²) its ``γ`` is in ``P²/(N·m·rad)`` (``Y``'s column is in N·m per
``P``, ``s`` in rad/s). The estimated payload mass ``â_m6 − m6_nominal`` [kg] is logged
as the signal ``payload_kg``, link 6's estimate as ``theta_link6``. The update is explicit
Euler at the control period, after the torque (``τ_k`` uses ``â_k``).

**Defaults**: ``Λ = 10 s⁻¹`` and ``K_D = 10 s⁻¹ · diag M(q_f)`` (:data:`DEFAULT_SL_KD`): with
an exact model ``ṡ ≈ −10·s`` and ``ė = s − Λe``, a double pole at −10 rad/s — PD-CTC's
default closed loop. Γ by :data:`DEFAULT_GAMMA_M` etc.

**Limits** (the textbook law: no projection, no normalisation, no dead zone): the update is
explicit Euler, so a large ``T·Γ·YᵀY`` — fast references, large errors — makes it unstable,
and nothing bounds ``â``. Measured on the paper's payload move (``simulate("adaptive",
"payload", duration_s=D, hold_s=0.5)``): D = 5 s ends at 5.94 kg, D = 0.5 s at 8.1 kg, D =
0.3 s at 72 kg, D = 0.2 s diverges after 46 ms.

**Passivity-based law** (``pbc``, :class:`PassivityBasedLaw`): the same ``τ`` with ``â``
fixed at the nominal ``θ`` (``Γ = 0``): Slotine–Li's non-adaptive form, in the family of
Paden & Panja (IJC 47(6), 1988) and Berghuis, Ortega & Nijmeijer (IEEE TRA 9(6), 1993).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import finite_float, short_repr, vector
from pumactl.controllers.torque import NominalModel, Reference, TorqueLaw
from pumactl.model import has_friction
from pumactl.regressor import regressor_for

__all__ = ["DEFAULT_GAMMA_C", "DEFAULT_GAMMA_I", "DEFAULT_GAMMA_M", "DEFAULT_SL_KD",
           "DEFAULT_SL_LAMBDA", "PassivityBasedLaw", "SlotineLiLaw", "parse_links"]

DEFAULT_SL_LAMBDA: float = 10.0
"""Default Λ [1/s]."""
DEFAULT_SL_KD: tuple[float, ...] = (27.0, 76.0, 12.0, 2.0, 1.8, 2.1)
"""Default K_D [N·m·s/rad]: ``10 s⁻¹ · diag M(q_f)`` of the nominal model (with the motor
inertia) at the paper's goal, rounded to two figures (``diag M(q_f)`` = 2.695, 7.562, 1.177,
0.2042, 0.1817, 0.2059 kg·m², ``NominalModel(load_model(scene=False)).M(qf)``)."""
DEFAULT_GAMMA_M: float = 50.0
"""Default adaptation gain of the masses [kg²/(N·m·rad)]. Chosen on the persistently
exciting reference of ``tests/torque_loop.py`` with the 6 kg payload: the estimate is within
4 % from 2 s on and within 1 % from 10 s on (200/20/2 converge as fast but wander by up to
10 %)."""
DEFAULT_GAMMA_C: float = 5.0
"""Default adaptation gain of the first moments [(kg·m)²/(N·m·rad)]."""
DEFAULT_GAMMA_I: float = 0.5
"""Default adaptation gain of the inertias [(kg·m²)²/(N·m·rad)]."""


class SlotineLiLaw(TorqueLaw):
    """Slotine–Li adaptive control (see the module for the equations and signs).

    Args:
        lam: ``Λ`` [1/s], scalar or 6 values, > 0.
        kd: ``K_D`` [N·m·s/rad], scalar or 6 values, > 0.
        gamma_m, gamma_c, gamma_i: adaptation gains of the masses, first moments and
            inertias of the adapted links (≥ 0).
        links: the adapted links (1-based, e.g. ``[6]`` or ``[4, 5, 6]``) or ``"all"``.

    Raises:
        ValueError: a bad value (names it).
    """

    name = "adaptive"
    label = "Adaptive (Slotine-Li)"
    held_states = ("theta_hat",)
    """States the numeric damping rule holds (:mod:`pumactl.damping`): the parameter
    estimate, which adapts far slower than the loop it serves."""

    def __init__(self, lam: ArrayLike = DEFAULT_SL_LAMBDA, kd: ArrayLike = DEFAULT_SL_KD,
                 gamma_m: float = DEFAULT_GAMMA_M, gamma_c: float = DEFAULT_GAMMA_C,
                 gamma_i: float = DEFAULT_GAMMA_I,
                 links: Sequence[int] | str = (6,)) -> None:
        self.lam = vector("lam", lam, positive=True)
        self.kd = vector("kd", kd, positive=True)
        self.gamma_m = finite_float("gamma_m", gamma_m, nonnegative=True)
        self.gamma_c = finite_float("gamma_c", gamma_c, nonnegative=True)
        self.gamma_i = finite_float("gamma_i", gamma_i, nonnegative=True)
        self.links: tuple[int, ...] = _links(links)
        self.theta_hat: NDArray[np.float64] = np.zeros(60)
        """The current estimate ``â`` (60,) (set to the nominal ``θ`` by :meth:`reset`)."""
        self.s = np.zeros(6)
        """Last ``s = ė + Λe`` [rad/s]."""
        self._reg: Any = None
        self._friction = False
        self._m6_nominal = 0.0
        idx = np.concatenate([np.arange(10 * (j - 1), 10 * j) for j in self.links])
        contiguous = bool(np.all(np.diff(idx) == 1))
        self._idx: Any = slice(int(idx[0]), int(idx[-1]) + 1) if contiguous else idx
        per_link = np.array([self.gamma_m] + [self.gamma_c] * 3 + [self.gamma_i] * 6)
        self._gamma = np.tile(per_link, len(self.links))
        self._e = np.zeros(6)
        self._de = np.zeros(6)
        self._qr_d = np.zeros(6)
        self._qr_dd = np.zeros(6)

    def reset(self, model: NominalModel) -> None:
        """Build (once per nominal model) the regressor; ``â`` = the nominal ``θ``."""
        self._reg = regressor_for(model.mjmodel, self._reg)
        self.theta_hat = self._reg.theta.copy()
        self._m6_nominal = float(self._reg.theta[50])
        self._friction = has_friction(model.mjmodel)
        self.s[:] = 0.0

    def _adapts(self) -> bool:
        return True

    def torque(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64],
               ref: Reference, model: NominalModel,
               out: NDArray[np.float64]) -> NDArray[np.float64]:
        if self._reg is None or self._reg.source is not model.mjmodel:
            self.reset(model)
        reg, e, de, s = self._reg, self._e, self._de, self.s
        np.subtract(ref.q, q, out=e)
        np.subtract(ref.qd, qd, out=de)
        np.multiply(self.lam, e, out=s)
        s += de                                              # s = ė + Λe
        np.multiply(self.lam, e, out=self._qr_d)
        self._qr_d += ref.qd                                 # q̇_r = q̇_d + Λe
        np.multiply(self.lam, de, out=self._qr_dd)
        self._qr_dd += ref.qdd                               # q̈_r = q̈_d + Λė
        y = reg.slotine_li(q, qd, self._qr_d, self._qr_dd)
        np.dot(y, self.theta_hat, out=out)                   # Y·â
        out += reg.armature * self._qr_dd                    # + J_m ⊙ q̈_r
        out += self.kd * s                                   # + K_D·s
        if self._friction:                                   # + f̂(q̇), the nominal friction
            out += model.bias(q, qd) - reg.rigid_bias(q, qd)
        if self._adapts():                                   # â += T·Γ·Yᵀ·s
            idx = self._idx
            step = y[:, idx].T @ s
            step *= self._gamma
            step *= model.control_period_s
            self.theta_hat[idx] += step
        return out

    def params(self) -> dict[str, Any]:
        return {"lam": self.lam.tolist(), "kd": self.kd.tolist(), "gamma_m": self.gamma_m,
                "gamma_c": self.gamma_c, "gamma_i": self.gamma_i,
                "links": list(self.links) if len(self.links) < 6 else "all"}

    def info(self) -> dict[str, Any]:
        """The current payload-mass estimate and link 6's estimated parameters."""
        if self._reg is None:
            return {}
        return {"payload_kg_estimate": self.payload_kg(),
                "theta_link6_estimate": self._reg.link_params(self.theta_hat, 6)}

    def payload_kg(self) -> float:
        """The estimated payload mass [kg]: link 6's estimated mass minus its nominal one."""
        return float(self.theta_hat[50]) - self._m6_nominal

    def signals(self) -> dict[str, Any]:
        return {"payload_kg": self.payload_kg(), "theta_link6": self.theta_hat[50:60].copy(),
                "s": self.s.copy()}


class PassivityBasedLaw(SlotineLiLaw):
    """``τ = M̂(q)q̈_r + Ĉ(q, q̇)q̇_r + ĝ(q) + f̂(q̇) + K_D·s`` on the nominal parameters: the
    Slotine–Li law without adaptation (see the module).

    Args:
        lam: ``Λ`` [1/s], scalar or 6 values, > 0.
        kd: ``K_D`` [N·m·s/rad], scalar or 6 values, > 0.
    """

    name = "pbc"
    label = "Passivity-based"

    def __init__(self, lam: ArrayLike = DEFAULT_SL_LAMBDA,
                 kd: ArrayLike = DEFAULT_SL_KD) -> None:
        super().__init__(lam, kd, 0.0, 0.0, 0.0, links=(6,))

    def _adapts(self) -> bool:
        return False

    def params(self) -> dict[str, Any]:
        return {"lam": self.lam.tolist(), "kd": self.kd.tolist()}

    def info(self) -> dict[str, Any]:
        return {}

    def signals(self) -> dict[str, Any]:
        return {"s": self.s.copy()}


def _links(links: Any) -> tuple[int, ...]:
    if isinstance(links, str):
        if links != "all":
            raise ValueError(f"links must be 'all' or a list of link numbers 1..6, got "
                             f"{short_repr(links)}")
        return (1, 2, 3, 4, 5, 6)
    try:
        values = [int(v) for v in links]
        ok = all(float(v) == int(v) for v in links)
    except (TypeError, ValueError):
        ok, values = False, []
    if not ok or not values or any(not 1 <= v <= 6 for v in values) \
            or len(set(values)) != len(values):
        raise ValueError(f"links must be 'all' or distinct link numbers 1..6, got "
                         f"{short_repr(links)}")
    return tuple(sorted(values))


def parse_links(links: Any) -> tuple[int, ...]:
    """The adapted links of ``links`` (``"all"`` or distinct link numbers 1..6), sorted.

    Raises:
        ValueError: anything else (names it).
    """
    return _links(links)
