"""PD with gravity compensation (Takegaki & Arimoto, 1981): ``tau = Kp·e + Kd·ė + g(q)``.

A torque law that is not computed torque: no inertia, no Coriolis terms, no feed-forward of
the reference's acceleration — only the nominal model's gravity ``g(q)`` at the measured
``q``. Conventions: ``e = q_d − q`` [rad], ``ė = qd_d − qd`` [rad/s], ``Kp`` [N·m/rad],
``Kd`` [N·m·s/rad] (diagonal, one per joint), ``tau`` [N·m].

**Steady state under a constant disturbance.** The plant is ``M(q)q̈ + c(q, q̇) + g_p(q) =
tau + tau_d`` (``tau_d`` added to its generalised forces). At rest at the goal (``q̇ = q̇_d =
0``, ``q̈ = 0``) the law gives ``tau = Kp·e + ĝ(q)`` (``ĝ``: the nominal gravity), so

    Kp·e = g_p(q) − ĝ(q) − tau_d,

and with an exact gravity model (``ĝ = g_p``: no payload, no mass error) ``e_ss = −Kp⁻¹·tau_d``
exactly, whatever ``q`` is: the arm gives way by ``Kp⁻¹·tau_d`` *along* the disturbance
(``q_ss = q_d + Kp⁻¹·tau_d``). With a payload the gravity error adds ``Kp⁻¹·(g_p − ĝ)(q_ss)``.
By Takegaki–Arimoto, with ``Kp, Kd > 0`` the undisturbed equilibrium ``e = 0`` is globally
asymptotically stable for a constant ``q_d`` (Lyapunov function ``½q̇ᵀMq̇ + ½eᵀKp·e``).

Default gains: ``Kp = ωn²·diag M(q_f)``, ``Kd = 2ζωn·diag M(q_f)`` with ``ωn = 10 rad/s``,
``ζ = 1`` — the PD-CTC's default ``Kp = 100 s⁻²``, ``Kv = 20 s⁻¹`` scaled by each joint's own
inertia at the paper's goal (``M`` with the reflected motor inertia, the nominal model),
rounded to two figures (computed with ``NominalModel(load_model(scene=False)).M(qf)``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import vector
from pumactl.controllers.torque import NominalModel, Reference, TorqueLaw

__all__ = ["DEFAULT_PDG_KD", "DEFAULT_PDG_KP", "PDGravityLaw"]

DEFAULT_PDG_KP: tuple[float, ...] = (270.0, 760.0, 120.0, 20.0, 18.0, 21.0)
"""Default proportional gains [N·m/rad]: ``100 s⁻² · diag M(q_f)`` rounded."""
DEFAULT_PDG_KD: tuple[float, ...] = (54.0, 150.0, 24.0, 4.1, 3.6, 4.1)
"""Default derivative gains [N·m·s/rad]: ``20 s⁻¹ · diag M(q_f)`` rounded."""


class PDGravityLaw(TorqueLaw):
    """``tau = Kp·e + Kd·ė + g(q)`` on the nominal model's gravity.

    Args:
        kp: proportional gains [N·m/rad], a scalar or one per joint, ≥ 0.
        kd: derivative gains [N·m·s/rad], a scalar or one per joint, ≥ 0.
    """

    name = "pdg"

    def __init__(self, kp: ArrayLike = DEFAULT_PDG_KP, kd: ArrayLike = DEFAULT_PDG_KD) -> None:
        self.kp = vector("kp", kp, nonnegative=True)
        self.kd = vector("kd", kd, nonnegative=True)
        self._tmp = np.zeros(6)

    def torque(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64],
               ref: Reference, model: NominalModel,
               out: NDArray[np.float64]) -> NDArray[np.float64]:
        np.subtract(ref.q, q, out=out)
        out *= self.kp
        np.subtract(ref.qd, qd, out=self._tmp)
        self._tmp *= self.kd
        out += self._tmp
        out += model.gravity(q)
        return out

    def params(self) -> dict[str, Any]:
        return {"kp": self.kp.tolist(), "kd": self.kd.tolist()}
