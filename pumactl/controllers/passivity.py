"""Passivity-based and adaptive control in forms with an independent stiffness, which contain
PD-CTC.

Sources: J.-J. E. Slotine and W. Li, "On the adaptive control of robot manipulators", IJRR
6(3):49-59, 1987, and *Applied Nonlinear Control*, 1991, §9.2 (the reference velocity
``q̇_r``, the law ``τ = Y(q, q̇, q̇_r, q̈_r)·â − K_D·s`` and its remarks on adding a
proportional term); B. Paden and R. Panja, "Globally asymptotically stable 'PD+' controller
for robot manipulators", IJC 47(6):1697-1712, 1988 (``C(q, q̇)·q̇_d`` instead of
``C(q, q̇)·q̇``); R. Ortega and M. W. Spong, "Adaptive motion control of rigid robots: a
tutorial", Automatica 25(6):877-888, 1989 (the family); P. M. Wensing, S. Kim and
J.-J. E. Slotine, "Linear matrix inequalities for physically consistent inertial parameter
identification", IEEE RA-L 3(1):60-67, 2018 (the pseudo-inertia ``J ⪰ 0``); P. A. Ioannou
and J. Sun, *Robust Adaptive Control*, 1996, §4.3 and §8.5 (normalised gradient, projection).

Conventions: ``e = q_d − q`` [rad], ``ė = qd_d − qd`` [rad/s], ``Λ`` [1/s] diagonal,

    q̇_r = q̇_d + Λ·e,  q̈_r = q̈_d + Λ·ė,  s = q̇_r − q̇ = ė + Λ·e            [rad/s]

(**sign**: ``s > 0`` when the joint lags; the book's ``s = q̃̇ + Λq̃`` with ``q̃ = q − q_d``
is ``−s`` here).

**Passivity-based law with a stiffness** (``pbc_ctc``, :class:`PassivityCTCLaw`):

    τ = M̂(q)·(q̈_d + K_p·e + K_v·ė) + N̂(q, q̇) + μ·Ĉ(q, q̇)·s                     [N·m]

``Ĉ`` the Christoffel Coriolis matrix of the nominal model (Pinocchio). Since ``N̂`` holds
``Ĉ·q̇``, the last two terms are ``Ĉ·(q̇ + μ·s)``: μ weighs where the Coriolis term is
evaluated, on the measured velocity (computed torque) or on the reference velocity
``q̇_r = q̇ + s`` (passivity-based). Points of the family, each exact:

* ``μ = 0``: **PD-CTC** at any ``K_p``, ``K_v`` (ζ < 1 included) — the nesting point;
* ``μ = 1``, ``K_v = Λ + k_d``, ``K_p = Λ·k_d``: Slotine–Li's passivity-based law with the
  damping scaled by the nominal inertia, ``K_D = M̂(q)·k_d``: the closed loop with an exact
  model is ``M·ṡ + (C + M·k_d)·s = 0`` (poles −Λ, −k_d); other ``K_p`` add the stiffness
  ``M̂(q)·(K_p − Λ·k_d)·e`` Slotine and Li remark on;
* ``μ = 1``, ``Λ = 0``: Paden–Panja's PD+ ``M̂q̈_d + Ĉq̇_d + ĝ + M̂(K_p·e + K_v·ė)`` with
  inertia-scaled gains (Paden–Panja's gains are constant N·m/rad).

μ itself is no textbook parameter: it is the straight line between the two Coriolis choices,
there so that one family holds both. Why the textbook forms cannot hold PD-CTC: PD+ and
Slotine–Li differ from it by ``Ĉ(q, q̇)·ė`` (resp. ``Ĉ·s``), a term quadratic in the
velocities that no linear gain cancels, and by gains in N·m instead of ``M̂(q)``-scaled ones.

**Adaptive law with a stiffness** (``adaptive_ctc``, :class:`AdaptiveCTCLaw`): the law above
plus Slotine–Li's parameter correction,

    τ = [pbc_ctc] + Y(q, q̇, q̇_r, q̈_r)·(â − θ₀)                                   [N·m]
    â̇ = Proj( Γ·Yₐᵀ·s / m² ),   m² = 1 + T·‖Yₐ·Γ^½‖²_F                         (adapted â)

``Y`` the (6, 60) Slotine–Li regressor (:mod:`pumactl.regressor`), ``θ₀`` the nominal
parameters (``â`` starts there), ``Yₐ`` its columns of the adapted links, ``T`` the control
period. At ``Γ = 0`` it is ``pbc_ctc`` exactly (the nesting point), hence PD-CTC at ``μ = 0``.
The update is Slotine–Li's gradient ``Γ·Yᵀ·s``, discretised by explicit Euler and made
practical by two standard devices:

* **normalisation** ``m²``: the explicit-Euler step of a gradient is a contraction only while
  ``T·‖YΓ^½‖² < 2``; dividing by ``m²`` keeps ``T·‖YₐΓ^½‖²/m² < 1`` on any move (a fast move's
  large ``Y`` slows the adaptation instead of blowing it up). On slow moves ``m² ≈ 1``;
* **projection** onto physically consistent parameters after each step: per adapted link the
  pseudo-inertia ``J(θ) = [[½tr(I)·1 − I, h], [hᵀ, m]]`` (``I`` the inertia about the link
  frame's origin, ``h`` the first moment, ``m`` the mass) is projected onto
  ``J ⪰ 0`` (negative eigenvalues set to 0, the Frobenius-nearest such ``J``): mass ≥ 0 and a
  realisable mass distribution (Wensing, Kim and Slotine). A step that keeps ``J``
  consistent is unchanged.

What adapts: the 10 parameters of each link in ``links`` (default link 6, which carries the
load: its mass, first moments and inertia *with* the load), ``"all"`` the 60. ``Γ`` diagonal:
``gamma_m`` [kg²/(N·m·rad)], ``gamma_c`` [(kg·m)²/(N·m·rad)], ``gamma_i``
[(kg·m²)²/(N·m·rad)]. The payload estimate ``â_m6 − m6_nominal`` [kg] is the signal
``payload_kg``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import finite_float, vector
from pumactl.controllers.adaptive import parse_links
from pumactl.controllers.linear import DEFAULT_KP, DEFAULT_KV
from pumactl.controllers.switching import pd_ctc_acceleration
from pumactl.controllers.torque import NominalModel, Reference, TorqueLaw
from pumactl.regressor import N_LINK_PARAMS, regressor_for

__all__ = ["DEFAULT_PC_GAMMA_C", "DEFAULT_PC_GAMMA_I", "DEFAULT_PC_GAMMA_M",
           "DEFAULT_PC_LAMBDA", "DEFAULT_PC_MU", "AdaptiveCTCLaw", "PassivityCTCLaw",
           "project_consistent", "project_consistent_batch", "pseudo_inertia"]

DEFAULT_PC_LAMBDA: float = 10.0
"""Default Λ [1/s]."""
DEFAULT_PC_MU: float = 1.0
"""Default Coriolis weight μ [–]: the passivity-based choice ``Ĉ·q̇_r``."""
DEFAULT_PC_GAMMA_M: float = 50.0
"""Default adaptation gain of the masses [kg²/(N·m·rad)] (``adaptive``'s)."""
DEFAULT_PC_GAMMA_C: float = 5.0
"""Default adaptation gain of the first moments [(kg·m)²/(N·m·rad)]."""
DEFAULT_PC_GAMMA_I: float = 0.5
"""Default adaptation gain of the inertias [(kg·m²)²/(N·m·rad)]."""

_EIG_TOL = 1e-12
"""Eigenvalues of ``J`` above ``−_EIG_TOL`` count as ≥ 0 (link 1's nominal ``J`` has an exact
0, which round-off makes ±1e-17)."""


def pseudo_inertia(theta10: ArrayLike) -> NDArray[np.float64]:
    """The 4×4 pseudo-inertia ``J`` of one link's 10 parameters (``pumactl.regressor``
    order ``m, mcx, mcy, mcz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz``, inertia about the link frame's
    origin): ``J = [[½tr(I)·1 − I, h], [hᵀ, m]]`` [kg·m², kg·m, kg]; ``J ⪰ 0`` exactly when
    the parameters are those of a real mass distribution."""
    m, hx, hy, hz, ixx, ixy, iyy, ixz, iyz, izz = (float(x) for x in np.asarray(theta10))
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    out = np.empty((4, 4))
    out[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    out[:3, 3] = out[3, :3] = (hx, hy, hz)
    out[3, 3] = m
    return out


def _params_of(j: NDArray[np.float64]) -> NDArray[np.float64]:
    """The inverse of :func:`pseudo_inertia`: ``I = tr(Σ)·1 − Σ`` with ``Σ = J[:3, :3]``."""
    sigma = j[:3, :3]
    inertia = np.trace(sigma) * np.eye(3) - sigma
    return np.array([j[3, 3], j[0, 3], j[1, 3], j[2, 3], inertia[0, 0], inertia[0, 1],
                     inertia[1, 1], inertia[0, 2], inertia[1, 2], inertia[2, 2]])


def project_consistent(theta10: ArrayLike) -> NDArray[np.float64]:
    """One link's parameters projected onto the physically consistent set: the
    Frobenius-nearest ``J ⪰ 0`` (negative eigenvalues set to 0), so mass ≥ 0 and a realisable
    inertia; returned unchanged (the same values) when already consistent."""
    theta10 = np.asarray(theta10, dtype=np.float64)
    j = pseudo_inertia(theta10)
    w, v = np.linalg.eigh(j)
    if np.all(w >= -_EIG_TOL):
        return theta10.copy()
    return _params_of((v * np.maximum(w, 0.0)) @ v.T)


_OFF_DIAGONAL = np.array([5, 7, 8])       # I_xy, I_xz, I_yz in a link's 10 parameters
_DIAGONAL = np.array([4, 6, 9])           # I_xx, I_yy, I_zz
_J_FROM_EXT = np.array([7, 4, 5, 1,       # J row by row from (m, h, −I_xy, −I_xz, −I_yz,
                        4, 8, 6, 2,       # ½tr − I_xx, ½tr − I_yy, ½tr − I_zz)
                        5, 6, 9, 3,
                        1, 2, 3, 0])


def project_consistent_batch(theta10: NDArray[np.float64],
                             rows: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """:func:`project_consistent` of each of ``theta10``
    (n, 10) (one link's parameters per run), for the ``rows`` selected (default all; the
    others returned as they are): the same operations on (n, 4, 4) pseudo-inertias — one
    ``eigh`` for all, a row whose eigenvalues are all ``≥ −tol`` returned unchanged, the others
    rebuilt from the eigenvalues clipped at 0."""
    out = theta10.copy()
    n = len(theta10)
    # J's distinct entries as pseudo_inertia computes them, then J by one gather
    half = theta10[:, 4] + theta10[:, 6]
    half += theta10[:, 9]
    half *= 0.5                                          # ½·tr(I)
    ext = np.empty((n, 10))
    ext[:, :4] = theta10[:, :4]                          # m, h
    np.negative(theta10[:, _OFF_DIAGONAL], out=ext[:, 4:7])
    np.subtract(half[:, None], theta10[:, _DIAGONAL], out=ext[:, 7:])
    j = ext.take(_J_FROM_EXT, axis=1).reshape(n, 4, 4)
    bad = ~np.isfinite(j).all(axis=(1, 2))
    if bad.any():
        j[bad] = 0.0                   # a diverged run's NaN: eigh would raise; kept as it is
    w, v = np.linalg.eigh(j)
    fix = (w < -_EIG_TOL).any(axis=1) & ~bad
    if rows is not None:
        fix &= rows
    if fix.any():
        vf = v[fix]
        jf = (vf * np.maximum(w[fix], 0.0)[:, None, :]) @ np.swapaxes(vf, 1, 2)
        sigma = jf[:, :3, :3]
        tr = sigma[:, 0, 0] + sigma[:, 1, 1] + sigma[:, 2, 2]
        out[fix] = np.stack((jf[:, 3, 3], jf[:, 0, 3], jf[:, 1, 3], jf[:, 2, 3],
                             tr - sigma[:, 0, 0], -sigma[:, 0, 1], tr - sigma[:, 1, 1],
                             -sigma[:, 0, 2], -sigma[:, 1, 2], tr - sigma[:, 2, 2]), axis=1)
    return out


class PassivityCTCLaw(TorqueLaw):
    """``τ = M̂(q)(q̈_d + K_p·e + K_v·ė) + N̂(q, q̇) + μ·Ĉ(q, q̇)·s`` (see the module).

    Args:
        kp: ``K_p`` [1/s²], scalar or 6 values, ≥ 0.
        kv: ``K_v`` [1/s], scalar or 6 values, ≥ 0.
        lam: ``Λ`` [1/s], scalar or 6 values, ≥ 0.
        mu: the Coriolis weight μ in [0, 1] (0: PD-CTC, 1: passivity-based).

    Raises:
        ValueError: a bad value (names it).
    """

    name = "pbc_ctc"
    label = "Passivity-based (PD-CTC + C·s)"

    def __init__(self, kp: ArrayLike = DEFAULT_KP, kv: ArrayLike = DEFAULT_KV,
                 lam: ArrayLike = DEFAULT_PC_LAMBDA, mu: float = DEFAULT_PC_MU) -> None:
        self.kp = vector("kp", kp, nonnegative=True)
        self.kv = vector("kv", kv, nonnegative=True)
        self.lam = vector("lam", lam, nonnegative=True)
        self.mu = finite_float("mu", mu, nonnegative=True)
        if self.mu > 1.0:
            raise ValueError(f"mu must be in [0, 1], got {mu!r}")
        self.s = np.zeros(6)
        """Last ``s = ė + Λe`` [rad/s]."""
        self._reg: Any = None
        self._e = np.zeros(6)
        self._de = np.zeros(6)
        self._acc = np.zeros(6)

    def reset(self, model: NominalModel) -> None:
        self._reg = regressor_for(model.mjmodel, self._reg)
        self.s[:] = 0.0

    def _ctc(self, q: NDArray[np.float64], qd: NDArray[np.float64], ref: Reference,
             model: NominalModel, out: NDArray[np.float64]) -> None:
        """PD-CTC into ``out`` and ``s`` into :attr:`s` (``e``, ``ė`` left in the buffers)."""
        pd_ctc_acceleration(q, qd, ref, self.kp, self.kv, self.lam, self._e, self._de,
                            self._acc, self.s)
        out[:] = model.inverse(q, qd, self._acc)  # M̂·acc + N̂: PD-CTC

    def torque(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64],
               ref: Reference, model: NominalModel,
               out: NDArray[np.float64]) -> NDArray[np.float64]:
        if self._reg is None or self._reg.source is not model.mjmodel:
            self.reset(model)
        self._ctc(q, qd, ref, model, out)
        if self.mu != 0.0:                        # + μ·Ĉ(q, q̇)·s
            out += self.mu * (self._reg.coriolis(q, qd) @ self.s)
        return out

    def params(self) -> dict[str, Any]:
        return {"kp": self.kp.tolist(), "kv": self.kv.tolist(), "lam": self.lam.tolist(),
                "mu": self.mu}

    def signals(self) -> dict[str, Any]:
        return {"s": self.s.copy()}


class AdaptiveCTCLaw(PassivityCTCLaw):
    """:class:`PassivityCTCLaw` plus ``Y(q, q̇, q̇_r, q̈_r)·(â − θ₀)``, ``â`` by the normalised,
    projected Slotine–Li gradient (see the module).

    Args:
        kp, kv, lam, mu: as :class:`PassivityCTCLaw`.
        gamma_m, gamma_c, gamma_i: adaptation gains of the masses, first moments and inertias
            (≥ 0; all 0: no adaptation, ``pbc_ctc``).
        links: the adapted links (1-based, e.g. ``[6]``) or ``"all"``.
        project: keep ``â`` physically consistent (default ``True``).

    Raises:
        ValueError: a bad value (names it).
    """

    name = "adaptive_ctc"
    label = "Adaptive (PD-CTC + Slotine-Li)"
    held_states = ("theta_hat",)
    """States the numeric damping rule holds (:mod:`pumactl.damping`): the estimate."""

    def __init__(self, kp: ArrayLike = DEFAULT_KP, kv: ArrayLike = DEFAULT_KV,
                 lam: ArrayLike = DEFAULT_PC_LAMBDA, mu: float = DEFAULT_PC_MU,
                 gamma_m: float = DEFAULT_PC_GAMMA_M, gamma_c: float = DEFAULT_PC_GAMMA_C,
                 gamma_i: float = DEFAULT_PC_GAMMA_I, links: Sequence[int] | str = (6,),
                 project: bool = True) -> None:
        super().__init__(kp, kv, lam, mu)
        self.gamma_m = finite_float("gamma_m", gamma_m, nonnegative=True)
        self.gamma_c = finite_float("gamma_c", gamma_c, nonnegative=True)
        self.gamma_i = finite_float("gamma_i", gamma_i, nonnegative=True)
        if not isinstance(project, bool):
            raise ValueError(f"project must be true or false, got {project!r}")
        self.project = project
        self.links: tuple[int, ...] = parse_links(links)
        self.theta_hat: NDArray[np.float64] = np.zeros(60)
        """The current estimate ``â`` (60,) (the nominal ``θ₀`` after :meth:`reset`)."""
        self._theta0: NDArray[np.float64] = np.zeros(60)
        self._idx = np.concatenate([np.arange(N_LINK_PARAMS * (j - 1), N_LINK_PARAMS * j)
                                    for j in self.links])
        per_link = np.array([self.gamma_m] + [self.gamma_c] * 3 + [self.gamma_i] * 6)
        self._gamma = np.tile(per_link, len(self.links))
        self._gamma_max = float(self._gamma.max())
        self._qr_d = np.zeros(6)
        self._qr_dd = np.zeros(6)

    def reset(self, model: NominalModel) -> None:
        """Build (once per nominal model) the regressor; ``â`` = the nominal ``θ₀``."""
        super().reset(model)
        self._theta0 = self._reg.theta.copy()
        self.theta_hat = self._theta0.copy()

    def torque(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64],
               ref: Reference, model: NominalModel,
               out: NDArray[np.float64]) -> NDArray[np.float64]:
        super().torque(t, q, qd, ref, model, out)
        if self._gamma_max == 0.0:               # no adaptation: pbc_ctc exactly
            return out
        reg = self._reg
        np.multiply(self.lam, self._e, out=self._qr_d)
        self._qr_d += ref.qd                      # q̇_r = q̇_d + Λe
        np.multiply(self.lam, self._de, out=self._qr_dd)
        self._qr_dd += ref.qdd                    # q̈_r = q̈_d + Λė
        y = reg.slotine_li(q, qd, self._qr_d, self._qr_dd)
        out += y @ (self.theta_hat - self._theta0)
        ya = y[:, self._idx]
        dt = model.control_period_s
        m2 = 1.0 + dt * float(np.sum(ya * ya, axis=0) @ self._gamma)
        step = ya.T @ self.s
        step *= self._gamma
        step *= dt / m2
        self.theta_hat[self._idx] += step
        if self.project:
            for j in self.links:
                blk = slice(N_LINK_PARAMS * (j - 1), N_LINK_PARAMS * j)
                self.theta_hat[blk] = project_consistent(self.theta_hat[blk])
        return out

    def params(self) -> dict[str, Any]:
        return {**super().params(), "gamma_m": self.gamma_m, "gamma_c": self.gamma_c,
                "gamma_i": self.gamma_i,
                "links": list(self.links) if len(self.links) < 6 else "all",
                "project": self.project}

    def payload_kg(self) -> float:
        """The estimated payload [kg]: link 6's estimated mass minus its nominal one."""
        return float(self.theta_hat[50] - self._theta0[50])

    def info(self) -> dict[str, Any]:
        if self._reg is None:
            return {}
        return {"payload_kg_estimate": self.payload_kg(),
                "theta_link6_estimate": self._reg.link_params(self.theta_hat, 6)}

    def signals(self) -> dict[str, Any]:
        return {"payload_kg": self.payload_kg(), "theta_link6": self.theta_hat[50:60].copy(),
                "s": self.s.copy()}
