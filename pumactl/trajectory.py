"""Quintic joint-space trajectories: Corke's ``jtraj`` and a scalar-time evaluator.

Conventions:
    * ``jtraj(q0, qf, t)`` follows Peter Corke's Robotics Toolbox (``jtraj.m``) exactly. If
      ``t`` is an integer ``n`` the trajectory runs over *normalised* time
      ``s = linspace(0, 1, n)`` with ``tscal = 1``: velocities are per unit of normalised time
      [rad] and accelerations per unit normalised time squared [rad]. If ``t`` is an array of
      times [s], ``tscal = max(t)``, ``s = t / tscal``, and the velocities and accelerations
      are in rad/s and rad/s².
    * The polynomial is ``q(s) = A s⁵ + B s⁴ + C s³ + E s + F`` with
      ``A = 6Δ − 3(qd1 + qd0)·tscal``, ``B = −15Δ + (8 qd0 + 7 qd1)·tscal``,
      ``C = 10Δ − (6 qd0 + 4 qd1)·tscal``, ``E = qd0·tscal``, ``F = q0`` and ``Δ = qf − q0``;
      ``qd = (5A s⁴ + 4B s³ + 3C s² + E)/tscal``, ``qdd = (20A s³ + 12B s² + 6C s)/tscal²``.
      With the default zero boundary velocities this is ``q0 + Δ·(6s⁵ − 15s⁴ + 10s³)``, whose
      peak velocity is ``1.875·Δ`` and peak acceleration ``(10/√3)·Δ ≈ 5.7735·Δ`` per unit
      normalised time.
    * Joint vectors may have any length ``m ≥ 1`` (six for the PUMA), as long as ``q0``,
      ``qf``, ``qd0`` and ``qd1`` all have the same length. Outputs have shape ``(n, m)``.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import finite_float, short_repr

__all__ = ["QuinticTrajectory", "jtraj"]


def _joint_vector(name: str, value: ArrayLike, m: int | None = None) -> NDArray[np.float64]:
    """A finite 1-D float array (of length ``m`` if given), or ``ValueError`` naming ``name``."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 1-D sequence of numbers, "
                         f"got {short_repr(value)}") from None
    expected = f"have shape ({m},)" if m is not None else "be a non-empty 1-D array"
    if arr.ndim != 1 or arr.size == 0 or (m is not None and arr.shape != (m,)):
        raise ValueError(f"{name} must {expected}, got shape {arr.shape}: {short_repr(value)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _times(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """Validate an array of sample times [s]: 1-D, ≥ 2 entries, finite, ≥ 0, increasing."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be an integer sample count or a 1-D array of times, got "
            f"{short_repr(value)}"
        ) from None
    if arr.ndim != 1 or arr.size < 2:
        raise ValueError(
            f"{name} as an array of times must be 1-D with at least 2 entries, got shape "
            f"{arr.shape}: {short_repr(value)}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {short_repr(arr.tolist())}")
    if arr[0] < 0.0:
        raise ValueError(f"{name} must start at a time >= 0, got {name}[0] = {arr[0]}")
    if np.any(np.diff(arr) <= 0.0):
        k = int(np.argmax(np.diff(arr) <= 0.0))
        raise ValueError(
            f"{name} must be strictly increasing, got {name}[{k}] = {arr[k]} followed by "
            f"{arr[k + 1]}"
        )
    if arr[-1] <= 0.0:  # pragma: no cover - implied by the two checks above
        raise ValueError(f"{name}[-1] must be > 0, got {arr[-1]}")
    return arr


def jtraj(
    q0: ArrayLike,
    qf: ArrayLike,
    t: int | ArrayLike,
    qd0: ArrayLike | None = None,
    qd1: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Quintic joint trajectory from ``q0`` to ``qf``, exactly as Corke's ``jtraj``.

    Args:
        q0: start configuration [rad], shape (m,).
        qf: final configuration [rad], shape (m,).
        t: either an integer number of samples ``n ≥ 2`` (normalised time
            ``s = linspace(0, 1, n)``, ``tscal = 1``), or a 1-D array of at least two sample
            times [s], finite, ``≥ 0`` and strictly increasing (``tscal = t[-1]``,
            ``s = t / tscal``). A non-integer scalar is rejected: for a move of duration
            ``T`` pass ``np.linspace(0, T, n)``.
        qd0: initial velocity, shape (m,); default zero. Units are rad/s for an array ``t``
            and rad per unit normalised time for an integer ``t``.
        qd1: final velocity, same shape and units as ``qd0``; default zero.

    Returns:
        ``(q, qd, qdd)``, each of shape (n, m): positions [rad], velocities and accelerations
        (rad/s and rad/s² for an array ``t``; per unit normalised time for an integer ``t``).

    Raises:
        ValueError: naming the argument, if any input is malformed.
    """
    q0a = _joint_vector("q0", q0)
    m = q0a.shape[0]
    qfa = _joint_vector("qf", qf, m)
    v0 = np.zeros(m) if qd0 is None else _joint_vector("qd0", qd0, m)
    v1 = np.zeros(m) if qd1 is None else _joint_vector("qd1", qd1, m)

    if isinstance(t, bool):
        raise ValueError(f"t must be an integer sample count >= 2 or an array of times, got {t!r}")
    if isinstance(t, numbers.Integral):
        n = int(t)
        if n < 2:
            raise ValueError(f"t as a sample count must be an integer >= 2, got {n}")
        tscal = 1.0
        s = np.linspace(0.0, 1.0, n)
    else:
        if np.ndim(t) == 0:
            raise ValueError(
                f"t must be an integer sample count >= 2 or a 1-D array of times [s], got the "
                f"scalar {short_repr(t)} (for a duration T use np.linspace(0, T, n))"
            )
        tv = _times("t", t)
        tscal = float(tv[-1])
        s = tv / tscal

    dq = qfa - q0a
    a = 6.0 * dq - 3.0 * (v1 + v0) * tscal
    b = -15.0 * dq + (8.0 * v0 + 7.0 * v1) * tscal
    c = 10.0 * dq - (6.0 * v0 + 4.0 * v1) * tscal
    e = v0 * tscal
    f = q0a

    # Evaluated joint-major, (m, n) with time along the contiguous axis (so every NumPy loop
    # runs over n, not over m = 6: ~4x faster for long runs), then handed back (n, m)
    # C-contiguous; each element goes through the same operations in the same order.
    sc = s[None, :]
    a, b, c, e, f = (v[:, None] for v in (a, b, c, e, f))
    q = (((a * sc + b) * sc + c) * sc * sc + e) * sc + f
    qd = (((5.0 * a * sc + 4.0 * b) * sc + 3.0 * c) * sc * sc + e) / tscal
    qdd = (((20.0 * a * sc + 12.0 * b) * sc + 6.0 * c) * sc) / tscal**2
    return (np.ascontiguousarray(q.T), np.ascontiguousarray(qd.T),
            np.ascontiguousarray(qdd.T))


class QuinticTrajectory:
    """A rest-to-rest quintic move, evaluated cheaply at one time for a simulation loop.

    ``q(t) = q0 + (qf − q0)·(6s⁵ − 15s⁴ + 10s³)`` with ``s = t / duration_s``: the same curve
    as ``jtraj(q0, qf, times)`` for any times ending at ``duration_s``, with zero velocity and
    acceleration at both ends. Time conventions:

    * ``0 ≤ t ≤ duration_s``: the quintic; velocities in rad/s, accelerations in rad/s².
    * ``t > duration_s``: holds ``qf`` with zero velocity and acceleration.
    * ``t < 0`` (or a non-finite ``t``): raises ``ValueError`` — a negative time in a
      simulation loop is a bug, not a request to wait at ``q0``.

    Args:
        q0: start configuration [rad], shape (m,) (any length m ≥ 1; six for the PUMA).
        qf: final configuration [rad], same shape.
        duration_s: duration of the move [s], finite and > 0.
    """

    __slots__ = ("_q0", "_qf", "_dq", "_duration", "_inv_t", "_inv_t2", "_m")

    def __init__(self, q0: ArrayLike, qf: ArrayLike, duration_s: float) -> None:
        self._q0 = _joint_vector("q0", q0)
        self._m = self._q0.shape[0]
        self._qf = _joint_vector("qf", qf, self._m)
        self._duration = finite_float("duration_s", duration_s, positive=True)
        self._dq = self._qf - self._q0
        self._inv_t = 1.0 / self._duration
        self._inv_t2 = self._inv_t * self._inv_t
        self._q0.setflags(write=False)
        self._qf.setflags(write=False)
        self._dq.setflags(write=False)

    @property
    def q0(self) -> NDArray[np.float64]:
        """Start configuration [rad] (read-only array)."""
        return self._q0

    @property
    def qf(self) -> NDArray[np.float64]:
        """Final configuration [rad] (read-only array)."""
        return self._qf

    @property
    def duration_s(self) -> float:
        """Duration of the move [s]."""
        return self._duration

    def __repr__(self) -> str:
        return (
            f"QuinticTrajectory(q0={self._q0.tolist()}, qf={self._qf.tolist()}, "
            f"duration_s={self._duration})"
        )

    def _scalars(self, t: float) -> tuple[float, float, float]:
        """The normalised profile ``(p, ṗ, p̈)`` at time ``t`` (time derivatives, 1/s, 1/s²)."""
        if not (t >= 0.0) or math.isinf(t):  # also rejects NaN
            raise ValueError(f"t must be a finite time >= 0 [s], got {t!r}")
        if t >= self._duration:
            return 1.0, 0.0, 0.0
        s = t * self._inv_t
        s2 = s * s
        p = s2 * s * (10.0 + s * (-15.0 + 6.0 * s))
        dp = s2 * (30.0 + s * (-60.0 + 30.0 * s)) * self._inv_t
        ddp = s * (60.0 + s * (-180.0 + 120.0 * s)) * self._inv_t2
        return p, dp, ddp

    def sample(
        self,
        t: float,
        q_out: NDArray[np.float64],
        qd_out: NDArray[np.float64],
        qdd_out: NDArray[np.float64],
    ) -> None:
        """Write the desired state at time ``t`` [s] into preallocated arrays (no allocation).

        Args:
            t: time since the start of the move [s], finite and ``≥ 0``.
            q_out: receives the position [rad], float64 array of shape (m,).
            qd_out: receives the velocity [rad/s], shape (m,).
            qdd_out: receives the acceleration [rad/s²], shape (m,).

        Raises:
            ValueError: if ``t`` is negative or not finite.
        """
        p, dp, ddp = self._scalars(float(t))
        np.multiply(self._dq, p, out=q_out)
        q_out += self._q0
        np.multiply(self._dq, dp, out=qd_out)
        np.multiply(self._dq, ddp, out=qdd_out)

    def sample_many(
        self, times: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Evaluate the move at many times at once.

        Args:
            times: sample times [s], scalar or 1-D, finite and ``≥ 0`` (any order; times past
                ``duration_s`` hold ``qf``).

        Returns:
            ``(q, qd, qdd)``, each of shape (len(times), m) [rad, rad/s, rad/s²].

        Raises:
            ValueError: if ``times`` is not a finite, non-negative scalar or 1-D array.
        """
        try:
            tv = np.array(times, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"times must be a 1-D array of numbers, "
                             f"got {short_repr(times)}") from None
        if tv.ndim == 0:
            tv = tv.reshape(1)
        if tv.ndim != 1:
            raise ValueError(f"times must be a scalar or 1-D, got shape {tv.shape}")
        if not np.all(np.isfinite(tv)):
            raise ValueError(f"times must be finite, got {short_repr(tv.tolist())}")
        if np.any(tv < 0.0):
            raise ValueError(f"times must be >= 0 [s], got min(times) = {tv.min()}")
        s = np.minimum(tv * self._inv_t, 1.0)
        done = tv >= self._duration
        s2 = s * s
        p = s2 * s * (10.0 + s * (-15.0 + 6.0 * s))
        dp = s2 * (30.0 + s * (-60.0 + 30.0 * s)) * self._inv_t
        ddp = s * (60.0 + s * (-180.0 + 120.0 * s)) * self._inv_t2
        p[done] = 1.0
        dp[done] = 0.0
        ddp[done] = 0.0
        q = self._q0 + p[:, None] * self._dq
        qd = dp[:, None] * self._dq
        qdd = ddp[:, None] * self._dq
        return q, qd, qdd
