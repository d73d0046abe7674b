"""Rigid-body dynamics linear in the inertial parameters, on Pinocchio, from a MuJoCo model.

For the adaptive law (:mod:`pumactl.controllers.adaptive`): the arm's dynamics are linear in
its 60 inertial parameters ``θ`` (10 per link),

    M(q)·q̈_r + C(q, q̇)·q̇_r + g(q) = Y(q, q̇, q̇_r, q̈_r)·θ,

with ``C`` the Christoffel-consistent Coriolis matrix (the one for which ``Ṁ − 2C`` is
skew-symmetric, which the Slotine–Li stability proof needs). :class:`RigidBodyRegressor`
builds a Pinocchio model (``pin`` on PyPI, imported as ``pinocchio``) of a MuJoCo
``MjModel`` and evaluates ``Y``, ``C`` and ``θ``.

Conventions:

* ``θ`` stacks, link 1 to link 6, Pinocchio's ``Inertia.toDynamicParameters()``:
  ``[m, m·c_x, m·c_y, m·c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` [kg, kg·m, kg·m²], with
  ``c`` the centre of mass and ``I`` the inertia *about the joint frame's origin*, both in the
  joint frame — the frame of the link's MuJoCo body (its hinge is at the body origin). Any
  body welded to a link (no joint of its own, e.g. a payload) is folded into that link.
* ``Y`` is (6, 60) and *excludes* the reflected motor inertia (MuJoCo's armature, known,
  not adapted): the torque is ``Y·θ + armature ⊙ q̈_r``. Joint damping and friction loss are
  not rigid-body terms and are not in ``Y`` either.
* ``Y(q, q̇, q̇_r, q̈_r)`` is Pinocchio's ``computeJointTorqueRegressor`` (the regressor of
  ``M(q)·a + C(q, v)·v + g(q)``) combined by polarisation: the velocity term ``C(q, v)·v``
  is a quadratic form in ``v`` whose symmetric bilinear form is the Christoffel
  ``C(q, v)·w`` (Christoffel symbols are symmetric in their two velocity indices), so

      Y(q, v, w, a) = Y_rnea(q, 0, a) + ¼·[Y_rnea(q, v + w, 0) − Y_rnea(q, v − w, 0)]

  (gravity cancels in the difference): three regressor calls, exact up to round-off.
  For many states at once (:meth:`RigidBodyRegressor.slotine_li_many`, the batched adaptive
  laws) the same ``Y`` in two calls: ``Y_rnea`` is ``Y_a(a) + Q(v) + Y_g(g)``, linear in the
  acceleration and in the gravity ``g``, quadratic in the velocity, so on two copies of the
  model with gravity ``±2g``

      Y(q, v, w, a) = ¼·[Y_rnea^{2g}(q, v + w, 2a) − Y_rnea^{−2g}(q, v − w, −2a)]

  (the acceleration and gravity terms add up, the quadratic ones polarise; the factors 2 and
  ¼ are exact in binary floating point). Equal to the three-call form to ~1e-15 relative
  (tested).
  Checked in ``tests/test_regressor.py``: ``Y(q, q̇, q̇, q̈)·θ + armature·q̈ = mj_inverse`` and
  ``C`` equal to Pinocchio's ``computeCoriolisMatrix``, both to 1e-9, ``Ṁ − 2C`` skew to
  1e-9.

Pinocchio is imported when a :class:`RigidBodyRegressor` is built (it costs ~0.2 s), never
at ``import pumactl``.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["N_LINK_PARAMS", "PARAM_NAMES", "RigidBodyRegressor", "point_mass_params"]

N_LINK_PARAMS: int = 10
"""Inertial parameters per link."""

PARAM_NAMES: tuple[str, ...] = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz",
                                "Izz")
"""Names of one link's parameters, in ``θ``'s order (units kg, kg·m ×3, kg·m² ×6)."""


def point_mass_params(mass_kg: float, pos_m: ArrayLike) -> NDArray[np.float64]:
    """The 10 parameters of a point mass at ``pos_m`` [m] of a link frame (about its origin).

    ``[m, m·p, m·(|p|²·1 − p·pᵀ)]`` in :data:`PARAM_NAMES` order, e.g. the paper's 6 kg at
    ``[0, 0, 0.1]`` adds ``[6, 0, 0, 0.6, 0.06, 0, 0.06, 0, 0, 0]`` to link 6.
    """
    p = np.asarray(pos_m, dtype=np.float64)
    inertia = mass_kg * (float(p @ p) * np.eye(3) - np.outer(p, p))
    return np.array([mass_kg, *(mass_kg * p), inertia[0, 0], inertia[0, 1], inertia[1, 1],
                     inertia[0, 2], inertia[1, 2], inertia[2, 2]])


class RigidBodyRegressor:
    """``Y``, ``C``, ``M`` and ``θ`` of a MuJoCo serial arm of hinge joints, on Pinocchio.

    The Pinocchio model is built from ``mjmodel``'s own numbers (body placements at
    ``qpos = 0``, hinge axes, ``body_mass``/``body_ipos``/``body_iquat``/``body_inertia``,
    gravity), so it is the model the controller holds — the nominal model, with any mass
    error of a sweep — not a file read again.

    Args:
        mjmodel: a model whose ``nv`` degrees of freedom are hinge joints at their bodies'
            origins, each body's parent being the previous joint's body or a body welded to
            it (the PUMA 560; a welded payload is folded into link 6).

    Raises:
        ValueError: a model that is not such a chain (names the joint).
    """

    def __init__(self, mjmodel: mujoco.MjModel) -> None:
        import pinocchio as pin

        if not isinstance(mjmodel, mujoco.MjModel):
            raise ValueError(f"mjmodel must be a mujoco.MjModel, got {type(mjmodel).__name__}")
        self._pin = pin
        self.source = mjmodel
        """The ``MjModel`` this regressor was built from (read, never written)."""
        self.model, self.armature = _pinocchio_model(mjmodel)
        """The ``pinocchio.Model`` and the reflected motor inertia (armature) [kg·m²], (nv,)."""
        self.data = self.model.createData()
        self.nv: int = int(self.model.nv)
        self.theta: NDArray[np.float64] = np.concatenate(
            [self.model.inertias[j].toDynamicParameters() for j in range(1, self.nv + 1)])
        """The model's inertial parameters ``θ`` (``10·nv``,), see the module notes."""
        self._upper = np.triu_indices(self.nv, 1)
        self._zero = np.zeros(self.nv)
        self._vp = np.zeros(self.nv)
        self._vm = np.zeros(self.nv)
        self._twice: Any = None  # the models with gravity ±2g of slotine_li_many

    def rnea_regressor(self, q: ArrayLike, v: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        """``Y_rnea`` (nv, 10·nv): ``Y_rnea·θ = M(q)·a + C(q, v)·v + g(q)`` (no armature)."""
        return self._pin.computeJointTorqueRegressor(
            self.model, self.data, np.asarray(q, dtype=np.float64),
            np.asarray(v, dtype=np.float64), np.asarray(a, dtype=np.float64)).copy()

    def slotine_li(self, q: ArrayLike, qd: ArrayLike, qr_d: ArrayLike, qr_dd: ArrayLike,
                   ) -> NDArray[np.float64]:
        """``Y(q, q̇, q̇_r, q̈_r)`` (nv, 10·nv): ``Y·θ = M(q)·q̈_r + C(q, q̇)·q̇_r + g(q)`` with
        the Christoffel ``C`` (by polarisation, see the module notes; no armature).

        Args:
            q [rad], qd [rad/s]: the measured state; qr_d [rad/s], qr_dd [rad/s²]: the
            reference velocity and acceleration of the adaptive law.
        """
        pin, model, data = self._pin, self.model, self.data
        q = np.asarray(q, dtype=np.float64)
        qd = np.asarray(qd, dtype=np.float64)
        w = np.asarray(qr_d, dtype=np.float64)
        np.add(qd, w, out=self._vp)
        np.subtract(qd, w, out=self._vm)
        y = pin.computeJointTorqueRegressor(model, data, q, self._zero,
                                            np.asarray(qr_dd, dtype=np.float64)).copy()
        plus = pin.computeJointTorqueRegressor(model, data, q, self._vp, self._zero).copy()
        minus = pin.computeJointTorqueRegressor(model, data, q, self._vm, self._zero)
        plus -= minus
        plus *= 0.25
        y += plus
        return y

    def slotine_li_many(self, q: NDArray[np.float64], qd: NDArray[np.float64],
                        qr_d: NDArray[np.float64], qr_dd: NDArray[np.float64],
                        out: NDArray[np.float64]) -> None:
        """:meth:`slotine_li` of ``m`` states (each argument (m, nv)) into ``out``
        (m, nv, 10·nv): two regressor calls per state, on copies of the model with gravity
        ``±2g`` (see the module notes), the combinations done once for all states."""
        pin = self._pin
        if self._twice is None:
            g = np.asarray(self.model.gravity.linear, dtype=np.float64)
            models = []
            for sign in (2.0, -2.0):
                m = pin.Model(self.model)
                m.gravity = pin.Motion(sign * g, np.zeros(3))
                models.append((m, m.createData()))
            self._twice = tuple(models)
        (mp, dp), (mm, dm) = self._twice
        vp, vm = qd + qr_d, qd - qr_d
        ap = 2.0 * qr_dd
        am = -ap
        regressor, subtract = pin.computeJointTorqueRegressor, np.subtract
        # the rows by zip (no per-state indexing) and the difference written straight into
        # out: the loop's Python cost, not Pinocchio's, is ~15 % of the call
        for row, qi, vpi, api, vmi, ami in zip(out, q, vp, ap, vm, am, strict=True):
            subtract(regressor(mp, dp, qi, vpi, api), regressor(mm, dm, qi, vmi, ami), out=row)
        out *= 0.25

    def rigid_bias(self, q: ArrayLike, qd: ArrayLike) -> NDArray[np.float64]:
        """``C(q, q̇)·q̇ + g(q)`` [N·m] (nv,) of the model's own ``θ`` (``nonLinearEffects``)."""
        return self._pin.nonLinearEffects(
            self.model, self.data, np.asarray(q, dtype=np.float64),
            np.asarray(qd, dtype=np.float64)).copy()

    def gravity(self, q: ArrayLike) -> NDArray[np.float64]:
        """``g(q)`` [N·m] (nv,) of the model's own ``θ`` (``computeGeneralizedGravity``)."""
        return self._pin.computeGeneralizedGravity(
            self.model, self.data, np.asarray(q, dtype=np.float64)).copy()

    def coriolis(self, q: ArrayLike, qd: ArrayLike) -> NDArray[np.float64]:
        """Pinocchio's Christoffel-consistent ``C(q, q̇)`` (nv, nv) [kg·m²/s]
        (``computeCoriolisMatrix``)."""
        return self._pin.computeCoriolisMatrix(
            self.model, self.data, np.asarray(q, dtype=np.float64),
            np.asarray(qd, dtype=np.float64)).copy()

    def mass_matrix(self, q: ArrayLike) -> NDArray[np.float64]:
        """``M(q)`` (nv, nv) [kg·m²] with the armature (``crba``, symmetrised: Pinocchio fills
        the upper triangle only)."""
        m = self._pin.crba(self.model, self.data, np.asarray(q, dtype=np.float64)).copy()
        upper = self._upper
        m[upper[1], upper[0]] = m[upper]
        return m

    def link_params(self, theta: ArrayLike, link: int) -> dict[str, float]:
        """Link ``link``'s (1-based) 10 parameters of ``theta`` by :data:`PARAM_NAMES`."""
        th = np.asarray(theta, dtype=np.float64)
        block = th[N_LINK_PARAMS * (link - 1):N_LINK_PARAMS * link]
        return dict(zip(PARAM_NAMES, (float(x) for x in block), strict=True))


def _pinocchio_model(m: mujoco.MjModel) -> tuple[Any, NDArray[np.float64]]:
    """A ``pinocchio.Model`` of ``m`` (see :class:`RigidBodyRegressor`) and its armature."""
    import pinocchio as pin

    d = mujoco.MjData(m)
    d.qpos[:] = 0.0
    mujoco.mj_kinematics(m, d)
    joint_of_body = -np.ones(m.nbody, dtype=int)  # the pinocchio joint a body moves with
    pmodel = pin.Model()
    pmodel.gravity = pin.Motion(np.asarray(m.opt.gravity, dtype=np.float64), np.zeros(3))
    frames = {0: pin.SE3.Identity()}  # pinocchio joint id -> its world pose at q = 0

    def pose(body: int) -> Any:
        return pin.SE3(d.xmat[body].reshape(3, 3).copy(), d.xpos[body].copy())

    joint_of_body[0] = 0
    for j in range(m.njnt):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint {j}"
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError(f"joint {name!r} is not a hinge: the regressor handles serial "
                             f"arms of hinge joints")
        if np.any(m.jnt_pos[j] != 0.0):
            raise ValueError(f"joint {name!r} is not at its body's origin "
                             f"(jnt_pos={m.jnt_pos[j].tolist()})")
        body = int(m.jnt_bodyid[j])
        if int(m.body_jntnum[body]) != 1:
            raise ValueError(f"body of joint {name!r} has {m.body_jntnum[body]} joints, "
                             f"expected 1")
        parent = _jointed_ancestor(m, joint_of_body, int(m.body_parentid[body]))
        if parent != j:  # pinocchio joint ids are 1-based: the previous joint is id j
            raise ValueError(f"joint {name!r} does not follow the previous joint in a chain")
        placement = frames[parent].actInv(pose(body))
        axis = np.asarray(m.jnt_axis[j], dtype=np.float64)
        jid = pmodel.addJoint(parent, pin.JointModelRevoluteUnaligned(axis), placement, name)
        frames[jid] = pose(body)
        joint_of_body[body] = jid
    # inertias: each body into the joint it moves with (welded bodies included)
    inertias = [pin.Inertia.Zero() for _ in range(pmodel.njoints)]
    for b in range(1, m.nbody):
        jid = _jointed_ancestor(m, joint_of_body, b)
        joint_of_body[b] = jid
        if jid == 0 or m.body_mass[b] == 0.0:
            continue
        rot_i = np.empty(9)
        mujoco.mju_quat2Mat(rot_i, m.body_iquat[b])
        rot_i = rot_i.reshape(3, 3)
        inertia_com = rot_i @ np.diag(m.body_inertia[b]) @ rot_i.T
        local = pin.Inertia(float(m.body_mass[b]), np.asarray(m.body_ipos[b], dtype=float),
                            inertia_com)
        inertias[jid] = inertias[jid] + frames[jid].actInv(pose(b)).act(local)
    for jid in range(1, pmodel.njoints):
        pmodel.appendBodyToJoint(jid, inertias[jid], pin.SE3.Identity())
    armature = np.asarray(m.dof_armature, dtype=np.float64).copy()
    pmodel.armature = armature
    return pmodel, armature


def _jointed_ancestor(m: mujoco.MjModel, joint_of_body: NDArray[np.int_], body: int) -> int:
    """The pinocchio joint id ``body`` moves with (0: the world)."""
    b = body
    while joint_of_body[b] < 0:
        b = int(m.body_parentid[b])
    return int(joint_of_body[b])


def regressor_for(mjmodel: mujoco.MjModel,
                  current: RigidBodyRegressor | None) -> RigidBodyRegressor:
    """``current`` if it was built from ``mjmodel``, else a new :class:`RigidBodyRegressor`
    of ``mjmodel`` (building one costs milliseconds: a law keeps it across runs on the same
    nominal model and rebuilds it for another)."""
    if current is not None and current.source is mjmodel:
        return current
    return RigidBodyRegressor(mjmodel)
