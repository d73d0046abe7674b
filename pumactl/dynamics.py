"""An independent numpy reference for the PUMA 560 (AKB) kinematics and inverse dynamics.

Nothing here imports MuJoCo: this module is the yardstick the MuJoCo model is checked
against, and is itself checked against Corke's Robotics Toolbox (``tests/data``). Every
number comes from :mod:`pumactl.params`.

Conventions:
    * **Kinematics**: Craig *modified* D-H,
      ``^{i-1}T_i = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(q_i + theta_i) Tz(d_i)``; base = tool =
      identity. ``link_frames(q)[i]`` is ``^0T_{i+1}`` and ``fkine(q)`` is ``^0T_6``.
    * **Gravity**: magnitude ``gravity`` [m/s²] (default 9.81) pointing along **−z** of the
      base frame. As in Craig's recursion it enters as a base acceleration
      ``vd_0 = (0, 0, +gravity)`` (RTB-MATLAB ``robot.gravity = [0 0 9.81]``; RTB-python
      ``gravity=[0, 0, -9.81]``; MuJoCo ``<option gravity="0 0 -9.81"/>`` — all the same
      physics).
    * **Torques** are the joint torques [N·m] *required* to produce the motion (inverse
      dynamics), link side, so ``tau = M(q)·qdd + C(q, qd)·qd + g(q) + tau_friction``.
    * **Motor-side vs link-side**: ``Jm``, ``B`` and ``Tc`` in :mod:`pumactl.params` are motor
      side. They are reflected through the gear ratio ``G`` (motor/link): rotor inertia
      ``G²·Jm`` (diagonal only — no rotor gyroscopic or coupling terms, as the toolbox),
      viscous ``G²·B``, Coulomb ``|G|·Tc``. The sign of ``G`` is only the motor direction.
    * **Coulomb friction** has two forms: ``"asymmetric"`` (the toolbox: ``|G|·Tc⁺`` for
      ``qd > 0``, ``|G|·Tc⁻`` for ``qd < 0``, 0 for ``qd == 0``) and ``"symmetric"`` (what the
      MuJoCo model's ``frictionloss`` does: ``|G|·(Tc⁺ − Tc⁻)/2·sign(qd)``).
    * **Payload** (:class:`Payload`, a point mass in the link-6 frame): ``"combine"`` adds it
      to link 6 (combined mass, centre of mass and parallel-axis inertia about the new centre
      of mass — what welding a body to link 6 does in MuJoCo); ``"overwrite"`` mimics the
      MATLAB toolbox's ``payload()``, which replaces link 6's mass and centre of mass and keeps
      its inertia.
    * **Shapes**: a single state is a shape (6,) array; a batch is (n, 6). Results keep the
      leading batch dimension when any input had one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl import params
from pumactl._validate import finite_float, short_repr
from pumactl.trajectory import jtraj

__all__ = [
    "COULOMB_MODES",
    "PAYLOAD_MODES",
    "DisturbanceComputation",
    "Payload",
    "coriolis_gravity",
    "fkine",
    "gravity_torque",
    "inertial_parameters",
    "link_frames",
    "mass_matrix",
    "paper_disturbance",
    "paper_disturbance_computation",
    "rne",
]

NJ = 6
PAYLOAD_MODES: tuple[str, ...] = ("combine", "overwrite")
"""Valid ``payload_mode`` names."""
COULOMB_MODES: tuple[str, ...] = ("asymmetric", "symmetric")
"""Valid ``coulomb`` names."""

PayloadMode = Literal["combine", "overwrite"]
CoulombMode = Literal["asymmetric", "symmetric"]


@dataclass(frozen=True, eq=False)
class Payload:
    """A point mass rigidly attached to link 6.

    Attributes:
        mass_kg: payload mass [kg], finite and ``≥ 0``.
        pos_m: payload position in the link-6 frame [m], finite, shape (3,).
    """

    mass_kg: float
    pos_m: NDArray[np.float64]

    def __post_init__(self) -> None:
        mass = finite_float("mass_kg", self.mass_kg, nonnegative=True)
        try:
            pos = np.array(self.pos_m, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"pos_m must be a sequence of 3 numbers, got {short_repr(self.pos_m)}"
            ) from None
        if pos.shape != (3,):
            raise ValueError(
                f"pos_m must have shape (3,), got shape {pos.shape}: {short_repr(self.pos_m)}"
            )
        if not np.all(np.isfinite(pos)):
            raise ValueError(f"pos_m must be finite, got {pos.tolist()}")
        pos.setflags(write=False)
        object.__setattr__(self, "mass_kg", mass)
        object.__setattr__(self, "pos_m", pos)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Payload):
            return NotImplemented
        return self.mass_kg == other.mass_kg and bool(np.array_equal(self.pos_m, other.pos_m))

    def __hash__(self) -> int:
        return hash((self.mass_kg, tuple(self.pos_m.tolist())))

    @classmethod
    def paper(cls) -> Payload:
        """The paper's payload, ``p560m.payload(6, [0, 0, 0.1])``: 6 kg at [0, 0, 0.1] m."""
        return cls(params.PAYLOAD_MASS_KG, params.PAYLOAD_POS_M.copy())


# --------------------------------------------------------------------------------------------
# argument checks


def _states(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """A finite float array of shape (6,) or (n, 6), or ``ValueError`` naming ``name``."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be an array of shape (6,) or (n, 6), got {short_repr(value)}"
        ) from None
    if not (arr.ndim in (1, 2) and arr.shape[-1] == NJ and arr.shape[0] > 0):
        raise ValueError(
            f"{name} must have shape (6,) or (n, 6), got shape {arr.shape}: {short_repr(value)}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {short_repr(arr.tolist())}")
    return arr


def _batch(**arrays: ArrayLike) -> tuple[list[NDArray[np.float64]], bool]:
    """Validate joint arrays and broadcast them to a common (n, 6); say whether batched."""
    checked = {k: _states(k, v) for k, v in arrays.items()}
    batched = any(a.ndim == 2 for a in checked.values())
    sizes = {a.shape[0] for a in checked.values() if a.ndim == 2}
    sizes.discard(1)
    if len(sizes) > 1:
        shapes = ", ".join(f"{k} {a.shape}" for k, a in checked.items())
        raise ValueError(f"batch sizes differ: {shapes}; expected equal n or (6,)")
    n = sizes.pop() if sizes else 1
    out = [np.broadcast_to(np.atleast_2d(a), (n, NJ)) for a in checked.values()]
    return out, batched


def _choice(name: str, value: str, valid: tuple[str, ...]) -> str:
    if value not in valid:
        raise ValueError(f"{name} must be one of {list(valid)}, got {value!r}")
    return value


def _gravity(value: float) -> float:
    return finite_float("gravity", value)


# --------------------------------------------------------------------------------------------
# kinematics


def _joint_transforms(q: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rotations ``^{i-1}R_i`` (n, 6, 3, 3) and origins ``^{i-1}P_i`` (n, 6, 3) for q (n, 6)."""
    alpha = params.ALPHA_PREV_RAD
    ca, sa = np.cos(alpha), np.sin(alpha)
    theta = q + params.THETA_OFFSET_RAD
    ct, st = np.cos(theta), np.sin(theta)
    n = q.shape[0]
    rot = np.empty((n, NJ, 3, 3))
    # Rx(alpha) Rz(theta)
    rot[..., 0, 0] = ct
    rot[..., 0, 1] = -st
    rot[..., 0, 2] = 0.0
    rot[..., 1, 0] = st * ca
    rot[..., 1, 1] = ct * ca
    rot[..., 1, 2] = -sa
    rot[..., 2, 0] = st * sa
    rot[..., 2, 1] = ct * sa
    rot[..., 2, 2] = ca
    # Rx(alpha) ([a, 0, 0] + Rz(theta) [0, 0, d])
    pos = np.empty((n, NJ, 3))
    pos[..., 0] = params.A_PREV_M
    pos[..., 1] = -sa * params.D_M
    pos[..., 2] = ca * params.D_M
    return rot, pos


def link_frames(q: ArrayLike) -> NDArray[np.float64]:
    """Poses of the six link frames in the base frame (Craig modified D-H).

    Args:
        q: joint angles [rad], shape (6,) or (n, 6).

    Returns:
        ``^0T_i`` for i = 1..6 as homogeneous transforms [m]: shape (6, 4, 4), or
        (n, 6, 4, 4) for a batch.
    """
    qa = _states("q", q)
    batched = qa.ndim == 2
    q2 = np.atleast_2d(qa)
    rot, pos = _joint_transforms(q2)
    n = q2.shape[0]
    out = np.zeros((n, NJ, 4, 4))
    out[..., 3, 3] = 1.0
    r_acc = np.broadcast_to(np.eye(3), (n, 3, 3))
    p_acc = np.zeros((n, 3))
    for i in range(NJ):
        p_acc = p_acc + np.einsum("nij,nj->ni", r_acc, pos[:, i])
        r_acc = r_acc @ rot[:, i]
        out[:, i, :3, :3] = r_acc
        out[:, i, :3, 3] = p_acc
    return out if batched else out[0]


def fkine(q: ArrayLike) -> NDArray[np.float64]:
    """End-effector pose ``^0T_6`` (base = tool = identity).

    Args:
        q: joint angles [rad], shape (6,) or (n, 6).

    Returns:
        Homogeneous transform [m], shape (4, 4), or (n, 4, 4) for a batch.
    """
    return link_frames(q)[..., NJ - 1, :, :]


# --------------------------------------------------------------------------------------------
# inverse dynamics


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross product over the last axis (broadcasting); much cheaper than ``np.cross``."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def inertial_parameters(
    payload: Payload | None = None, payload_mode: PayloadMode = "combine"
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The link inertial parameters the recursion uses, with an optional payload folded in.

    Args:
        payload: optional point mass on link 6.
        payload_mode: ``"combine"`` (link 6 becomes the combined body: total mass, combined
            centre of mass, inertia about it by the parallel-axis theorem) or ``"overwrite"``
            (MATLAB toolbox ``payload()``: m6 := payload mass, r6 := payload position, I6 kept).

    Returns:
        ``(mass_kg (6,), com_m (6, 3), inertia_kgm2 (6, 3, 3))``: fresh arrays; centres of
        mass in link frame i, inertia about the centre of mass with axes parallel to frame i.
    """
    _choice("payload_mode", payload_mode, PAYLOAD_MODES)
    if payload is not None and not isinstance(payload, Payload):
        raise ValueError(f"payload must be a Payload or None, got {short_repr(payload)}")
    mass = params.MASS_KG.astype(np.float64).copy()
    com = params.COM_M.astype(np.float64).copy()
    inertia = np.array([np.diag(d) for d in params.INERTIA_DIAG_KGM2], dtype=np.float64)
    if payload is None:
        return mass, com, inertia
    k = NJ - 1
    if payload_mode == "overwrite":
        mass[k] = payload.mass_kg
        com[k] = payload.pos_m
        return mass, com, inertia
    m6, r6, i6 = float(mass[k]), com[k].copy(), inertia[k].copy()
    mp, rp = payload.mass_kg, payload.pos_m
    m_tot = m6 + mp
    if m_tot <= 0.0:  # pragma: no cover - link 6 has positive mass in the table
        return mass, com, inertia
    c = (m6 * r6 + mp * rp) / m_tot

    def shift(m: float, d: NDArray[np.float64]) -> NDArray[np.float64]:
        return m * (float(d @ d) * np.eye(3) - np.outer(d, d))

    mass[k] = m_tot
    com[k] = c
    inertia[k] = i6 + shift(m6, r6 - c) + shift(mp, rp - c)
    return mass, com, inertia


def _rne_rigid(
    q: NDArray[np.float64],
    qd: NDArray[np.float64],
    qdd: NDArray[np.float64],
    mass: NDArray[np.float64],
    com: NDArray[np.float64],
    inertia: NDArray[np.float64],
    gravity: float,
) -> NDArray[np.float64]:
    """Craig's outward/inward Newton–Euler recursion for the rigid chain, batch (n, 6)."""
    n = q.shape[0]
    rot, pos = _joint_transforms(q)
    z = np.array([0.0, 0.0, 1.0])

    w = np.zeros((n, 3))
    wd = np.zeros((n, 3))
    vd = np.zeros((n, 3))
    vd[:, 2] = gravity  # base acceleration = −(gravity vector (0, 0, −g))
    forces = np.empty((n, NJ, 3))
    torques = np.empty((n, NJ, 3))
    for i in range(NJ):
        r_t = np.swapaxes(rot[:, i], 1, 2)  # ^iR_{i-1}
        p = pos[:, i]
        # linear acceleration of frame i's origin, from the previous link's motion
        vd_prev = vd + _cross(wd, p) + _cross(w, _cross(w, p))
        w_prev_i = np.einsum("nij,nj->ni", r_t, w)
        wd_prev_i = np.einsum("nij,nj->ni", r_t, wd)
        vd = np.einsum("nij,nj->ni", r_t, vd_prev)
        w = w_prev_i + qd[:, i, None] * z
        wd = wd_prev_i + _cross(w_prev_i, qd[:, i, None] * z) + qdd[:, i, None] * z
        rc = com[i]
        vc = _cross(wd, rc) + _cross(w, _cross(w, rc)) + vd
        forces[:, i] = mass[i] * vc
        iw = w @ inertia[i].T
        torques[:, i] = wd @ inertia[i].T + _cross(w, iw)

    tau = np.empty((n, NJ))
    f = np.zeros((n, 3))
    nn = np.zeros((n, 3))
    for i in range(NJ - 1, -1, -1):
        if i + 1 < NJ:
            rf = np.einsum("nij,nj->ni", rot[:, i + 1], f)  # ^iR_{i+1} f_{i+1}
            rn = np.einsum("nij,nj->ni", rot[:, i + 1], nn)
            p_next = pos[:, i + 1]
        else:
            rf = np.zeros((n, 3))
            rn = np.zeros((n, 3))
            p_next = np.zeros((n, 3))
        f_i = rf + forces[:, i]
        nn = torques[:, i] + rn + _cross(com[i], forces[:, i]) + _cross(p_next, rf)
        f = f_i
        tau[:, i] = nn[:, 2]
    return tau


def _friction(qd: NDArray[np.float64], coulomb: str) -> NDArray[np.float64]:
    """Link-side friction torque ``G²·B·qd + Coulomb(qd)`` [N·m] for qd (n, 6)."""
    viscous = params.viscous_nms_per_rad() * qd
    if coulomb == "asymmetric":
        pos, neg = params.coulomb_link_nm()
        tc = np.where(qd > 0.0, pos, np.where(qd < 0.0, neg, 0.0))
    else:
        tc = params.coulomb_symmetric_nm() * np.sign(qd)
    return viscous + tc


def rne(
    q: ArrayLike,
    qd: ArrayLike,
    qdd: ArrayLike,
    *,
    motor_inertia: bool = True,
    friction: bool = False,
    coulomb: CoulombMode = "asymmetric",
    payload: Payload | None = None,
    payload_mode: PayloadMode = "combine",
    gravity: float = params.GRAVITY_MPS2,
) -> NDArray[np.float64]:
    """Inverse dynamics by recursive Newton–Euler (Craig, modified D-H).

    ``tau = rigid(q, qd, qdd) [+ G²·Jm·qdd] [+ G²·B·qd + Coulomb(qd)]``.

    Args:
        q: joint angles [rad], shape (6,) or (n, 6).
        qd: joint velocities [rad/s], shape (6,) or (n, 6).
        qdd: joint accelerations [rad/s²], shape (6,) or (n, 6).
        motor_inertia: add the reflected rotor inertia ``G²·Jm·qdd`` (diagonal only). With
            ``True`` and no friction this is the toolbox robot ``p560m`` as defined.
        friction: add link-side viscous ``G²·B·qd`` and Coulomb friction (borrowed from
            ``mdl_puma560``; see :mod:`pumactl.params`).
        coulomb: ``"asymmetric"`` (toolbox: ``|G|·Tc⁺`` if qd > 0, ``|G|·Tc⁻`` if qd < 0,
            0 if qd == 0) or ``"symmetric"`` (MuJoCo ``frictionloss``:
            ``|G|·(Tc⁺ − Tc⁻)/2·sign(qd)``). Only used when ``friction`` is true.
        payload: optional point mass on link 6 (e.g. ``Payload.paper()``).
        payload_mode: ``"combine"`` (add to link 6, parallel-axis inertia — MuJoCo weld) or
            ``"overwrite"`` (MATLAB toolbox ``payload()``: replace m6 and r6, keep I6).
        gravity: gravity magnitude [m/s²] along −z of the base; 0 switches gravity off (a
            negative value would point it along +z).

    Returns:
        Joint torques [N·m], shape (6,), or (n, 6) if any input is a batch.

    Raises:
        ValueError: naming the argument, for malformed states or unknown mode names.
    """
    (q2, qd2, qdd2), batched = _batch(q=q, qd=qd, qdd=qdd)
    _choice("coulomb", coulomb, COULOMB_MODES)
    g = _gravity(gravity)
    mass, com, inertia = inertial_parameters(payload, payload_mode)
    tau = _rne_rigid(q2, qd2, qdd2, mass, com, inertia, g)
    if motor_inertia:
        tau += params.armature_kgm2() * qdd2
    if friction:
        tau += _friction(qd2, coulomb)
    return tau if batched else tau[0]


def gravity_torque(
    q: ArrayLike,
    *,
    payload: Payload | None = None,
    payload_mode: PayloadMode = "combine",
    gravity: float = params.GRAVITY_MPS2,
) -> NDArray[np.float64]:
    """Gravity load ``g(q) = rne(q, 0, 0)`` [N·m] (gravity along −z of the base).

    Args:
        q: joint angles [rad], shape (6,) or (n, 6).
        payload: optional point mass on link 6.
        payload_mode: ``"combine"`` or ``"overwrite"`` (see :func:`rne`).
        gravity: gravity magnitude [m/s²].

    Returns:
        Joint torques [N·m] holding the arm still, shape (6,) or (n, 6).
    """
    qa = _states("q", q)
    zeros = np.zeros_like(qa)
    return rne(qa, zeros, zeros, motor_inertia=False, payload=payload,
               payload_mode=payload_mode, gravity=gravity)


def coriolis_gravity(
    q: ArrayLike,
    qd: ArrayLike,
    *,
    friction: bool = False,
    coulomb: CoulombMode = "asymmetric",
    payload: Payload | None = None,
    payload_mode: PayloadMode = "combine",
    gravity: float = params.GRAVITY_MPS2,
) -> NDArray[np.float64]:
    """Velocity and gravity terms ``N(q, qd) = C(q, qd)·qd + g(q) [+ friction]`` [N·m].

    This is ``rne(q, qd, 0)``, so ``rne(q, qd, qdd) = mass_matrix(q) @ qdd + N(q, qd)``.

    Args:
        q: joint angles [rad], shape (6,) or (n, 6).
        qd: joint velocities [rad/s], shape (6,) or (n, 6).
        friction: include link-side viscous and Coulomb friction (see :func:`rne`).
        coulomb: ``"asymmetric"`` or ``"symmetric"`` (see :func:`rne`).
        payload: optional point mass on link 6.
        payload_mode: ``"combine"`` or ``"overwrite"``.
        gravity: gravity magnitude [m/s²] along −z of the base.

    Returns:
        Joint torques [N·m], shape (6,) or (n, 6).
    """
    (q2, qd2), batched = _batch(q=q, qd=qd)
    zeros = np.zeros_like(q2)
    tau = rne(q2, qd2, zeros, motor_inertia=False, friction=friction, coulomb=coulomb,
              payload=payload, payload_mode=payload_mode, gravity=gravity)
    return tau if batched else tau[0]


def mass_matrix(
    q: ArrayLike,
    *,
    motor_inertia: bool = True,
    payload: Payload | None = None,
    payload_mode: PayloadMode = "combine",
) -> NDArray[np.float64]:
    """Joint-space inertia matrix ``M(q)`` [kg·m²], column j = ``rne(q, 0, e_j)`` at g = 0.

    Args:
        q: joint angles [rad], shape (6,) or (n, 6).
        motor_inertia: add the reflected rotor inertia ``diag(G²·Jm)`` (MuJoCo armature).
        payload: optional point mass on link 6.
        payload_mode: ``"combine"`` or ``"overwrite"`` (see :func:`rne`).

    Returns:
        Symmetric positive-definite matrix, shape (6, 6), or (n, 6, 6) for a batch.
    """
    qa = _states("q", q)
    batched = qa.ndim == 2
    q2 = np.atleast_2d(qa)
    n = q2.shape[0]
    q_rep = np.repeat(q2, NJ, axis=0)  # (n*6, 6): each state once per column
    qdd = np.tile(np.eye(NJ), (n, 1))
    cols = rne(q_rep, np.zeros_like(q_rep), qdd, motor_inertia=motor_inertia,
               payload=payload, payload_mode=payload_mode, gravity=0.0)
    m = np.swapaxes(cols.reshape(n, NJ, NJ), 1, 2)  # rows of cols are columns of M
    return m if batched else m[0]


# --------------------------------------------------------------------------------------------
# the paper's disturbance vector


@dataclass(frozen=True, eq=False)
class DisturbanceComputation:
    """How the paper's constant disturbance ``tau_d`` is obtained, step by step.

    Attributes:
        fraction: the fraction of the peak torque taken (the paper: 0.1).
        q, qd, qdd: the ``jtraj`` samples, shape (n, 6) (normalised time for integer n).
        tau_nm: ``rne`` torques at every sample [N·m], shape (n, 6).
        peak_index: for each joint, the sample index of the largest-magnitude torque, (6,).
        peak_nm: the signed torque of largest magnitude per joint [N·m], shape (6,).
        disturbance_nm: ``fraction · peak_nm`` [N·m], shape (6,).
    """

    fraction: float
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    tau_nm: NDArray[np.float64]
    peak_index: NDArray[np.int64]
    peak_nm: NDArray[np.float64]
    disturbance_nm: NDArray[np.float64]


def paper_disturbance_computation(
    fraction: float = 0.1,
    n: int = 11,
    *,
    q0: ArrayLike = params.Q_ZERO_RAD,
    qf: ArrayLike = params.Q_GOAL_PAPER_RAD,
    motor_inertia: bool = True,
    friction: bool = False,
    payload: Payload | None = None,
    payload_mode: PayloadMode = "combine",
) -> DisturbanceComputation:
    """Recompute the paper's disturbance vector, keeping every intermediate.

    ``[q, qd, qdd] = jtraj(q0, qf, n)`` over normalised time (``tscal = 1``), then
    ``tau = rne(q, qd, qdd)`` with ``p560m`` as defined (motor inertia, no friction, no
    payload by default); for each joint the signed torque of largest magnitude over the
    samples, times ``fraction``.

    Args:
        fraction: fraction of the peak torque, finite and ``≥ 0`` (the paper: 0.1).
        n: number of ``jtraj`` samples, integer ``≥ 2`` (the paper: 11).
        q0: start configuration [rad] (the paper: zeros).
        qf: goal configuration [rad] (the paper's Fig. 14 values, ``Q_GOAL_PAPER_RAD``).
        motor_inertia, friction, payload, payload_mode: passed to :func:`rne`.

    Returns:
        A :class:`DisturbanceComputation`.
    """
    frac = finite_float("fraction", fraction, nonnegative=True)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ValueError(f"n must be an integer >= 2, got {short_repr(n)}")
    q, qd, qdd = jtraj(q0, qf, int(n))
    tau = rne(q, qd, qdd, motor_inertia=motor_inertia, friction=friction, payload=payload,
              payload_mode=payload_mode)
    idx = np.argmax(np.abs(tau), axis=0)
    peak = tau[idx, np.arange(NJ)]
    return DisturbanceComputation(frac, q, qd, qdd, tau, idx, peak, frac * peak)


def paper_disturbance(
    fraction: float = 0.1,
    n: int = 11,
    *,
    q0: ArrayLike = params.Q_ZERO_RAD,
    qf: ArrayLike = params.Q_GOAL_PAPER_RAD,
    motor_inertia: bool = True,
    friction: bool = False,
    payload: Payload | None = None,
    payload_mode: PayloadMode = "combine",
) -> NDArray[np.float64]:
    """The paper's constant joint disturbance ``tau_d`` [N·m], shape (6,).

    Shorthand for ``paper_disturbance_computation(...).disturbance_nm`` (same arguments).
    With the defaults it reproduces ``params.PAPER_DISTURBANCE_NM`` to within the paper's
    rounding (≤ 0.01 N·m per joint).
    """
    return paper_disturbance_computation(
        fraction, n, q0=q0, qf=qf, motor_inertia=motor_inertia, friction=friction,
        payload=payload, payload_mode=payload_mode,
    ).disturbance_nm
