"""Computed torque with a disturbance observer: the generalized-momentum observer.

The observer (A. De Luca and R. Mattone, "Sensorless robot collision detection and hybrid
force/motion control", ICRA 2005; S. Haddadin, A. De Luca, A. Albu-Schäffer, "Robot
collisions: a survey on detection, isolation, and identification", IEEE T-RO 33(6), 2017,
§IV) is a nonlinear disturbance observer in the sense of Chen, Ballance, Gawthrop and
O'Reilly (IEEE TIE 47(4), 2000) — the estimate follows the true disturbance through a
first-order low-pass filter — built on the momentum ``p = M(q)q̇``, so it needs neither
``q̈`` nor ``M⁻¹``. For the plant ``M(q)q̈ + C(q, q̇)q̇ + g(q) + f(q̇) = τ + τ_d`` (``τ_d``
*added* to the generalised forces) and ``Ṁ = C + Cᵀ`` (Christoffel ``C``),
``ṗ = τ + τ_d + Cᵀq̇ − g − f``, and the observer

    r(t) = K_O·[ p(t) − p(0) − ∫₀ᵗ (τ + Cᵀ(q, q̇)q̇ − g(q) − f(q̇) + r) dt ]      [N·m]

obeys ``ṙ = K_O·(τ_d − r)``: ``r = d̂`` is ``τ_d`` seen through ``Q(s) = K_O/(s + K_O)`` per
joint, whatever ``M(q)`` is (exactly so with an exact model; model errors enter ``d̂`` as a
disturbance, which is what it is for). The control law is computed torque minus the estimate:

    τ = M̂(q)·(q̈_d + K_p·e + K_v·ė) + N̂(q, q̇) − d̂                                   [N·m]

with ``e = q_d − q``, ``ė = qd_d − qd``. Under a constant ``τ_d`` and an exact model, ``d̂ →
τ_d`` and the loop becomes PD-CTC's, so the steady error goes to zero (tested: estimate
within 1 % of the paper's ``τ_d``, ``|e| < 1e-6`` rad, ideal hardware).

Discrete form, at the control period ``T``: at sample ``k``, ``r_k = K_O·(p_k − p_0 − I_k)``,
``τ_k`` as above with ``d̂ = r_k``, and ``I_{k+1} = I_k + T·(τ̄_k + C_kᵀq̇_k − g_k − f_k +
r_k)`` with ``τ̄_k`` the torque over ``[t_k, t_{k+1})`` that the observer is fed (stable for
``K_O·T < 2``; at rest the fixed point ``r = τ_d`` is exact). ``M``, ``C``, ``g`` come from
Pinocchio (:mod:`pumactl.regressor`) on the nominal model, ``f`` is the nominal friction
(``bias − Cq̇ − g``; zero on the paper's friction-free arm).

**Which torque the observer sees** (``observer_input``):

* ``"applied"`` (default): the torque the plant *received* over the period —
  :attr:`~pumactl.controllers.torque.NominalModel.applied`, the command after the hardware's
  torque path (delay, saturation), what a real PUMA's motor-current measurement gives. It is
  known one period later, so ``I_{k+1}`` is formed at sample ``k + 1`` from the stored
  ``C_kᵀq̇_k − g_k − f_k`` and ``r_k`` (the same operations in the same order). The estimate
  is then the disturbance alone: the torque path's deficit (``τ_cmd − τ_applied``: a torque
  clipped at its limit, a command not yet through the delay) is not taken for a disturbance
  and fed back (with the commanded form, saturation winds the estimate up: ``d̂`` grows by the
  clipped part and asks for still more). The default because it is what the hardware
  measures and what the observer's equation assumes (``τ`` in ``ṗ = τ + τ_d + …`` is the
  torque acting on the arm).
* ``"commanded"``: the law's own command ``τ_k`` (the form before; the integral updated at
  sample ``k``). Delay and saturation then enter ``d̂`` as a disturbance.

On ``ideal`` hardware the plant receives the command, so the two forms give the same numbers
bit for bit (tested); where no loop reports the applied torque (``model.applied`` is
``None``: the law called on its own, the damping linearisation on the ideal nominal loop)
``"applied"`` uses the command, which is what the plant receives there. The batched form
(:mod:`pumactl.controllers.batched_laws`) takes the batch's ``applied``.

Defaults: ``K_p = 100 s⁻²``, ``K_v = 20 s⁻¹`` (PD-CTC's) and ``K_O = 50 s⁻¹`` (a 20 ms
observer time constant, five times faster than the 10 rad/s tracking loop).

**Noise**: ``d̂`` contains ``K_O·M(q)·q̇`` of the *measured* velocity, unfiltered, so on the
``puma`` hardware profile (quantised encoders, estimated velocity) the observer passes velocity
noise into the torque. Measured (``pumactl simulate --controller dob --scenario payload
--hardware puma --params ...``, the run's ``torque_chatter_nm``: the largest per-joint 20 Hz
high-pass RMS): 0.74, 0.99, 1.24, 1.73 N·m for ``K_O`` = 10, 20, 30, 50 s⁻¹ (the commanded
form: 0.75, 0.99, 1.22, 1.72) against PD-CTC's 0.51 N·m, while the RMS error falls from
2.94e-3 to 6.38e-4 rad (commanded: 2.91e-3 to 6.07e-4; PD-CTC: 0.101 rad). The tuner's
chatter bound (1 % of each joint's torque limit) trades ``K_O`` against chatter.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import short_repr, vector
from pumactl.controllers.linear import DEFAULT_KP, DEFAULT_KV
from pumactl.controllers.torque import NominalModel, Reference, TorqueLaw
from pumactl.model import has_friction
from pumactl.regressor import regressor_for

__all__ = ["DEFAULT_DOB_KO", "DEFAULT_OBSERVER_INPUT", "OBSERVER_INPUTS",
           "DisturbanceObserverLaw"]

DEFAULT_DOB_KO: float = 50.0
"""Default observer gain K_O [1/s] (the bandwidth of ``Q(s) = K_O/(s + K_O)``)."""
OBSERVER_INPUTS: tuple[str, ...] = ("applied", "commanded")
"""Which torque the observer integrates: the plant's (after the torque path) or the law's."""
DEFAULT_OBSERVER_INPUT: str = "applied"
"""The torque the plant received (the motor-current measurement; see the module)."""


class DisturbanceObserverLaw(TorqueLaw):
    """Computed torque minus the momentum observer's disturbance estimate (see the module).

    Args:
        kp: ``K_p`` [1/s²], scalar or 6 values, ≥ 0.
        kv: ``K_v`` [1/s], scalar or 6 values, ≥ 0.
        k_o: observer gain ``K_O`` [1/s], scalar or 6 values, ≥ 0 (0: no observer, plain
            PD-CTC).
        observer_input: the torque the observer integrates, one of
            :data:`OBSERVER_INPUTS`: ``"applied"`` (default: what the plant received, after
            the hardware's delay and saturation) or ``"commanded"`` (the law's command).

    Raises:
        ValueError: a bad value (names it).
    """

    name = "dob"
    label = "CTC + DOB"

    def __init__(self, kp: ArrayLike = DEFAULT_KP, kv: ArrayLike = DEFAULT_KV,
                 k_o: ArrayLike = DEFAULT_DOB_KO,
                 observer_input: str = DEFAULT_OBSERVER_INPUT) -> None:
        self.kp = vector("kp", kp, nonnegative=True)
        self.kv = vector("kv", kv, nonnegative=True)
        self.k_o = vector("k_o", k_o, nonnegative=True)
        if not isinstance(observer_input, str) or observer_input not in OBSERVER_INPUTS:
            raise ValueError(f"observer_input must be one of {', '.join(OBSERVER_INPUTS)}, "
                             f"got {short_repr(observer_input)}")
        self.observer_input = observer_input
        self._beta = np.zeros(6)
        self.d_hat = np.zeros(6)
        """The disturbance estimate ``d̂`` [N·m] of the last sample."""
        self._reg: Any = None
        self._friction = False
        self._integral = np.zeros(6)
        self._p0: NDArray[np.float64] | None = None
        self._acc = np.zeros(6)
        self._tmp = np.zeros(6)

    def reset(self, model: NominalModel) -> None:
        self._reg = regressor_for(model.mjmodel, self._reg)
        self._friction = has_friction(model.mjmodel)
        self._integral[:] = 0.0
        self._p0 = None
        self.d_hat[:] = 0.0
        self._beta[:] = 0.0

    def torque(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64],
               ref: Reference, model: NominalModel,
               out: NDArray[np.float64]) -> NDArray[np.float64]:
        if self._reg is None or self._reg.source is not model.mjmodel:
            self.reset(model)
        reg, acc, tmp = self._reg, self._acc, self._tmp
        p = reg.mass_matrix(q) @ qd                          # p = M(q)·q̇
        beta = reg.coriolis(q, qd).T @ qd                    # Cᵀq̇ − g − f
        beta -= reg.gravity(q)
        if self._friction:
            beta -= model.bias(q, qd) - reg.rigid_bias(q, qd)
        applied = model.applied if self.observer_input == "applied" else None
        if self._p0 is None:
            self._p0 = p
        elif applied is not None:                            # the last period, as received:
            tmp[:] = applied                                 # I += T(τ̄ + Cᵀq̇ − g − f + r)
            tmp += self._beta
            tmp += self.d_hat
            tmp *= model.control_period_s
            self._integral += tmp
        np.subtract(p, self._p0, out=tmp)
        tmp -= self._integral
        np.multiply(self.k_o, tmp, out=self.d_hat)          # r = K_O(p − p0 − I)
        np.subtract(ref.q, q, out=acc)
        acc *= self.kp
        np.subtract(ref.qd, qd, out=tmp)
        tmp *= self.kv
        acc += tmp
        acc += ref.qdd                                       # q̈_d + K_p·e + K_v·ė
        np.subtract(model.inverse(q, qd, acc), self.d_hat, out=out)
        if applied is not None:
            self._beta[:] = beta                             # for the next sample's update
            return out
        tmp[:] = out
        tmp += beta
        tmp += self.d_hat
        tmp *= model.control_period_s
        self._integral += tmp                                # I += T(τ + Cᵀq̇ − g − f + r)
        return out

    def params(self) -> dict[str, Any]:
        return {"kp": self.kp.tolist(), "kv": self.kv.tolist(), "k_o": self.k_o.tolist(),
                "observer_input": self.observer_input}

    def signals(self) -> dict[str, Any]:
        return {"d_hat": self.d_hat.copy()}
