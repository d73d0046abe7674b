"""The batched forms of the built-in torque laws: one call per control step for all the runs
of a lockstep batch (see :meth:`~pumactl.controllers.torque.TorqueLaw.batched`).

Each form computes, for ``n`` runs at once on a
:class:`~pumactl.controllers.nominal_batch.NominalBatch`, the numbers its law's per-run
``torque`` computes (the same operations in the same order where the per-run law does them
in NumPy; ``M``, the bias, gravity, the flange kinematics and the Coriolis terms from the
batch instead of one MuJoCo or Pinocchio call per run), its state (a sliding variable, an
observer integral, a parameter estimate) in (n, ...) arrays that start as the law's
``reset`` leaves them. Tested: batched = per-run to ≤ 1e-10 rad on every sample of 20 mixed
runs per law, ideal and ``puma`` hardware, with payload events.

The forms are keyed by the law's *exact* class (:func:`builtin_form`): a subclass (another
law built on one of these) runs per run until it has a batched form of its own.

=============  =======================================================================
law            what the batched form takes from the batch
=============  =======================================================================
``pdg``        gravity (closed form on the chain)
``smc``        ``M``, bias (``inverse``)
``osc``        flange pose, ``J``, ``J̇q̇`` (closed form); ``inverse``; the reference's
               pose, ``J``, ``J̇q̇`` once per distinct nominal model (the per-run calls);
               the errors and the damped ``J⁻¹·a`` per run in the compiled kernel
``cpd``        as ``osc``, and gravity
``pbc``        ``M``, bias, ``C(q, q̇)·s`` (polarisation: one forward of ``2·n``
               simulations)
``dob``        ``M``, bias, gravity and ``C(q, q̇)ᵀ·q̇`` (closed form); ``applied``
``adaptive``   the Slotine–Li regressor (compiled kernel, or Pinocchio per run), the
               rest stacked
``smc_ctc``    ``M``, bias (``inverse``)
``pbc_ctc``    ``M``, bias, ``C(q, q̇)·s`` (polarisation)
``adaptive_    as ``pbc_ctc``, and the regressor as ``adaptive``; the normalisation and
ctc``          the projection (one ``eigh`` of (n, 4, 4) per adapted link) stacked
=============  =======================================================================

The compiled kernel (``_task_kernel.c``, optional, built by ``setup.py``;
:func:`task_kernel_error`) does the per-run 6×6 work of ``osc`` and ``cpd`` and the
Slotine–Li regressor of ``adaptive`` and ``adaptive_ctc`` in one call per step for all runs;
without it the NumPy forms run, and the regressor is two Pinocchio calls per run instead of
the per-run law's three (:meth:`~pumactl.regressor.RigidBodyRegressor.slotine_li_many`).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from pumactl.controllers.adaptive import PassivityBasedLaw, SlotineLiLaw
from pumactl.controllers.dob import DisturbanceObserverLaw
from pumactl.controllers.nominal_batch import TASK_KERNEL, NominalBatch
from pumactl.controllers.passivity import (
    AdaptiveCTCLaw,
    PassivityCTCLaw,
    project_consistent_batch,
)
from pumactl.controllers.pdg import PDGravityLaw
from pumactl.controllers.smc import SlidingModeLaw
from pumactl.controllers.switching import SwitchingCTCLaw, pd_ctc_acceleration
from pumactl.controllers.taskspace import (
    SINGULAR_DAMPING,
    SINGULAR_SIGMA,
    CartesianPDLaw,
    OperationalSpaceLaw,
)
from pumactl.controllers.torque import FLANGE_SITE, NominalModel, Reference, TorqueLaw
from pumactl.regressor import N_LINK_PARAMS, regressor_for

__all__ = ["BUILTIN_FORMS", "builtin_form", "damped_inverse_batch", "damped_solve_batch",
           "per_run_reference", "rotation_vectors", "task_kernel_error"]

_kernel = TASK_KERNEL   # the optional compiled kernel (nominal_batch: None where not built)


def task_kernel_error() -> str | None:
    """Why the compiled kernel (``_task_kernel.c``) is not used (``None``: it is): ``osc``'s
    damped ``J⁻¹·a``, ``osc``/``cpd``'s pose and twist errors and ``J̇q̇`` then run on their
    NumPy forms and the adaptive laws' regressor on Pinocchio, the same numbers up to
    round-off, slower."""
    if _kernel is None:
        return ("the compiled task-space kernel is not built; reinstall pumactl with a C "
                "compiler present (pip install -e .)")
    return None


def _stack(laws: Sequence[Any], name: str) -> NDArray[np.float64]:
    return np.stack([np.asarray(getattr(law, name), dtype=np.float64) for law in laws])


def _saturate(x: NDArray[np.float64]) -> None:
    """``x`` clipped to [−1, 1] in place: ``np.clip``'s values (NaN kept), by two ufuncs
    without its Python wrapper (~1 µs less a call)."""
    np.maximum(x, -1.0, out=x)
    np.minimum(x, 1.0, out=x)


class _PDGravity:
    """``pdg``: ``tau = Kp·e + Kd·ė + g(q)``."""

    def __init__(self, laws: Sequence[PDGravityLaw], nominal: NominalBatch) -> None:
        self.kp, self.kd = _stack(laws, "kp"), _stack(laws, "kd")
        self._tmp = np.zeros((len(laws), 6))

    def torque(self, t: float, q: NDArray, qd: NDArray, ref: Reference, nominal: NominalBatch,
               out: NDArray) -> None:
        np.subtract(ref.q, q, out=out)
        out *= self.kp
        np.subtract(ref.qd, qd, out=self._tmp)
        self._tmp *= self.kd
        out += self._tmp
        out += nominal.gravity()


def _kernel_reads(*arrays: NDArray[np.float64]) -> bool:
    """Whether the compiled kernel is built and reads ``arrays`` (a batch's ``M``, bias, applied
    torque) as they are: C-contiguous, as the lockstep loop's rows of its buffers are."""
    return _kernel is not None and all(a.flags.c_contiguous for a in arrays)


class _SlidingMode:
    """``smc``: ``τ = M̂(q̈_d + Λė + K·sat(s/φ)) + N̂``, ``s = ė + Λe``."""

    def __init__(self, laws: Sequence[SlidingModeLaw], nominal: NominalBatch) -> None:
        self.lam, self.k, self.phi = (_stack(laws, x) for x in ("lam", "k", "phi"))
        n = len(laws)
        self.s = np.zeros((n, 6))
        self._e, self._de, self._acc = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))
        self._compiled = _kernel_reads(nominal.M(), nominal.bias())

    def torque(self, t: float, q: NDArray, qd: NDArray, ref: Reference, nominal: NominalBatch,
               out: NDArray) -> None:
        if self._compiled and out.flags.c_contiguous:  # the step below in one call
            c = np.ascontiguousarray
            _kernel.smc_torque(c(q), c(qd), c(ref.q), c(ref.qd), c(ref.qdd), self.lam, self.k,
                               self.phi, nominal.M(), nominal.bias(), self.s, out)
            return
        e, de, s, acc = self._e, self._de, self.s, self._acc
        np.subtract(ref.q, q, out=e)
        np.subtract(ref.qd, qd, out=de)
        np.multiply(self.lam, e, out=s)
        s += de
        np.divide(s, self.phi, out=acc)
        _saturate(acc)
        acc *= self.k
        np.multiply(self.lam, de, out=e)
        acc += e
        acc += ref.qdd
        nominal.inverse(acc, out=out)

    def signals(self, i: int) -> dict[str, Any]:
        return {"s": self.s[i].copy()}


def damped_inverse_batch(j: NDArray[np.float64], sigma: float = SINGULAR_SIGMA,
                         damping: float = SINGULAR_DAMPING) -> NDArray[np.float64]:
    """:func:`~pumactl.controllers.taskspace.damped_inverse` of each of ``j`` (n, 6, 6).

    Where the damping is zero — every singular value ≥ ``sigma``, known without an SVD from
    ``σ_min ≥ 1/‖J⁻¹‖_F`` — that inverse is ``J⁻¹`` itself, taken by LU
    (``np.linalg.inv``; the same matrix up to round-off, ~10× cheaper than the SVD); the
    other matrices through the eigen-decomposition of ``JᵀJ = V·diag(s²)·Vᵀ`` (``eigh``,
    ~1.7× cheaper than the SVD of ``J``): with ``J = U·S·Vᵀ``, the per-run
    ``V·diag(s/(s² + λ²))·Uᵀ`` is ``V·diag(1/(s² + λ²))·Vᵀ·Jᵀ`` (``Uᵀ = S⁻¹·Vᵀ·Jᵀ``; at
    ``s = 0``, ``λ² = damping²`` keeps it finite) — the same matrix up to round-off (the
    damping bounds ``1/(s² + λ²)`` by ``1/damping²`` where ``s`` is small, so squaring ``J``
    costs no accuracy there; ≤ 1e-9 from the per-run SVD, tested)."""
    # each matrix's path depends on itself only (a run's numbers never depend on its
    # neighbours): LU where it is invertible and no singular value is below sigma, the SVD
    # where one may be, NaN where the matrix is not finite (a diverged run)
    out = np.full_like(j, np.nan)
    finite = np.isfinite(j).all(axis=(1, 2))
    det = np.where(finite, np.linalg.det(np.where(finite[:, None, None], j, 0.0)), 0.0)
    rows = np.flatnonzero(finite & (det != 0.0))
    if rows.size:
        inv = np.linalg.inv(j[rows])
        norm = np.sqrt(np.einsum("nij,nij->n", inv, inv))
        safe = norm * sigma < 1.0 - 1e-9          # 1/‖J⁻¹‖_F > σ: no singular value < σ
        out[rows[safe]] = inv[safe]
        if safe.all() and rows.size == len(j):
            return out
    rows = np.flatnonzero(finite & np.isnan(out[:, 0, 0]))
    if not rows.size:
        return out
    jr = j[rows]
    jt = np.swapaxes(jr, 1, 2)
    s2, v = np.linalg.eigh(jt @ jr)
    np.maximum(s2, 0.0, out=s2)                   # round-off below 0: s = 0
    lam2 = np.where(s2 < sigma**2, damping**2 * (1.0 - s2 / sigma**2), 0.0)
    out[rows] = ((v / (s2 + lam2)[:, None, :]) @ np.swapaxes(v, 1, 2)) @ jt
    return out


def damped_solve_batch(j: NDArray[np.float64], a: NDArray[np.float64],
                       sigma: float = SINGULAR_SIGMA, damping: float = SINGULAR_DAMPING,
                       warm: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """``D(J_i)·a_i`` (n, 6) for ``j`` (n, 6, 6) and ``a`` (n, 6), ``D`` the damped inverse
    of :func:`damped_inverse_batch`: in the compiled kernel where it is built (per run:
    ``J⁻¹·a`` by Gauss–Jordan where ``‖J⁻¹‖_F`` bounds every singular value above
    ``sigma``, as the LU path, else a one-sided Jacobi SVD of ``J``; ~0.6 µs a run against
    ~10 for NumPy's batched LAPACK calls near a singularity), else by
    :func:`damped_inverse_batch`. The same numbers up to round-off (≤ 1e-12 relative,
    tested); a run whose ``J`` or ``a`` is not finite gets NaN.

    ``warm`` (n, 6, 6), C-contiguous, kept by the caller from step to step (start: the
    identity): each run's SVD starts from its last ``V`` and leaves its new one there — at
    one control step from the last ``J`` has barely moved, ~2 Jacobi sweeps instead of ~6;
    the same SVD to the same tolerance (ignored on the NumPy path)."""
    if _kernel is None:
        return np.einsum("nij,nj->ni", damped_inverse_batch(j, sigma, damping), a)
    out = np.empty(a.shape)
    _kernel.damped_solve(np.ascontiguousarray(j, dtype=np.float64),
                         np.ascontiguousarray(a, dtype=np.float64), out, float(sigma),
                         float(damping), warm)
    return out


def rotation_vectors(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation vectors [rad] (n, 3) of rotation matrices ``r`` (n, 3, 3) (what
    ``Rotation.from_matrix(r).as_rotvec()`` gives, up to round-off): ``θ/(2·sin θ)·(r₃₂ −
    r₂₃, r₁₃ − r₃₁, r₂₁ − r₁₂)`` with ``θ = atan2(sin θ, cos θ)``, for angles under 90°
    (a tracking error); SciPy's for the others (where that form loses accuracy). In the
    compiled kernel where it is built (the same expressions per run, one call)."""
    if _kernel is not None:
        out = np.empty((len(r), 3))
        wide_f = np.empty(len(r))
        _kernel.rotvec(np.ascontiguousarray(r, dtype=np.float64), out, wide_f)
        if wide_f.any():
            wide = wide_f != 0.0
            out[wide] = _scipy_rotvec(r[wide])
        return out
    v = np.stack((r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]),
                 axis=1)
    sin = 0.5 * np.sqrt(np.einsum("ni,ni->n", v, v))
    cos = 0.5 * (np.einsum("nii->n", r) - 1.0)
    theta = np.arctan2(sin, cos)
    small = sin < 1e-8
    factor = np.where(small, 1.0 + theta * theta / 6.0, theta / np.where(small, 1.0, sin))
    out = v * (0.5 * factor)[:, None]
    wide = cos < 0.0
    if wide.any():
        out[wide] = _scipy_rotvec(r[wide])
    return out


def _scipy_rotvec(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """SciPy's rotation vectors of ``r`` (n, 3, 3), for angles past 90°: imported only when
    one occurs (a slow import, ~0.3 s, that every command's start would otherwise pay)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(r).as_rotvec()


class _FlangeTerms:
    """The flange's pose, ``J`` and (``with_accel``) ``J̇`` at the reference, as the per-run
    law's ``view.flange_pose``, ``view.jacobian`` and ``view.jacobian_dot`` give them —
    the same MuJoCo calls on the same state, bit for bit — in one pass of the kinematics
    instead of three (the view's own data), and the reference's twist ``J_d·q̇_d`` and
    acceleration ``J_d·q̈_d + J̇_d·q̇_d`` (the per-run law's products). The site's ids are
    looked up once and the results land in buffers of this object (valid until its next
    call: a form reads them within its step)."""

    def __init__(self, view: NominalModel, with_accel: bool) -> None:
        m = view.mjmodel
        self.model, self.data = m, view.data
        self.site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, FLANGE_SITE)
        if self.site < 0:
            raise ValueError(f"the nominal model has no site {FLANGE_SITE!r}")
        self.body = int(m.site_bodyid[self.site])
        self.with_accel = with_accel
        self.p, self.r = np.empty(3), np.empty((3, 3))
        self.jac, self.jdot = np.empty((6, 6)), np.empty((6, 6))
        self.xd, self.xdd, self._tmp = np.empty(6), np.empty(6), np.empty(6)
        d = self.data
        self._site_pos = d.site_xpos[self.site]
        self._site_mat = d.site_xmat[self.site].reshape(3, 3)
        self._jac_rows = (self.jac[:3], self.jac[3:])
        self._jdot_rows = (self.jdot[:3], self.jdot[3:])

    def __call__(self, ref: Reference) -> tuple[NDArray, NDArray, NDArray, NDArray | None]:
        """``(p_d, R_d, J_d·q̇_d, ẍ_d)`` (``ẍ_d`` ``None`` without ``with_accel``)."""
        m, d = self.model, self.data
        d.qpos[:] = ref.q
        d.qvel[:] = ref.qd
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        self.p[...] = self._site_pos
        self.r[...] = self._site_mat
        mujoco.mj_jacSite(m, d, *self._jac_rows, self.site)
        np.matmul(self.jac, ref.qd, out=self.xd)
        if not self.with_accel:
            return self.p, self.r, self.xd, None
        mujoco.mj_comVel(m, d)
        mujoco.mj_jacDot(m, d, *self._jdot_rows, self._site_pos, self.body)
        np.matmul(self.jac, ref.qdd, out=self.xdd)
        np.matmul(self.jdot, ref.qd, out=self._tmp)
        self.xdd += self._tmp
        return self.p, self.r, self.xd, self.xdd


class _TaskSpace:
    """The pose and twist errors of ``osc`` and ``cpd``: the reference's terms per distinct
    nominal model (the per-run calls), the measured ones from the batch."""

    def __init__(self, laws: Sequence[Any], nominal: NominalBatch, with_accel: bool) -> None:
        self.kp = _stack(laws, "kp")
        self.gains2 = _stack(laws, "kv" if hasattr(laws[0], "kv") else "kd")
        self.with_accel = with_accel
        self.n = len(laws)
        self._terms: list[_FlangeTerms] | None = None   # per distinct model, on first use

    def _reference(self, ref: Reference, nominal: NominalBatch) -> tuple[Any, ...]:
        """``(p_d, R_d, J_d·q̇_d, ẍ_d)`` broadcastable to (n, ...)."""
        groups = nominal.distinct()
        if self._terms is None:
            self._terms = [_FlangeTerms(view, self.with_accel) for view, _ in groups]
        if len(groups) == 1:
            return self._terms[0](ref)
        rows = [terms(ref) for terms in self._terms]
        out = []
        for f in range(4):
            if rows[0][f] is None:
                out.append(None)
                continue
            arr = np.empty((self.n, *rows[0][f].shape))
            for (_, ix), row in zip(groups, rows, strict=True):
                arr[ix] = row[f]
            out.append(arr)
        return tuple(out)

    def errors(self, qd: NDArray, ref: Reference, nominal: NominalBatch
               ) -> tuple[NDArray, NDArray, NDArray, Any]:
        """``(e, ė, J(q), ẍ_d)``."""
        p_d, r_d, xd_d, xdd_d = self._reference(ref, nominal)
        if _kernel is not None:                  # the same expressions in one compiled call
            return (*nominal.task_errors(p_d, r_d, xd_d), xdd_d)
        p, r = nominal.flange_pose()
        j = nominal.jacobian()
        e = np.empty((self.n, 6))
        np.subtract(p_d, p, out=e[:, :3])
        e[:, 3:] = rotation_vectors(r_d @ np.swapaxes(r, 1, 2))
        de = xd_d - np.einsum("nij,nj->ni", j, qd)
        return e, de, j, xdd_d


class _OperationalSpace(_TaskSpace):
    """``osc``: ``tau = M·J⁻¹·(ẍ_d + Kv·ė + Kp·e − J̇·q̇) + b`` (damped ``J⁻¹``)."""

    def __init__(self, laws: Sequence[OperationalSpaceLaw], nominal: NominalBatch) -> None:
        super().__init__(laws, nominal, with_accel=True)
        self._warm = np.tile(np.eye(6), (self.n, 1, 1))   # each run's last SVD's V
        self._hint = np.zeros(self.n)                      # 1: its last J was damped
        self._compiled = _kernel_reads(nominal.M(), nominal.bias())

    def torque(self, t: float, q: NDArray, qd: NDArray, ref: Reference, nominal: NominalBatch,
               out: NDArray) -> None:
        if self._compiled:  # the whole step in one compiled call
            p_d, r_d, xd_d, xdd_d = self._reference(ref, nominal)
            if nominal.operational_space_torque(p_d, r_d, xd_d, xdd_d, self.kp, self.gains2,
                                                SINGULAR_SIGMA, SINGULAR_DAMPING,
                                                self._warm, self._hint, out):
                return
        e, de, j, xdd_d = self.errors(qd, ref, nominal)
        a = xdd_d + self.gains2 * de + self.kp * e - nominal.jacobian_dot_qd()
        nominal.inverse(damped_solve_batch(j, a, warm=self._warm), out=out)


class _CartesianPD(_TaskSpace):
    """``cpd``: ``tau = Jᵀ·(K_p·e + K_d·ė) + g(q)``."""

    def __init__(self, laws: Sequence[CartesianPDLaw], nominal: NominalBatch) -> None:
        super().__init__(laws, nominal, with_accel=False)

    def torque(self, t: float, q: NDArray, qd: NDArray, ref: Reference, nominal: NominalBatch,
               out: NDArray) -> None:
        e, de, j, _ = self.errors(qd, ref, nominal)
        w = self.kp * e + self.gains2 * de
        np.einsum("nji,nj->ni", j, w, out=out)
        out += nominal.gravity()


class _DisturbanceObserver:
    """``dob``: computed torque minus the momentum observer's ``d̂``, fed the batch's
    ``applied`` torque (``observer_input = "applied"``, one per batch: the batch key) or the
    command, as the per-run law."""

    def __init__(self, laws: Sequence[DisturbanceObserverLaw], nominal: NominalBatch) -> None:
        self.kp, self.kv, self.k_o = (_stack(laws, x) for x in ("kp", "kv", "k_o"))
        n = len(laws)
        self.d_hat = np.zeros((n, 6))
        self._integral = np.zeros((n, 6))
        self._p0: NDArray[np.float64] | None = None
        self._acc, self._tmp = np.zeros((n, 6)), np.zeros((n, 6))
        self._beta = np.zeros((n, 6))
        self._dt = nominal.control_period_s
        self._applied = laws[0].observer_input == "applied"
        self._compiled = _kernel_reads(nominal.M(), nominal.bias(), nominal.applied)

    def torque(self, t: float, q: NDArray, qd: NDArray, ref: Reference, nominal: NominalBatch,
               out: NDArray) -> None:
        if self._compiled and out.flags.c_contiguous:  # the step below in one call
            first = self._p0 is None
            if first:
                self._p0 = np.empty((len(q), 6))
            c = np.ascontiguousarray
            _kernel.dob_torque(c(q), c(qd), c(ref.q), c(ref.qd), c(ref.qdd), self.kp, self.kv,
                               self.k_o, nominal.M(), nominal.bias(), nominal.coriolis_t_qd(),
                               c(nominal.gravity()), nominal.applied, self._p0, self._integral,
                               self.d_hat, self._beta, out, int(first), int(self._applied),
                               self._dt)
            return
        acc, tmp = self._acc, self._tmp
        p = np.einsum("nij,nj->ni", nominal.M(), qd)            # p = M(q)·q̇
        beta = nominal.coriolis_t_qd() - nominal.gravity()       # Cᵀq̇ − g
        if self._p0 is None:
            self._p0 = p
        elif self._applied:                                      # the last period, received
            tmp[:] = nominal.applied
            tmp += self._beta
            tmp += self.d_hat
            tmp *= self._dt
            self._integral += tmp
        np.subtract(p, self._p0, out=tmp)
        tmp -= self._integral
        np.multiply(self.k_o, tmp, out=self.d_hat)
        np.subtract(ref.q, q, out=acc)
        acc *= self.kp
        np.subtract(ref.qd, qd, out=tmp)
        tmp *= self.kv
        acc += tmp
        acc += ref.qdd
        nominal.inverse(acc, out=out)
        out -= self.d_hat
        if self._applied:
            self._beta[:] = beta
            return
        tmp[:] = out
        tmp += beta
        tmp += self.d_hat
        tmp *= self._dt
        self._integral += tmp

    def signals(self, i: int) -> dict[str, Any]:
        return {"d_hat": self.d_hat[i].copy()}


class _PassivityBased:
    """``pbc``: ``τ = M̂q̈_r + Ĉ(q, q̇)q̇_r + ĝ + K_D·s`` on the nominal parameters, as
    ``M̂·q̈_r + b̂(q, q̇) + Ĉ(q, q̇)·s + K_D·s`` (``q̇_r = q̇ + s``)."""

    def __init__(self, laws: Sequence[PassivityBasedLaw], nominal: NominalBatch) -> None:
        self.lam, self.kd = _stack(laws, "lam"), _stack(laws, "kd")
        n = len(laws)
        self.s = np.zeros((n, 6))
        self._e, self._de, self._qr_dd = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))

    def _errors(self, q: NDArray, qd: NDArray, ref: Reference) -> None:
        e, de, s = self._e, self._de, self.s
        np.subtract(ref.q, q, out=e)
        np.subtract(ref.qd, qd, out=de)
        np.multiply(self.lam, e, out=s)
        s += de                                                  # s = ė + Λe
        np.multiply(self.lam, de, out=self._qr_dd)
        self._qr_dd += ref.qdd                                   # q̈_r = q̈_d + Λė

    def torque(self, t: float, q: NDArray, qd: NDArray, ref: Reference, nominal: NominalBatch,
               out: NDArray) -> None:
        self._errors(q, qd, ref)
        nominal.inverse(self._qr_dd, out=out)
        out += nominal.coriolis(self.s)
        out += self.kd * self.s

    def signals(self, i: int) -> dict[str, Any]:
        return {"s": self.s[i].copy()}


class _Regressors:
    """The runs' Slotine–Li regressors (one :class:`~pumactl.regressor.RigidBodyRegressor`
    per distinct nominal model, as the per-run laws build them): ``θ₀`` and the armature
    stacked (n, ...), and ``Y`` of every run (n, 6, 60) — in the compiled kernel from the
    batch's chain fields where it is built (:meth:`NominalBatch.slotine_li`, ~1 µs a run),
    else by :meth:`~pumactl.regressor.RigidBodyRegressor.slotine_li_many` (two Pinocchio
    calls per run instead of the per-run law's three); the same ``Y`` to ~1e-14 relative."""

    def __init__(self, nominal: NominalBatch) -> None:
        regs: dict[int, Any] = {}
        rows: dict[int, list[int]] = {}
        for i, m in enumerate(nominal.models):
            if id(m) not in regs:
                regs[id(m)] = regressor_for(m, None)
            rows.setdefault(id(m), []).append(i)
        per_run = [regs[id(m)] for m in nominal.models]
        self.theta = np.stack([r.theta for r in per_run])                  # (n, 60)
        self.armature = np.stack([r.armature for r in per_run])            # (n, 6)
        self.groups = [(regs[k], np.array(ix, dtype=np.intp)) for k, ix in rows.items()]
        self.y = np.zeros((nominal.n, 6, 60))
        self.compiled = _kernel is not None

    def __call__(self, q: NDArray, qd: NDArray, qr_d: NDArray, qr_dd: NDArray,
                 nominal: NominalBatch) -> NDArray[np.float64]:
        """``Y(q, q̇, q̇_r, q̈_r)`` (n, 6, 60) of every run (a buffer, valid until the next
        call)."""
        if self.compiled:
            nominal.slotine_li(qr_d, qr_dd, self.y)
            return self.y
        if len(self.groups) == 1:
            self.groups[0][0].slotine_li_many(q, qd, qr_d, qr_dd, self.y)
            return self.y
        for reg, ix in self.groups:
            part = np.empty((len(ix), 6, 60))
            reg.slotine_li_many(q[ix], qd[ix], qr_d[ix], qr_dd[ix], part)
            self.y[ix] = part
        return self.y


def _gammas(laws: Sequence[Any], links: Sequence[int]) -> NDArray[np.float64]:
    """Each run's diagonal Γ over its adapted parameters (n, 10·len(links)), as the laws build
    it: mass, 3 first moments, 6 inertias per link."""
    return np.stack([np.tile([law.gamma_m] + [law.gamma_c] * 3 + [law.gamma_i] * 6,
                             len(links)) for law in laws])


def _adapted(links: Sequence[int]) -> NDArray[np.intp] | slice:
    """The adapted parameters' columns: a slice where they are consecutive (links 6, or 4-6:
    a view of ``Y`` and ``â`` instead of a gathered copy), else their indices."""
    idx = np.concatenate([np.arange(N_LINK_PARAMS * (j - 1), N_LINK_PARAMS * j)
                          for j in links])
    if np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


class _SlotineLi(_PassivityBased):
    """``adaptive``: the regressor ``Y`` of every run (compiled, two calls per run:
    :class:`_Regressors`), the torque ``Y·â + J_m ⊙ q̈_r + K_D·s`` and the update
    ``â += T·Γ·Yₐᵀ·s`` stacked."""

    def __init__(self, laws: Sequence[SlotineLiLaw], nominal: NominalBatch) -> None:
        super().__init__(laws, nominal)
        n = len(laws)
        self.regs = _Regressors(nominal)
        self.theta_hat = self.regs.theta.copy()                             # (n, 60)
        self.m6_nominal = self.theta_hat[:, 50].copy()
        self.armature = self.regs.armature
        self.links = tuple(laws[0].links)
        self.gamma = _gammas(laws, self.links)
        self.idx = _adapted(self.links)
        self.dt = nominal.control_period_s
        self._qr_d = np.zeros((n, 6))

    def torque(self, t: float, q: NDArray, qd: NDArray, ref: Reference, nominal: NominalBatch,
               out: NDArray) -> None:
        self._errors(q, qd, ref)
        s, qr_d, qr_dd = self.s, self._qr_d, self._qr_dd
        np.multiply(self.lam, self._e, out=qr_d)
        qr_d += ref.qd                                            # q̇_r = q̇_d + Λe
        y = self.regs(q, qd, qr_d, qr_dd, nominal)
        np.einsum("nij,nj->ni", y, self.theta_hat, out=out)
        out += self.armature * qr_dd
        out += self.kd * s
        step = np.einsum("nij,ni->nj", y[:, :, self.idx], s)
        step *= self.gamma
        step *= self.dt
        self.theta_hat[:, self.idx] += step

    def signals(self, i: int) -> dict[str, Any]:
        return {"payload_kg": float(self.theta_hat[i, 50]) - float(self.m6_nominal[i]),
                "theta_link6": self.theta_hat[i, 50:60].copy(), "s": self.s[i].copy()}


class _SwitchingCTC:
    """``smc_ctc``: PD-CTC plus ``K·sat(s/φ)`` [N·m], ``s = ė + Λe``."""

    def __init__(self, laws: Sequence[SwitchingCTCLaw], nominal: NominalBatch) -> None:
        self.kp, self.kv, self.lam, self.k, self.phi = (
            _stack(laws, x) for x in ("kp", "kv", "lam", "k", "phi"))
        n = len(laws)
        self.s, self.switching = np.zeros((n, 6)), np.zeros((n, 6))
        self._e, self._de, self._acc = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))

    def torque(self, t: float, q: NDArray, qd: NDArray, ref: Reference, nominal: NominalBatch,
               out: NDArray) -> None:
        s, acc, sw = self.s, self._acc, self.switching
        pd_ctc_acceleration(q, qd, ref, self.kp, self.kv, self.lam, self._e, self._de, acc, s)
        nominal.inverse(acc, out=out)
        np.divide(s, self.phi, out=sw)
        _saturate(sw)
        sw *= self.k
        out += sw

    def signals(self, i: int) -> dict[str, Any]:
        return {"s": self.s[i].copy(), "switching_nm": self.switching[i].copy()}


class _PassivityCTC:
    """``pbc_ctc``: PD-CTC plus ``μ·Ĉ(q, q̇)·s`` (``C·s`` by polarisation)."""

    def __init__(self, laws: Sequence[PassivityCTCLaw], nominal: NominalBatch) -> None:
        self.kp, self.kv, self.lam = (_stack(laws, x) for x in ("kp", "kv", "lam"))
        self.mu = np.array([[law.mu] for law in laws])
        self.any_mu = bool(np.any(self.mu != 0.0))
        n = len(laws)
        self.s = np.zeros((n, 6))
        self._e, self._de, self._acc = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))

    def torque(self, t: float, q: NDArray, qd: NDArray, ref: Reference, nominal: NominalBatch,
               out: NDArray) -> None:
        s = self.s
        pd_ctc_acceleration(q, qd, ref, self.kp, self.kv, self.lam, self._e, self._de,
                            self._acc, s)
        nominal.inverse(self._acc, out=out)
        if self.any_mu:                  # a run with μ = 0 adds 0·C·s = 0, as per run adds none
            out += np.where(self.mu != 0.0, self.mu * nominal.coriolis(s), 0.0)

    def signals(self, i: int) -> dict[str, Any]:
        return {"s": self.s[i].copy()}


class _AdaptiveCTC(_PassivityCTC):
    """``adaptive_ctc``: ``pbc_ctc`` plus ``Y·(â − θ₀)``, ``â`` by the normalised gradient
    ``âₐ += T·Γ·Yₐᵀ·s / m²`` (``m² = 1 + T·Σ_c γ_c·‖Yₐ[:, c]‖²``) and the projection of each
    adapted link onto ``J ⪰ 0``; ``Y`` of every run by :class:`_Regressors`, the projection
    as :func:`~pumactl.controllers.passivity.project_consistent` on all runs at once (one
    ``eigh`` of (n, 4, 4) per link)."""

    def __init__(self, laws: Sequence[AdaptiveCTCLaw], nominal: NominalBatch) -> None:
        super().__init__(laws, nominal)
        n = len(laws)
        self.regs = _Regressors(nominal)
        self.theta0 = self.regs.theta
        self.theta_hat = self.theta0.copy()
        self.links = tuple(laws[0].links)
        self.project = bool(laws[0].project)
        self.idx = _adapted(self.links)
        self.gamma = _gammas(laws, self.links)
        self.adapts = self.gamma.max(axis=1) != 0.0     # Γ = 0: pbc_ctc exactly, as per run
        self.any_adapts = bool(self.adapts.any())
        self.dt = nominal.control_period_s
        self._qr_d, self._qr_dd = np.zeros((n, 6)), np.zeros((n, 6))

    def torque(self, t: float, q: NDArray, qd: NDArray, ref: Reference, nominal: NominalBatch,
               out: NDArray) -> None:
        super().torque(t, q, qd, ref, nominal, out)
        if not self.any_adapts:
            return
        qr_d, qr_dd, s, dt = self._qr_d, self._qr_dd, self.s, self.dt
        np.multiply(self.lam, self._e, out=qr_d)
        qr_d += ref.qd                                            # q̇_r = q̇_d + Λe
        np.multiply(self.lam, self._de, out=qr_dd)
        qr_dd += ref.qdd                                          # q̈_r = q̈_d + Λė
        y = self.regs(q, qd, qr_d, qr_dd, nominal)
        corr = np.einsum("nij,nj->ni", y, self.theta_hat - self.theta0)
        ya = y[:, :, self.idx]
        out += np.where(self.adapts[:, None], corr, 0.0)
        m2 = 1.0 + dt * np.einsum("nc,nc->n", np.einsum("nic,nic->nc", ya, ya), self.gamma)
        step = np.einsum("nij,ni->nj", ya, s)
        step *= self.gamma
        step *= (dt / m2)[:, None]
        step[~self.adapts] = 0.0
        theta = self.theta_hat
        theta[:, self.idx] += step
        if self.project:
            for j in self.links:
                blk = slice(N_LINK_PARAMS * (j - 1), N_LINK_PARAMS * j)
                theta[:, blk] = project_consistent_batch(theta[:, blk], self.adapts)

    def signals(self, i: int) -> dict[str, Any]:
        return {"payload_kg": float(self.theta_hat[i, 50] - self.theta0[i, 50]),
                "theta_link6": self.theta_hat[i, 50:60].copy(), "s": self.s[i].copy()}


def _same(law: Any) -> Hashable:
    return ()


def _links(law: SlotineLiLaw) -> Hashable:
    return tuple(law.links)


def _observer_input(law: DisturbanceObserverLaw) -> Hashable:
    return law.observer_input


def _adaptive_ctc_key(law: AdaptiveCTCLaw) -> Hashable:
    return (tuple(law.links), law.project)


BUILTIN_FORMS: dict[type, tuple[Callable[[Any], Hashable], Callable[..., Any]]] = {
    PDGravityLaw: (_same, _PDGravity),
    SlidingModeLaw: (_same, _SlidingMode),
    OperationalSpaceLaw: (_same, _OperationalSpace),
    CartesianPDLaw: (_same, _CartesianPD),
    PassivityBasedLaw: (_same, _PassivityBased),
    DisturbanceObserverLaw: (_observer_input, _DisturbanceObserver),
    SlotineLiLaw: (_links, _SlotineLi),
    SwitchingCTCLaw: (_same, _SwitchingCTC),
    PassivityCTCLaw: (_same, _PassivityCTC),
    AdaptiveCTCLaw: (_adaptive_ctc_key, _AdaptiveCTC),
}
"""``{law class: (batch key of a law, batched form class)}`` of the built-in torque laws."""


def builtin_form(law: TorqueLaw) -> tuple[Hashable, Callable[..., Any]] | None:
    """``(key, form)`` if ``law``'s exact class is a built-in law with a batched form."""
    hit = BUILTIN_FORMS.get(type(law))
    if hit is None:
        return None
    return hit[0](law), hit[1]


def per_run_reference(law: TorqueLaw) -> bool:
    """Whether ``law``'s built-in batched form takes one reference per run in one call
    (``ref.q``, ``ref.qd``, ``ref.qdd`` of shape (n, 6) instead of (6,)), so that runs of
    different moves share it: every joint-space form, which reads the reference only in
    elementwise operations (``e = q_d − q``, ``q̈_d + …``; the same numbers whether a row
    is broadcast or given per run). ``osc`` and ``cpd`` evaluate the reference's flange
    pose and Jacobian once per distinct nominal model, and a plugin's form is written for
    one reference: their runs share a call only when they follow one reference."""
    hit = BUILTIN_FORMS.get(type(law))
    return hit is not None and not issubclass(hit[1], _TaskSpace)
