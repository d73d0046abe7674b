"""One damping rule for every law: the closed loop linearised numerically.

The damping bound of :mod:`pumactl.constraints` (ζ ≥ 0.3) needs a ζ for every law of a
study, not only for the computed-torque laws whose small-signal loop has a closed form. Here
the closed loop is linearised as a black box:

* **the loop**: the law (built from the registry; an outer-loop law runs inside computed
  torque) and the **nominal plant** ``M(q)·q̈ + n(q, q̇) = τ`` (the paper's arm, no payload,
  no disturbance, ideal hardware), following the move ``q0 → qf`` (``jtraj``, ``duration_s``)
  exactly;
* **its state**: ``x = (q, q̇)`` [rad, rad/s] and the law's own states: every float
  ``ndarray`` attribute of the law (and of an outer-loop law inside it) of at most
  :data:`MAX_STATE_SIZE` entries that one control step changes and that the loop reads
  (integrators, an observer's integral). Attributes the step leaves alone (gains, an initial
  momentum) are constants; buffers the step overwrites before it reads them are not states;
  a state that nothing else reads (an observer's integral at gain 0) is dropped; attributes
  a law names in its class attribute ``held_states`` (the adaptive law's estimate
  ``theta_hat``) are held at their values, as the issue's rule asks (put back after every
  evaluation of the loop);
* **the points**: the law is run along the exact reference from its reset (so its states are
  what the nominal loop gives them) to :data:`POINTS` (fractions of the move: its start, a
  quarter and the middle), and at each point the continuous right-hand side
  ``ẋ = q̇, q̈ = M⁻¹(τ − n)``, ``σ̇ = (σ_{k+1} − σ_k)/T`` is differentiated by central
  differences (the reference frozen at that sample), less the columns of the law's
  constants, which no part of the rule reads (see :func:`_jacobian`);
* **the period**: a law's discrete step depends on its control period ``T`` (PID updates its
  integral before it uses it: ``Kp + Ki·T`` in place of ``Kp``). The Jacobian is taken at
  ``T`` and ``T/2`` (the latter at the states the ``T`` loop reached) and extrapolated to
  ``T → 0`` (``2·J(T/2) − J(T)``, exact for the explicit-Euler updates of pumactl's laws),
  so that the numeric ζ is the continuous loop's;
  so that the numeric ζ is the continuous loop's;
* **ζ** = the least ``−Re(s)/|s|`` over the eigenvalues ``s`` of the Jacobian at every point
  (1 for real stable poles, negative for an unstable loop; poles with ``|s|`` below
  :data:`ZERO_POLE` rad/s are left out, as the closed form leaves out roots at 0).

For PD-CTC and PID-CTC the loop is ``ë + Kv·ė + Kp·e = 0`` (``e⃛ + Kv·ë + Kp·ė + Ki·e = 0``)
per joint, and the numeric ζ equals the closed form of :func:`pumactl.constraints.loop_damping`
to 1e-6 (tested); the disturbance observer at gain 0 gives PD-CTC's ζ (tested).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pumactl.config import DEFAULT_DT_S, DEFAULT_DURATION_S
from pumactl.controllers.base import OuterLoopLaw
from pumactl.controllers.ctc import as_torque_law
from pumactl.controllers.registry import get_controller
from pumactl.controllers.torque import NominalModel, Reference
from pumactl.model import load_model
from pumactl.params import Q_GOAL_RAD, Q_ZERO_RAD
from pumactl.trajectory import jtraj

__all__ = ["MAX_STATE_SIZE", "POINTS", "ZERO_POLE", "closed_loop_damping"]

POINTS: tuple[float, ...] = (0.0, 0.25, 0.5)
"""Where the loop is linearised, as fractions of the move's duration: its start, a quarter
(accelerating) and the middle (fastest)."""
MAX_STATE_SIZE = 64
"""Largest ``ndarray`` attribute taken as a candidate law state (larger ones, a fuzzy lookup
table, are constants of the law)."""
ZERO_POLE = 1e-6
"""Poles with ``|s|`` below this [rad/s] are left out of ζ (a free integrator)."""
_H_X = 1e-7
"""Central-difference step of the plant state [rad, rad/s]."""
_H_SIGMA = 1e-6
"""Central-difference step of a law state (relative to its magnitude, at least absolute)."""


def _laws(law: Any) -> Iterator[Any]:
    yield law
    inner = getattr(law, "law", None)
    if isinstance(inner, OuterLoopLaw):
        yield inner


def _held(law: Any) -> list[tuple[Any, str]]:
    """``(owner, attribute)`` of the float ndarrays the law (and its outer-loop law) names in
    ``held_states``."""
    return [(obj, name) for obj in _laws(law)
            for name in (getattr(type(obj), "held_states", ()) or ())
            if isinstance(getattr(obj, name, None), np.ndarray)]


def _candidates(law: Any) -> list[tuple[Any, str]]:
    """``(owner, attribute)`` of every float ndarray of at most :data:`MAX_STATE_SIZE`
    entries on the law (and its outer-loop law), less those it holds."""
    out = []
    for obj in _laws(law):
        held = set(getattr(type(obj), "held_states", ()) or ())
        for name, value in sorted(vars(obj).items()):
            if name in held or not isinstance(value, np.ndarray):
                continue
            if value.dtype.kind == "f" and 0 < value.size <= MAX_STATE_SIZE:
                out.append((obj, name))
    return out


class _Loop:
    """One law on the nominal plant at one control period: the discrete law map
    ``(x, σ) ↦ (τ, σ')`` and the plant's acceleration."""

    def __init__(self, controller: str, params: Mapping[str, Any], period_s: float,
                 mjmodel: Any) -> None:
        self.law = as_torque_law(get_controller(controller).make(**dict(params)))
        self.model = NominalModel(mjmodel, control_period_s=period_s)
        self.plant = NominalModel(mjmodel, control_period_s=period_s)
        self.period_s = period_s
        self.law.reset(self.model)
        self.tau = np.zeros(6)
        self.slots: list[tuple[Any, str]] = []

    def step(self, t: float, q: NDArray, qd: NDArray, ref: tuple[NDArray, NDArray, NDArray]
             ) -> NDArray[np.float64]:
        """One control step of the law (its states advance); the torque [N·m]."""
        r = Reference(*(np.array(a, dtype=np.float64) for a in ref), t=t)
        out = self.law.torque(t, np.array(q, dtype=np.float64),
                              np.array(qd, dtype=np.float64), r, self.model, self.tau)
        if out is not None and out is not self.tau:
            self.tau[:] = np.asarray(out, dtype=np.float64)
        return self.tau.copy()

    def freeze(self) -> None:
        """Fix the candidate states (after a first step: a law may create them then)."""
        self.slots = _candidates(self.law)

    def sigma(self) -> NDArray[np.float64]:
        if not self.slots:
            return np.zeros(0)
        return np.concatenate([np.array(getattr(o, n), dtype=np.float64).ravel()
                               for o, n in self.slots])

    def set_sigma(self, sigma: NDArray[np.float64]) -> None:
        i = 0
        for o, n in self.slots:
            a = getattr(o, n)
            a[...] = sigma[i:i + a.size].reshape(a.shape)
            i += a.size

    def map(self, t: float, x: NDArray, sigma: NDArray, ref: Any
            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(ẋ, σ')`` from ``(x, σ)``; the law's states, and those it holds, are restored
        afterwards (a held estimate the step moves would otherwise drift from one
        evaluation of a Jacobian to the next, and the Jacobian depend on their order)."""
        saved = self.sigma()
        held = [(o, n, np.array(getattr(o, n), copy=True)) for o, n in _held(self.law)]
        self.set_sigma(sigma)
        q, qd = x[:6], x[6:]
        tau = self.step(t, q, qd, ref)
        new = self.sigma()
        self.set_sigma(saved)
        for o, n, value in held:
            setattr(o, n, value)
        qdd = np.linalg.solve(self.plant.M(q), tau - self.plant.bias(q, qd))
        return np.concatenate([qd, qdd]), new


def _jacobian(loop: _Loop, t: float, x: NDArray, ref: Any) -> NDArray[np.float64]:
    """``∂(ẋ, σ')/∂(x, σ)`` by central differences: the (12 + m, 12 + m) matrix whose
    state rows are ``σ'`` (not yet a rate).

    A law's constants (gains, a lookup table's entries: candidates the step leaves exactly
    as they were, :func:`_constants`) get the identity row, and their columns are not
    computed (zero): :func:`_kept_states` drops a state whose row is the identity, and
    reads a column only of a state it keeps. Should a changing state's row be the identity
    on the computed columns, the constants' columns are computed too, as that state may be
    driven by a constant alone."""
    sigma = loop.sigma()
    z = np.concatenate([x, sigma])
    n = z.size
    steps = np.concatenate([np.full(12, _H_X),
                            _H_SIGMA * np.maximum(np.abs(sigma), 1.0)])
    constant = np.concatenate([np.zeros(12, dtype=bool),
                               _constants(loop, t, z, steps, ref)])
    jac = np.zeros((n, n))

    def column(i: int) -> None:
        zp, zm = z.copy(), z.copy()
        zp[i] += steps[i]
        zm[i] -= steps[i]
        fp = np.concatenate(loop.map(t, zp[:12], zp[12:], ref))
        fm = np.concatenate(loop.map(t, zm[:12], zm[12:], ref))
        jac[:, i] = (fp - fm) / (2.0 * steps[i])

    for i in np.flatnonzero(~constant):
        column(int(i))
    changing = np.flatnonzero(~constant[12:]) + 12
    eye = np.eye(n)
    if any(np.max(np.abs(jac[i] - eye[i])) <= _IDENTITY_TOL for i in changing):
        for i in np.flatnonzero(constant):
            column(int(i))
    jac[constant] = eye[constant]
    return jac


def _constants(loop: _Loop, t: float, z: NDArray[np.float64], steps: NDArray[np.float64],
               ref: Any) -> NDArray[np.bool_]:
    """Which law states one step leaves exactly as they were, at two points about ``z``
    (every coordinate moved by its step, the signs drawn once, then all flipped: a state
    with a kink at ``z``, an integral of ``max(0, e)`` at ``e = 0``, moves at one of them)."""
    sign = np.where(np.random.default_rng(0).random(z.size) < 0.5, -1.0, 1.0)
    same = np.ones(z.size - 12, dtype=bool)
    for d in (sign, -sign):
        zd = z + d * steps
        _, new = loop.map(t, zd[:12], zd[12:], ref)
        same &= new == zd[12:]
    return same


_IDENTITY_TOL = 1e-7
"""A law state's ``σ'`` row within this of the identity: the step does not change it."""


def _kept_states(jac: NDArray[np.float64], tol: float = _IDENTITY_TOL) -> list[int]:
    """The law states that are states of the loop: changed by the step (``σ'`` not ``σ``
    alone) and read by the plant or by another kept state, pruned to a fixed point."""
    m = jac.shape[0] - 12
    keep = []
    for i in range(m):
        row = jac[12 + i].copy()
        row[12 + i] -= 1.0
        if np.max(np.abs(row)) > tol:  # not a constant
            keep.append(i)
    while True:
        rows = list(range(12)) + [12 + j for j in keep]
        dropped = []
        for i in keep:
            col = jac[rows, 12 + i].copy()
            col[rows.index(12 + i)] = 0.0  # what it does to itself does not count
            if np.max(np.abs(col)) <= tol:
                dropped.append(i)
        if not dropped:
            return keep
        keep = [i for i in keep if i not in dropped]


def _rate_matrix(jac: NDArray[np.float64], keep: list[int], period_s: float
                 ) -> NDArray[np.float64]:
    """The continuous Jacobian on ``x`` and the kept states: ``σ̇ = (σ' − σ)/T``."""
    idx = list(range(12)) + [12 + i for i in keep]
    a = jac[np.ix_(idx, idx)].copy()
    for r in range(12, len(idx)):
        a[r] /= period_s
        a[r, r] -= 1.0 / period_s
    return a


def _zeta(poles: NDArray[np.complex128]) -> float:
    s = poles[np.abs(poles) > ZERO_POLE]
    if s.size == 0:
        return 0.0
    return float(np.min(-s.real / np.abs(s)))


def closed_loop_damping(controller: str, params: Mapping[str, Any] | None = None, *,
                        duration_s: float = DEFAULT_DURATION_S,
                        control_period_s: float = DEFAULT_DT_S,
                        points: tuple[float, ...] = POINTS) -> dict[str, Any]:
    """The damping ratio of ``controller`` with ``params`` on the nominal plant (see the
    module): ``{"zeta": the least over the points, "zeta_per_point": [...], "points_s":
    times [s], "law_states": names of the law states kept, "poles": the poles [rad/s] at
    the point of the least ζ (real and imaginary parts)}``.

    Raises:
        ValueError: an unknown controller, bad parameters, or ``points`` outside [0, 1].
    """
    if not points or any(not (0.0 <= p <= 1.0) for p in points):
        raise ValueError(f"points must be fractions of the move in [0, 1], got {points!r}")
    params = dict(params or {})
    mjmodel = load_model(scene=False, visual=False)
    # the first sample at which the law has stepped once (its states exist): step 1
    times = sorted({max(1, round(p * duration_s / control_period_s)) for p in points})
    per_point: list[float] = []
    worst: tuple[float, NDArray[np.complex128]] | None = None
    names: list[str] = []
    loops = [_Loop(controller, params, control_period_s / k, mjmodel) for k in (1, 2)]
    refs = []
    for loop in loops:
        t_s = np.linspace(0.0, duration_s, round(duration_s / loop.period_s) + 1)
        refs.append(jtraj(Q_ZERO_RAD, Q_GOAL_RAD, t_s))
    jacs: list[dict[int, NDArray[np.float64]]] = [{}, {}]
    done = [0, 0]  # the next sample each loop's law steps at
    keep: list[int] | None = None
    for i in times:
        for k, loop in enumerate(loops):
            qr, qdr, qddr = refs[k]
            target = i * (k + 1)
            # the T loop walks the path (its states become the nominal loop's); a law whose
            # states are none of the loop's at the first point (gains, buffers) needs no
            # walk to the later ones, only a step at the sample before; the T/2 loop takes
            # the T loop's states (an O(T) difference of the operating point)
            walk = range(done[k], target) if k == 0 and (keep is None or keep) else \
                range(max(target - 1, 0), target)
            for step in walk:
                loop.step(step * loop.period_s, qr[step], qdr[step],
                          (qr[step], qdr[step], qddr[step]))
                if not loop.slots:
                    loop.freeze()  # after its first step: a law may create its states then
            done[k] = target
            if k == 1:
                loop.set_sigma(loops[0].sigma())
            x = np.concatenate([qr[target], qdr[target]])
            jacs[k][i] = _jacobian(loop, target * loop.period_s, x,
                                   (qr[target], qdr[target], qddr[target]))
        if keep is None:
            keep = _kept_states(jacs[0][i])
    for i in times:
        j1, j2 = jacs[0][i], jacs[1][i]
        keep = _kept_states(j1)
        a = 2.0 * _rate_matrix(j2, keep, loops[1].period_s) \
            - _rate_matrix(j1, keep, loops[0].period_s)
        poles = np.linalg.eigvals(a)
        z = _zeta(poles)
        per_point.append(z)
        if worst is None or z < worst[0]:
            worst = (z, poles)
            names = _state_names(loops[0].slots, keep)
    assert worst is not None
    return {"zeta": float(min(per_point)), "zeta_per_point": per_point,
            "points_s": [i * control_period_s for i in times], "law_states": names,
            "poles": [[float(p.real), float(p.imag)] for p in worst[1]]}


def _state_names(slots: list[tuple[Any, str]], keep: list[int]) -> list[str]:
    flat = [f"{n}[{j}]" for o, n in slots for j in range(np.asarray(getattr(o, n)).size)]
    return [flat[i] for i in keep]
