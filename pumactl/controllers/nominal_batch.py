"""The nominal models of many runs at one control step, for batched torque laws.

A torque law with a batched form (:meth:`~pumactl.controllers.torque.TorqueLaw.batched`) runs
once per control step for all the runs of a lockstep batch that share it. What its per-run
form asks its :class:`~pumactl.controllers.torque.NominalModel` at the measured state, the
batched form asks a :class:`NominalBatch`, for all ``n`` runs at once, as arrays with a
leading run axis:

* ``M(q)`` [kg·m²] (n, 6, 6) and ``bias(q, q̇)`` [N·m] (n, 6) — what computed torque already
  uses: the lockstep loop's nominal batch (``mujoco.batch``, ``forward`` to the velocity
  stage) or, where the nominal model has the plant's dynamics on ideal hardware, the plant's
  own step; ``inverse(q̈) = M·q̈ + bias`` (``mj_inverse`` of a nominal model without damping
  or friction loss, which is the only kind a batched law is given);
* ``gravity(q)``, the flange's pose, Jacobian ``J(q)`` and ``J̇(q, q̇)·q̇``, and
  ``C(q, q̇)ᵀ·q̇``: closed-form sums over the serial chain (:class:`SerialChain`) of the
  position-stage fields of the same MuJoCo data (joint axes and anchors, body centres of
  mass and frames, subtree centres of mass, the flange site) — exact expressions of the
  rigid-body quantities, equal to MuJoCo's and Pinocchio's up to round-off (tested ≤ 1e-9);
* ``C(q, q̇)·w`` for any ``w`` (the Christoffel ``C``): by polarisation of two bias
  evaluations, ``C(q, q̇)·w = ¼·[bias(q, q̇ + w) − bias(q, q̇ − w)]`` — the velocity part of
  the bias is the quadratic form ``C(q, v)·v``, whose symmetric bilinear form is ``C(q, v)·w``
  (Christoffel symbols are symmetric in their two velocity indices); gravity cancels in the
  difference. The two evaluations are one ``forward`` of a second batch of ``2·n``
  simulations (built on first use);
* where the optional compiled kernel is built (:data:`TASK_KERNEL`, ``_task_kernel.c``):
  the task-space laws' pose and twist errors with ``J`` (:meth:`NominalBatch.task_errors`)
  and the Slotine–Li regressor of every run (:meth:`NominalBatch.slotine_li`), from the
  same fields, one call each; ``J̇·q̇`` and ``C(q, q̇)ᵀ·q̇`` there too;
* :meth:`NominalBatch.view`: run ``i``'s own :class:`~pumactl.controllers.torque.NominalModel`
  (what the per-run law would get), for what has no batched form (e.g. terms of the
  reference, the same for every run of one nominal model).

Every quantity refers to the measured ``(q, q̇)`` of the current control step and is
computed at most once per step (cached until the loop's next :meth:`NominalBatch.begin`).
Conventions as in :mod:`pumactl.controllers.torque` (world frame, ``q`` [rad], ``q̇``
[rad/s], torques [N·m]).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from mujoco import batch as mjbatch
from numpy.typing import NDArray

from pumactl.controllers.torque import FLANGE_SITE, NominalModel

try:  # the optional compiled kernel of the task-space terms (setup.py; _task_kernel.c)
    from pumactl.controllers import _task_kernel as TASK_KERNEL
except ImportError:  # no C compiler at install: the NumPy forms (same numbers to round-off)
    TASK_KERNEL = None

__all__ = ["BATCH_FIELDS", "TASK_KERNEL", "NominalBatch", "SerialChain", "batchable_nominal"]

_STAGE_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)


BATCH_FIELDS = ("xaxis", "xanchor", "xmat", "subtree_com", "site_xpos", "site_xmat", "cinert",
                "cvel", "cdof", "cdof_dot")
"""The fields of MuJoCo data a :class:`NominalBatch` reads, all of the position and velocity
stages (joint axes and anchors, body rotation matrices, subtree centres of mass, the flange
site; com-based body inertias and velocities and the joints' ``cdof`` and ``cdof_dot``): the
lockstep loop binds them on the batches that hold its runs' nominal state."""


def batchable_nominal(model: mujoco.MjModel) -> bool:
    """Whether a batched law can run on ``model``: 6 hinge joints in a serial chain with a
    flange site, and neither damping nor friction loss (so ``mj_inverse`` is
    ``M·q̈ + qfrc_bias`` exactly)."""
    if model.nv != 6 or np.any(model.dof_damping) or np.any(model.dof_frictionloss):
        return False
    if np.any(model.jnt_frictionloss if hasattr(model, "jnt_frictionloss") else 0.0):
        return False  # pragma: no cover - older MuJoCo field names
    try:
        SerialChain(model)
    except ValueError:
        return False
    return True


class SerialChain:
    """The structure of a serial arm of hinge joints (the PUMA 560) and its rigid-body
    quantities in closed form over many states.

    Joint ``i`` (0-based) turns about the world axis ``a_i`` through the anchor ``p_i``; every
    body moves with the last joint on its path (a welded body with the link it is welded
    to). From the position-stage fields of ``n`` states:

    * gravity (the holding torque) ``g_i = −a_i · ((F_i − m_i·p_i) × g)``, with ``m_i`` and
      ``F_i`` the mass and first moment ``Σ m_b·c_b`` of the bodies distal to joint ``i``
      and ``g`` the gravity vector [m/s²]: ``F_i − m_i·p_i = m_i·(c_i − p_i)`` with ``c_i``
      MuJoCo's ``subtree_com`` of joint ``i``'s body (its subtree holds exactly those
      bodies);
    * the flange Jacobian ``J_i = [a_i × (p_s − p_i); a_i]`` and ``J̇·q̇``, the flange's
      acceleration at ``q̈ = 0``, from the flange link's spatial acceleration
      ``Σ_i Ṡ_i·q̇_i`` (MuJoCo's ``cdof_dot``, ``Ṡ_i = v_{λ(i)} ×ₘ S_i``) and velocity
      (:meth:`jacobian_dot_qd`);
    * ``C(q, q̇)ᵀ·q̇ = ∂T/∂q`` (``Ṁ = C + Cᵀ``; ``T = ½q̇ᵀMq̇ = ½Σ_b v_bᵀI_b v_b``, spatial
      velocities and inertias in one fixed frame): turning the bodies distal to joint ``i``
      about its axis ``S_i`` by ``δ`` moves their velocities by ``δ·S_i ×ₘ (v_b − v_{λ(i)})``
      and their inertias by ``δ·(S_i ×* I_b − I_b·S_i ×ₘ)``, so
      ``∂T/∂q_i = −Σ_b (I_b v_b)·(S_i ×ₘ v_{λ(i)}) = (v_{λ(i)} ×ₘ S_i)·H_i`` with ``H_i``
      the spatial momentum of those bodies and ``λ(i)`` the parent link — MuJoCo's
      ``cdof_dot_i · H_i`` in its com-based frame (``cinert``, ``cvel``, ``cdof_dot``; the
      motor inertia is constant and drops out).

    The structure comes from the first model; the masses and inertias of every model (one
    per state, of that structure) are stacked, so the states may be of different models
    (a mass error).

    Args:
        model: the model, or one per state (only read).

    Raises:
        ValueError: a model that is not such a chain (says why).
    """

    def __init__(self, model: mujoco.MjModel | Sequence[mujoco.MjModel]) -> None:
        models = [model] if isinstance(model, mujoco.MjModel) else list(model)
        model = models[0]
        nj = int(model.njnt)
        if nj != 6 or model.nv != 6 or np.any(model.jnt_type != mujoco.mjtJoint.mjJNT_HINGE):
            raise ValueError("a serial chain of 6 hinge joints is needed")
        link = -np.ones(model.nbody, dtype=int)  # the joint each body moves with
        for b in range(1, model.nbody):
            if int(model.body_jntnum[b]) > 1:
                raise ValueError(f"body {b} has {model.body_jntnum[b]} joints")
            link[b] = link[int(model.body_parentid[b])]
            if int(model.body_jntnum[b]) == 1:
                j = int(model.body_jntadr[b])
                if link[b] != j - 1:
                    raise ValueError(f"joint {j} does not follow joint {link[b]} in a chain")
                link[b] = j
        self.joint_bodies = np.asarray(model.jnt_bodyid, dtype=np.intp).copy()
        """The body of each joint (its link's frame)."""
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, FLANGE_SITE)
        self.site = int(site)
        """The flange site's id (-1: none; then no Jacobian)."""
        self.site_link = int(link[int(model.site_bodyid[site])]) if site >= 0 else -1
        self.site_body = int(model.site_bodyid[site]) if site >= 0 else -1
        """The flange site's body."""
        self.site_root = int(model.body_rootid[self.site_body]) if site >= 0 else -1
        """The root of that body's tree: the origin of its com-based quantities is this
        body's ``subtree_com``."""
        moving = np.flatnonzero(link >= 0)
        self.body_link = link.astype(np.float64)
        """The joint each body of the model moves with, ``-1`` for one that does not move
        (float64, for the compiled kernel's ``coriolis_t_qd``)."""
        self.bodies = moving
        """The ids of the bodies that move (with joint ``link[b]``)."""
        self.link = link[moving]
        # per state (n, nb): mass [kg] and principal inertia [kg·m²] of each moving body
        self.mass = np.stack([np.asarray(m.body_mass[moving], dtype=np.float64)
                              for m in models])
        self.inertia = np.stack([np.asarray(m.body_inertia[moving], dtype=np.float64)
                                 for m in models])
        # distal[i, b]: body b moves with joint i or a later one
        self.distal = (self.link[None, :] >= np.arange(6)[:, None]).astype(np.float64)
        self.distal_m = self.distal[None] * self.mass[:, None, :]          # (n, 6, nb)
        self.distal_mass = self.distal_m.sum(axis=2)                       # (n, 6)
        self.distal_t = np.ascontiguousarray(self.distal.T)                # (nb, 6)
        self.inertia_t = np.ascontiguousarray(np.moveaxis(self.inertia, 2, 0))   # (3, n, nb)
        gravity = {tuple(np.asarray(m.opt.gravity).tolist()) for m in models}
        if len(gravity) != 1:
            raise ValueError("the models differ in their gravity")
        self.gravity_vec = np.asarray(model.opt.gravity, dtype=np.float64).copy()
        self.joint_upto = (np.arange(6)[None, :] <= self.link[:, None]).astype(np.float64)
        self.site_upto = (np.arange(6) <= self.site_link).astype(np.float64)
        jb = self.joint_bodies
        self.joint_body_rows: slice | NDArray[np.intp] = (
            slice(int(jb[0]), int(jb[0]) + 6) if np.array_equal(jb, np.arange(jb[0], jb[0] + 6))
            else jb)
        """The joint bodies' rows of a per-body field (a slice where they are consecutive)."""
        # per state (n, 6): the mass [kg] of the subtree of each joint's body, times g_z
        # [m/s²] (the holding torque's factor, see gravity_subtree)
        self.subtree_mass = np.stack([np.asarray(m.body_subtreemass[jb], dtype=np.float64)
                                      for m in models])
        self.gz_subtree_mass = self.gravity_vec[2] * self.subtree_mass

    # The methods take and return vectors component-first, (3, n, k): one NumPy call per
    # component expression instead of np.cross's axis juggling (a batch step's cost is its
    # number of NumPy calls).

    def gravity_subtree(self, axis: NDArray, anchor: NDArray, subtree_com: NDArray
                        ) -> NDArray[np.float64]:
        """``g(q)`` [N·m] (n, 6) from joint axes and anchors (n, 6, 3) and the centres of mass
        of the joint bodies' subtrees (n, 6, 3), MuJoCo's ``subtree_com`` (every body distal
        to joint ``i`` is in the subtree of its body, in a chain): ``F_i − m_i·p_i =
        M_i·(c_i − p_i)`` with ``M_i`` the subtree's mass — a handful of NumPy calls, no
        sum over the bodies."""
        d = subtree_com - anchor
        gv = self.gravity_vec
        if gv[0] == 0.0 and gv[1] == 0.0:                          # g along z: g_z·(a × d)_z
            out = axis[:, :, 1] * d[:, :, 0]
            out -= axis[:, :, 0] * d[:, :, 1]
            out *= self.gz_subtree_mass
            return out
        first = np.moveaxis(d * self.subtree_mass[:, :, None], 2, 0)
        return -_dot(_cross_const(gv, np.moveaxis(axis, 2, 0)), first)

    def jacobian(self, axis: NDArray, anchor: NDArray, site_pos: NDArray
                 ) -> NDArray[np.float64]:
        """The flange Jacobian (n, 6, 6) (rows: linear [m/s per rad/s], angular) from axes
        and anchors (3, n, 6) and the site's position (3, n)."""
        n = axis.shape[1]
        out = np.empty((n, 6, 6))
        lin = _cross(axis, site_pos[:, :, None] - anchor)
        out[:, :3, :] = lin.transpose(1, 0, 2)
        out[:, 3:, :] = axis.transpose(1, 0, 2)
        if self.site_link < 5:
            out *= self.site_upto
        return out

    def jacobian_dot_qd(self, site_pos: NDArray, qd: NDArray, cvel: NDArray,
                        cdof_dot: NDArray, origin: NDArray) -> NDArray[np.float64]:
        """``J̇(q, q̇)·q̇`` (n, 6) [m/s², rad/s²] of the flange (its acceleration at ``q̈ = 0``)
        from MuJoCo's com-based quantities: the flange link's spatial acceleration
        ``A = Σ_{i ≤ k} cdof_dot_i·q̇_i`` (``Ṡ_i = cdof_dot_i``), its velocity
        ``(ω, v) = cvel`` (n, 6), both about the com-based frame's ``origin`` (n, 3), and the
        site at ``site_pos`` (n, 3): ``[A_v + A_ω × r + ω × (v + ω × r); A_ω]``,
        ``r = p_s − origin``. Every array (n, ...) [x, y, z] last."""
        acc = np.einsum("nic,ni->nc", cdof_dot, qd * self.site_upto)
        r = site_pos - origin
        w = cvel[:, :3]
        v_site = cvel[:, 3:] + _cross_last(w, r)
        out = np.empty((len(qd), 6))
        out[:, 3:] = acc[:, :3]
        out[:, :3] = acc[:, 3:] + _cross_last(acc[:, :3], r)
        out[:, :3] += _cross_last(w, v_site)
        return out

    def coriolis_t_qd(self, cinert: NDArray, cvel: NDArray, cdof_dot: NDArray
                      ) -> NDArray[np.float64]:
        """``C(q, q̇)ᵀ·q̇`` [N·m] (n, 6), Christoffel ``C``, from MuJoCo's com-based
        quantities: the moving bodies' inertias ``cinert`` (n, nb, 10) and velocities
        ``cvel`` (n, nb, 6), and the joints' ``cdof_dot`` (n, 6, 6) (``= v_{λ(i)} ×ₘ S_i``,
        the parent link's velocity crossed with the joint's motion axis):
        ``(Cᵀq̇)_i = cdof_dot_i · H_i``, ``H_i = Σ_b I_b·v_b`` the spatial momentum of the
        bodies distal to joint ``i`` (see the class notes). Four einsums."""
        inertia = np.einsum("nbk,kij->nbij", cinert, _SPATIAL_INERTIA)   # exact: ± one entry
        momentum = np.einsum("nbij,nbj->nbi", inertia, cvel)
        sub = np.einsum("nbc,bi->nic", momentum, self.distal_t)          # H_i
        return np.einsum("nic,nic->ni", cdof_dot, sub)


_SPATIAL_INERTIA = np.zeros((10, 6, 6))
"""``I[r, c] = Σ_k cinert[k]·_SPATIAL_INERTIA[k, r, c]``: MuJoCo's com-based inertia
``(I_xx, I_yy, I_zz, I_xy, I_xz, I_yz, m·c, m)`` as the 6×6 spatial inertia of
``mju_mulInertVec`` (motion ``[ω; v]`` to momentum ``[L; p]``); every entry is one parameter
or its negative."""
for _k, _r, _c, _sgn in (
        (0, 0, 0, 1), (3, 0, 1, 1), (4, 0, 2, 1), (8, 0, 4, -1), (7, 0, 5, 1),
        (3, 1, 0, 1), (1, 1, 1, 1), (5, 1, 2, 1), (8, 1, 3, 1), (6, 1, 5, -1),
        (4, 2, 0, 1), (5, 2, 1, 1), (2, 2, 2, 1), (7, 2, 3, -1), (6, 2, 4, 1),
        (8, 3, 1, 1), (7, 3, 2, -1), (9, 3, 3, 1),
        (8, 4, 0, -1), (6, 4, 2, 1), (9, 4, 4, 1),
        (7, 5, 0, 1), (6, 5, 1, -1), (9, 5, 5, 1)):
    _SPATIAL_INERTIA[_k, _r, _c] = _sgn


_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0


def _cross(a: NDArray, b: NDArray) -> NDArray[np.float64]:
    """``a × b`` of component-first vectors (3, ...), broadcast: ``ε_ijk·a_j·b_k`` in one
    ``einsum`` — the same numbers as ``a₁b₂ − a₂b₁`` etc. (each product once rounded, the
    ±1 and the zero terms exact, then one rounded difference), ~20 % cheaper than the six
    products, three differences and a stack (a batch step's cost is its NumPy calls)."""
    return np.einsum("ijk,j...,k...->i...", _LEVI_CIVITA, a, b)


def _cross_last(a: NDArray, b: NDArray) -> NDArray[np.float64]:
    """``a × b`` of vectors (..., 3) (components last), as :func:`_cross`."""
    return np.einsum("ijk,...j,...k->...i", _LEVI_CIVITA, a, b)


def _cross_const(c: NDArray, b: NDArray) -> NDArray[np.float64]:
    """``c × b`` for one vector ``c`` (3,) and component-first ``b`` (3, ...)."""
    return np.stack((c[1] * b[2] - c[2] * b[1], c[2] * b[0] - c[0] * b[2],
                     c[0] * b[1] - c[1] * b[0]))


def _dot(a: NDArray, b: NDArray) -> NDArray[np.float64]:
    """``a · b`` of component-first vectors (3, n, k), as (n, k): one ``einsum``, summed in
    the order ``(a₀b₀ + a₁b₁) + a₂b₂`` of the three products."""
    return np.einsum("i...,i...->...", a, b)


class NominalBatch:
    """The nominal models of ``n`` runs at the current control step (see the module).

    Built by the lockstep loop; a batched law only reads it. ``models[i]`` is run ``i``'s
    nominal ``MjModel``.

    Attributes:
        n: runs.
        models: their nominal models.
        control_period_s: the control period [s].
        q, qd: the measured state of this step [rad, rad/s] (n, 6), read-only.
        applied: the torque applied to the plants over the last control period [N·m]
            (n, 6) (after the hardware's torque path; zero before the first step),
            read-only.
    """

    def __init__(self, models: Sequence[mujoco.MjModel], control_period_s: float,
                 m3: NDArray[np.float64], bias: NDArray[np.float64],
                 fields: Any, applied: NDArray[np.float64], nthread: int = 1) -> None:
        self.n = len(models)
        self.models = tuple(models)
        self.control_period_s = float(control_period_s)
        self._m3, self._bias, self._fields = m3, bias, fields
        self.applied = applied
        self.q: NDArray[np.float64] = np.zeros((self.n, 6))
        self.qd: NDArray[np.float64] = np.zeros((self.n, 6))
        self.chain = SerialChain(self.models)
        self._nthread = nthread
        self._cache: dict[str, Any] = {}
        self._views: dict[int, NominalModel] = {}
        self._probe: Any = None
        self._distinct: list[tuple[NominalModel, NDArray[np.intp]]] | None = None

    # ------------------------------------------------------------------ the loop's side

    def begin(self, q: NDArray[np.float64], qd: NDArray[np.float64]) -> None:
        """A new control step at the measured ``q``, ``qd`` (n, 6) (the loop calls it after
        filling ``M`` and the bias)."""
        self.q, self.qd = q, qd
        self._cache.clear()

    # ------------------------------------------------------------------ the law's side

    def M(self) -> NDArray[np.float64]:  # noqa: N802 - the textbook name
        """``M(q)`` [kg·m²] (n, 6, 6), motor inertia included (read-only, do not edit)."""
        return self._m3

    def bias(self) -> NDArray[np.float64]:
        """``c(q, q̇) + g(q)`` [N·m] (n, 6) (read-only, do not edit)."""
        return self._bias

    def inverse(self, qdd: NDArray[np.float64],
                out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """``M(q)·qdd + bias(q, q̇)`` [N·m] (n, 6) for ``qdd`` [rad/s²] (n, 6): the nominal
        ``mj_inverse`` at the measured state."""
        out = np.einsum("nij,nj->ni", self._m3, qdd, out=out)
        out += self._bias
        return out

    def _field(self, name: str) -> NDArray[np.float64]:
        hit = self._cache.get(name)
        if hit is None:
            hit = self._cache[name] = self._fields(name)
        return hit

    def _first(self, name: str, rows: Any = None) -> NDArray[np.float64]:
        """Field ``name`` component-first, (3, n, k) (``rows``: a selection of its k)."""
        key = "c:" + name
        hit = self._cache.get(key)
        if hit is None:
            f = self._field(name)
            if rows is not None:
                f = f.take(rows, axis=1) if isinstance(rows, np.ndarray) else f[:, rows]
            axes = (f.ndim - 1, *range(f.ndim - 1))
            hit = self._cache[key] = np.ascontiguousarray(f.transpose(axes))
        return hit

    def _kin(self) -> tuple[NDArray, NDArray]:
        return self._first("xaxis"), self._first("xanchor")

    def _site_pos(self) -> NDArray[np.float64]:
        hit = self._cache.get("site_pos")
        if hit is None:
            hit = self._cache["site_pos"] = np.ascontiguousarray(
                self._field("site_xpos")[:, self._site()].T)
        return hit

    def gravity(self) -> NDArray[np.float64]:
        """``g(q)`` [N·m] (n, 6): the torque that holds each arm at rest at ``q``."""
        hit = self._cache.get("gravity")
        if hit is None:
            rows = self.chain.joint_body_rows
            hit = self._cache["gravity"] = self.chain.gravity_subtree(
                self._field("xaxis"), self._field("xanchor"),
                self._field("subtree_com")[:, rows])
        return hit

    def flange_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The flange's position [m] (n, 3) and rotation matrices (n, 3, 3), world frame."""
        s = self._site()
        return (self._field("site_xpos")[:, s],
                self._field("site_xmat")[:, s].reshape(-1, 3, 3))

    def _site(self) -> int:
        if self.chain.site < 0:
            raise ValueError(f"the nominal model has no site {FLANGE_SITE!r}")
        return self.chain.site

    def jacobian(self) -> NDArray[np.float64]:
        """The flange's Jacobian (n, 6, 6) at ``q`` (as :meth:`NominalModel.jacobian`)."""
        hit = self._cache.get("jac")
        if hit is None:
            hit = self._cache["jac"] = self.chain.jacobian(*self._kin(), self._site_pos())
        return hit

    def jacobian_dot_qd(self) -> NDArray[np.float64]:
        """``J̇(q, q̇)·q̇`` (n, 6) [m/s², rad/s²]: the flange's acceleration at ``q̈ = 0``
        (:meth:`SerialChain.jacobian_dot_qd`; the same expressions per run in the compiled
        kernel where it is built, one call instead of ~12)."""
        hit = self._cache.get("jdot_qd")
        if hit is None:
            s = self._site()
            body, root = self.chain.site_body, self.chain.site_root
            args = (self._field("site_xpos").take(s, axis=1), self.qd,
                    self._field("cvel").take(body, axis=1), self._field("cdof_dot"),
                    self._field("subtree_com").take(root, axis=1))
            if TASK_KERNEL is None:
                hit = self.chain.jacobian_dot_qd(*args)
            else:
                hit = np.empty((self.n, 6))
                TASK_KERNEL.jdot_qd(*(np.ascontiguousarray(a) for a in args),
                                    self.chain.site_upto, hit)
            self._cache["jdot_qd"] = hit
        return hit

    def task_errors(self, p_d: NDArray[np.float64], r_d: NDArray[np.float64],
                    xd_d: NDArray[np.float64]
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(e, ė, J)`` of the task-space laws in the compiled kernel (needs
        :data:`TASK_KERNEL`): the pose error ``e = [p_d − p; θ]`` (n, 6), ``θ`` the rotation
        vector of ``R_d·Rᵀ`` [m; rad], the twist error ``ė = ẋ_d − J·q̇`` (n, 6) and the
        flange Jacobian ``J`` (n, 6, 6) (cached as :meth:`jacobian`), from the reference's
        pose ``p_d`` (3,) or (n, 3), ``R_d`` (3, 3) or (n, 3, 3) and twist ``ẋ_d`` (6,) or
        (n, 6). The expressions of ``batched_laws.rotation_vectors`` and
        :meth:`SerialChain.jacobian` per run; an angle past 90° by SciPy, as there."""
        s = self._site()
        pos = self._field("site_xpos").take(s, axis=1)
        mat = self._field("site_xmat").take(s, axis=1)
        j, e, de, wide = (np.empty((self.n, 6, 6)), np.empty((self.n, 6)),
                          np.empty((self.n, 6)), np.empty(self.n))
        c = np.ascontiguousarray
        TASK_KERNEL.task_terms(c(self._field("xaxis")), c(self._field("xanchor")), pos, mat,
                               c(self.qd), c(p_d), c(r_d), c(xd_d), self.chain.site_upto,
                               j, e, de, wide)
        if wide.any():  # an error past 90°: SciPy's rotation vector (a slow import, so here)
            from scipy.spatial.transform import Rotation

            rows = wide != 0.0
            r_rows = np.broadcast_to(r_d, (self.n, 3, 3))[rows]
            e[rows, 3:] = Rotation.from_matrix(
                r_rows @ np.swapaxes(mat[rows].reshape(-1, 3, 3), 1, 2)).as_rotvec()
        self._cache["jac"] = j
        return e, de, j

    def operational_space_torque(self, p_d: NDArray[np.float64], r_d: NDArray[np.float64],
                                 xd_d: NDArray[np.float64], xdd_d: NDArray[np.float64],
                                 kp: NDArray[np.float64], kv: NDArray[np.float64],
                                 sigma: float, damping: float, warm: NDArray[np.float64],
                                 hint: NDArray[np.float64], out: NDArray[np.float64]) -> bool:
        """``osc``'s torque ``M·D(J)·(ẍ_d + Kv·ė + Kp·e − J̇·q̇) + bias`` [N·m] of every run
        into ``out`` (n, 6) in one compiled call (needs :data:`TASK_KERNEL`): the pose and
        twist errors and ``J`` of :meth:`task_errors`, ``J̇·q̇`` of
        :meth:`jacobian_dot_qd`, the damped solve of
        :func:`~pumactl.controllers.batched_laws.damped_solve_batch` (``warm`` its warm
        start, (n, 6, 6), and ``hint`` (n,), zeros at the start: 1 where a run's last SVD had
        a singular value under ``sigma/2``, so that it skips the Gauss–Jordan try, which
        changes its numbers by round-off only) and :meth:`inverse`, the same expressions per
        run (one crossing instead of ~15 NumPy calls and three kernel calls). The reference's
        ``p_d`` (3,) or (n, 3), ``R_d``, ``ẋ_d``, ``ẍ_d`` one for all runs or one per run;
        ``kp``, ``kv`` (n, 6). Returns ``False`` where some run's orientation error is past
        90° (its rotation vector needs SciPy): then ``out`` is not valid and the caller takes
        the step on its other path (``warm`` stays valid: the SVD depends on ``J`` only)."""
        s = self._site()
        c = np.ascontiguousarray
        wide = np.empty(self.n)
        TASK_KERNEL.osc_torque(
            c(self._field("xaxis")), c(self._field("xanchor")), c(self._field("site_xpos")),
            c(self._field("site_xmat")), c(self.qd), c(self._field("cvel")),
            c(self._field("cdof_dot")), c(self._field("subtree_com")), c(p_d), c(r_d),
            c(xd_d), c(xdd_d), self.chain.site_upto, kp, kv, self._m3, self._bias, out, wide,
            float(sigma), float(damping), warm, hint, s, self.chain.site_body,
            self.chain.site_root)
        return not wide.any()

    def coriolis_t_qd(self) -> NDArray[np.float64]:
        """``C(q, q̇)ᵀ·q̇`` [N·m] (n, 6) with the Christoffel ``C`` (``= ∂T/∂q``)."""
        hit = self._cache.get("ctqd")
        if hit is None:
            if TASK_KERNEL is None:
                b = self.chain.bodies
                hit = self.chain.coriolis_t_qd(
                    self._field("cinert").take(b, axis=1),
                    self._field("cvel").take(b, axis=1), self._field("cdof_dot"))
            else:  # the same sums per run in one compiled call (~3 µs for 32 runs
                # against ~65 for the four einsums on (n, nb, 6, 6) arrays)
                hit = np.empty((self.n, 6))
                c = np.ascontiguousarray
                TASK_KERNEL.coriolis_t_qd(c(self._field("cinert")), c(self._field("cvel")),
                                          c(self._field("cdof_dot")), self.chain.body_link,
                                          hit)
            self._cache["ctqd"] = hit
        return hit

    def slotine_li(self, qr_d: NDArray[np.float64], qr_dd: NDArray[np.float64],
                   out: NDArray[np.float64]) -> None:
        """The Slotine–Li regressor ``Y(q, q̇, q̇_r, q̈_r)`` (n, 6, 60) of every run into
        ``out`` (C-contiguous), in the compiled kernel (needs :data:`TASK_KERNEL`): what
        :meth:`~pumactl.regressor.RigidBodyRegressor.slotine_li_many` gives (Pinocchio's
        parameters, link frames = the joints' bodies, hinges at their origins), from the
        chain's joint axes, anchors and body frames of this step — ``¼·[Y^{2g}(q, q̇ + q̇_r,
        2q̈_r) − Y^{−2g}(q, q̇ − q̇_r, −2q̈_r)]``, each ``Y`` a recursive Newton–Euler forward
        pass and Pinocchio's body regressor per link; ~1 µs a run against two Pinocchio
        calls (~8 µs with their Python crossings); equal to Pinocchio's to ~1e-14 relative
        (tested). ``Y`` depends on the kinematics only, so a run's masses do not enter.
        ``qr_d`` [rad/s], ``qr_dd`` [rad/s²] (n, 6)."""
        rows = self.chain.joint_body_rows
        c = np.ascontiguousarray
        TASK_KERNEL.slotine_li(c(self._field("xaxis")), c(self._field("xanchor")),
                               c(self._field("xanchor")), c(self._field("xmat")[:, rows]),
                               c(self.qd), c(qr_d), c(qr_dd), self.chain.gravity_vec, out)

    def coriolis(self, w: NDArray[np.float64]) -> NDArray[np.float64]:
        """``C(q, q̇)·w`` [N·m] (n, 6) for ``w`` [rad/s] (n, 6), Christoffel ``C``, by
        polarisation of the bias at ``q̇ ± w`` (see the module): in the compiled kernel
        where it is built (the velocity terms of MuJoCo's recursive Newton–Euler pass from
        this step's ``cinert`` and ``cdof``, per run), else a ``forward`` of ``2·n`` bias
        evaluations; the same numbers up to round-off (tested ≤ 1e-12)."""
        if TASK_KERNEL is not None:  # the same polarisation of the bias's velocity terms,
            # the RNEA in one compiled call (~1 µs a run) instead of a forward of 2·n
            # simulations (~5 µs a run)
            out = np.empty((self.n, 6))
            c = np.ascontiguousarray
            TASK_KERNEL.coriolis(c(self._field("cinert")), c(self._field("cdof")), c(self.qd),
                                 c(w, dtype=np.float64), self.chain.body_link, out)
            return out
        if self._probe is None:
            self._probe = _Probe(self.models, self._nthread)
        return self._probe.coriolis(self.q, self.qd, w)

    def view(self, i: int) -> NominalModel:
        """Run ``i``'s :class:`NominalModel` (the per-run law's view; one per model)."""
        m = self.models[i]
        v = self._views.get(id(m))
        if v is None:
            v = self._views[id(m)] = NominalModel(m, control_period_s=self.control_period_s)
        return v

    def distinct(self) -> list[tuple[NominalModel, NDArray[np.intp]]]:
        """``(view, runs)`` per distinct nominal model: the runs (indices) that share it."""
        if self._distinct is None:
            groups: dict[int, list[int]] = {}
            for i, m in enumerate(self.models):
                groups.setdefault(id(m), []).append(i)
            self._distinct = [(self.view(ix[0]), np.array(ix, dtype=np.intp))
                              for ix in groups.values()]
        return self._distinct


_PROBE_DISABLED = 0
for _flag in ("mjDSBL_CONSTRAINT", "mjDSBL_CONTACT", "mjDSBL_PASSIVE", "mjDSBL_ACTUATION",
              "mjDSBL_SENSOR"):
    _PROBE_DISABLED |= int(getattr(mujoco.mjtDisableBit, _flag, 0))
"""What a bias evaluation switches off in its copy of a nominal model: contacts and
constraints (the position stage's collision and constraint set-up), passive forces,
actuation and sensors — none of them enters ``qfrc_bias`` (the recursive Newton–Euler's
``C(q, q̇)·q̇ + g(q)``), which stays the same bit for bit (tested), at ~15 % less time per
``forward``."""


def _probe_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of ``model`` for bias evaluations (see :data:`_PROBE_DISABLED`)."""
    out = copy.copy(model)
    out.opt.disableflags |= _PROBE_DISABLED
    return out


class _Probe:
    """``2·n`` simulations of the runs' nominal models for bias evaluations at ``q̇ ± w``."""

    def __init__(self, models: Sequence[mujoco.MjModel], nthread: int) -> None:
        copies: dict[int, mujoco.MjModel] = {}
        for m in models:
            if id(m) not in copies:
                copies[id(m)] = _probe_model(m)
        twice = [copies[id(m)] for m in models for _ in (0, 1)]
        self.batch = mjbatch.Batch(twice[0], len(twice), max(1, min(nthread, len(twice))))
        if any(m is not twice[0] for m in twice):
            self.batch.set_models(twice)
        else:
            self.batch.set_models(twice[0])
        qpos, qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self.qpos = (qpos[0::2], qpos[1::2])
        self.qvel = (qvel[0::2], qvel[1::2])
        self.bias = self.batch.bind("qfrc_bias")

    def coriolis(self, q: NDArray, qd: NDArray, w: NDArray) -> NDArray[np.float64]:
        self.qpos[0][...] = q
        self.qpos[1][...] = q
        np.add(qd, w, out=self.qvel[0])
        np.subtract(qd, w, out=self.qvel[1])
        try:
            self.batch.forward(None, _STAGE_VEL)
        except mjbatch.SimulationError:
            pass  # a diverging run's NaN; the loop marks it from its own state
        b = self.bias
        out = b[0::2] - b[1::2]
        out *= 0.25
        return out
