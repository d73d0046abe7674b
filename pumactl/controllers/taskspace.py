"""Task-space torque laws on the flange pose: operational-space control (Khatib 1987) and
Cartesian PD with gravity compensation.

Both read the desired flange pose from the joint reference, ``x_d = FK(q_d)`` (so a
Cartesian path, which reaches the loop as joint references through the closed-form IK,
gives back its own poses to 1e-9; a joint-space move gives the tool path it implies), its
twist ``ẋ_d = J(q_d)·q̇_d`` and acceleration ``ẍ_d = J(q_d)·q̈_d + J̇(q_d, q̇_d)·q̇_d``.

Conventions (world frame, the nominal model's flange site; see
:class:`~pumactl.controllers.torque.NominalModel`):

* pose error ``e = [p_d − p; θ]`` with ``θ`` the rotation vector of ``R_d·Rᵀ`` [m; rad];
* twist error ``ė = [v_d − v; ω_d − ω] = J(q_d)·q̇_d − J(q)·q̇`` [m/s; rad/s];
* gains are diagonal, three for the position and three for the orientation.

**Operational space** (``osc``):
``tau = Jᵀ·Λ·(ẍ_d + Kv·ė + Kp·e − J̇·q̇) + b(q, q̇)`` with ``Λ = (J·M⁻¹·Jᵀ)⁻¹`` the
task-space inertia and ``b`` the nominal bias (Coriolis, gravity, friction). With an exact
model and ``J`` invertible this makes the flange obey ``ë + Kv·ė + Kp·e = 0``: the task-space
twin of PD-CTC, whose default gains (``Kp = 100 s⁻²``, ``Kv = 20 s⁻¹``) it takes.

**Cartesian PD + gravity** (``cpd``): ``tau = Jᵀ·(K_p·e + K_d·ė) + g(q)`` — a spring and
damper at the flange (``K_p`` [N/m, N·m/rad], ``K_d`` [N·s/m, N·m·s/rad]) on top of the
nominal gravity; no inertia model, so it lags on fast paths (the comparison a user asks for).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import vector
from pumactl.controllers.linear import DEFAULT_KP, DEFAULT_KV
from pumactl.controllers.torque import NominalModel, Reference, TorqueLaw

__all__ = ["CartesianPDLaw", "DEFAULT_CPD_KD", "DEFAULT_CPD_KP", "OperationalSpaceLaw",
           "damped_inverse", "pose_and_twist_errors"]

DEFAULT_CPD_KP: tuple[float, ...] = (3000.0, 1200.0, 1700.0, 61.0, 18.0, 21.0)
"""Default Cartesian stiffness [N/m along x, y, z; N·m/rad about them]: ``100 s⁻² · diag Λ(qn)``
rounded, with ``Λ = (J·M⁻¹·Jᵀ)⁻¹`` the nominal task-space inertia at the nominal pose ``qn``
(30, 12, 17 kg; 0.61, 0.18, 0.21 kg·m²) — the PD-CTC's default per-unit gains, as ``pdg``
scales them by the joint inertias."""
DEFAULT_CPD_KD: tuple[float, ...] = (600.0, 240.0, 340.0, 12.0, 3.6, 4.1)
"""Default Cartesian damping [N·s/m; N·m·s/rad]: ``20 s⁻¹ · diag Λ(qn)`` rounded."""


def pose_and_twist_errors(q: NDArray[np.float64], qd: NDArray[np.float64], ref: Reference,
                          model: NominalModel
                          ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                     NDArray[np.float64], NDArray[np.float64]]:
    """``(e, ė, J(q), J(q_d))``: the flange's pose and twist errors (module docstring)."""
    from scipy.spatial.transform import Rotation  # a slow import: here, not at the top
    p, r = model.flange_pose(q)
    p_d, r_d = model.flange_pose(ref.q)
    j = model.jacobian(q)
    j_d = model.jacobian(ref.q)
    e = np.concatenate([p_d - p, Rotation.from_matrix(r_d @ r.T).as_rotvec()])
    de = j_d @ ref.qd - j @ qd
    return e, de, j, j_d


SINGULAR_SIGMA: float = 0.05
"""Below this singular value of ``J`` [m/rad or 1] the operational-space law damps the
inverse (:func:`damped_inverse`)."""
SINGULAR_DAMPING: float = 0.05
"""The largest damping of that inverse (reached at a singular value of 0)."""


def damped_inverse(j: NDArray[np.float64], sigma: float = SINGULAR_SIGMA,
                   damping: float = SINGULAR_DAMPING) -> NDArray[np.float64]:
    """``J⁻¹`` where ``J`` is well conditioned, damped near a singularity (Maciejewski &
    Klein 1988): with ``J = U·S·Vᵀ``, each ``1/s_i`` becomes ``s_i / (s_i² + λ_i²)`` with
    ``λ_i² = damping²·(1 − (s_i/sigma)²)`` for ``s_i < sigma`` and 0 otherwise — the exact
    inverse away from singularities, bounded at them."""
    u, sv, vt = np.linalg.svd(j)
    lam2 = np.where(sv < sigma, damping**2 * (1.0 - (sv / sigma) ** 2), 0.0)
    return (vt.T * (sv / (sv**2 + lam2))) @ u.T


class OperationalSpaceLaw(TorqueLaw):
    """Operational-space control of the flange pose (module docstring).

    ``tau = Jᵀ·Λ·a + b(q, q̇)`` with ``a = ẍ_d + Kv·ė + Kp·e − J̇·q̇`` and
    ``Λ = (J·M⁻¹·Jᵀ)⁻¹``; for a square invertible ``J`` that is ``M·J⁻¹·a + b``, which is
    how it is computed (one ``mj_inverse`` of ``q̈ = J⁻¹·a``), with the damped inverse
    (:func:`damped_inverse`) near a singularity — the paper's move starts at the
    wrist-singular zero pose.

    Args:
        kp: task-space stiffness per unit inertia [1/s²], a scalar or 6 values (x, y, z,
            then rotations), ≥ 0.
        kv: task-space damping per unit inertia [1/s], a scalar or 6 values, ≥ 0.
    """

    name = "osc"
    label = "OSC"

    def __init__(self, kp: ArrayLike = DEFAULT_KP, kv: ArrayLike = DEFAULT_KV) -> None:
        self.kp = vector("kp", kp, nonnegative=True)
        self.kv = vector("kv", kv, nonnegative=True)

    def task_acceleration(self, q: NDArray[np.float64], qd: NDArray[np.float64],
                          ref: Reference, model: NominalModel
                          ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(a, J(q))`` with ``a = ẍ_d + Kv·ė + Kp·e − J̇(q, q̇)·q̇`` [m/s², rad/s²]."""
        e, de, j, j_d = pose_and_twist_errors(q, qd, ref, model)
        xdd_d = j_d @ ref.qdd + model.jacobian_dot(ref.q, ref.qd) @ ref.qd
        return xdd_d + self.kv * de + self.kp * e - model.jacobian_dot(q, qd) @ qd, j

    def torque(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64],
               ref: Reference, model: NominalModel,
               out: NDArray[np.float64]) -> NDArray[np.float64]:
        a, j = self.task_acceleration(q, qd, ref, model)
        out[:] = model.inverse(q, qd, damped_inverse(j) @ a)
        return out

    def params(self) -> dict[str, Any]:
        return {"kp": self.kp.tolist(), "kv": self.kv.tolist()}


class CartesianPDLaw(TorqueLaw):
    """Cartesian PD on the flange pose with the nominal gravity (module docstring).

    Args:
        kp: stiffness, 6 values (or a scalar): [N/m] for x, y, z, [N·m/rad] for the
            rotations, ≥ 0.
        kd: damping, 6 values (or a scalar): [N·s/m], [N·m·s/rad], ≥ 0.
    """

    name = "cpd"
    label = "Cartesian PD+g"

    def __init__(self, kp: ArrayLike = DEFAULT_CPD_KP, kd: ArrayLike = DEFAULT_CPD_KD) -> None:
        self.kp = vector("kp", kp, nonnegative=True)
        self.kd = vector("kd", kd, nonnegative=True)

    def torque(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64],
               ref: Reference, model: NominalModel,
               out: NDArray[np.float64]) -> NDArray[np.float64]:
        e, de, j, _ = pose_and_twist_errors(q, qd, ref, model)
        out[:] = j.T @ (self.kp * e + self.kd * de) + model.gravity(q)
        return out

    def params(self) -> dict[str, Any]:
        return {"kp": self.kp.tolist(), "kd": self.kd.tolist()}
