"""PD and PID outer-loop laws for computed-torque control.

Conventions (as everywhere in pumactl): ``e = q_d − q`` [rad], ``ė = qd_d − qd`` [rad/s],
``u`` [rad/s²]. With an exact model the closed loop of every joint is
``ë + Kv·ė + Kp·e = 0`` (PD) or ``e⃛ + Kv·ë + Kp·ė + Ki·e = 0`` (PID).

Default gains (the paper gives none):

* ``Kp = 100 s⁻²``, ``Kv = 20 s⁻¹``: natural frequency ωn = 10 rad/s, damping ratio 1
  (critically damped, no overshoot), fast against the 5 s move and slow against the 1 kHz
  control rate (ωn·dt = 0.01).
* ``Ki = 200 s⁻³`` with the same Kp, Kv: the closed-loop poles are −13.8 and
  −3.10 ± 2.21j rad/s (damping ratio 0.81 on the slow pair), so a constant disturbance's
  error decays with a time constant of about 0.32 s and the loop keeps the PD's stiffness.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import vector
from pumactl.controllers.base import BatchedKernel, Kernel, OuterLoopLaw

DEFAULT_KP: float = 100.0
"""Default proportional gain [s⁻²] (ωn = 10 rad/s)."""
DEFAULT_KV: float = 20.0
"""Default derivative gain [s⁻¹] (damping ratio 1 with DEFAULT_KP)."""
DEFAULT_KI: float = 200.0
"""Default integral gain [s⁻³]."""


class PDLaw(OuterLoopLaw):
    """``u = Kp·e + Kv·ė``.

    Args:
        kp: proportional gain [s⁻²], a scalar or one per joint, ≥ 0.
        kv: derivative gain [s⁻¹], a scalar or one per joint, ≥ 0.
    """

    name = "pd"

    def __init__(self, kp: ArrayLike = DEFAULT_KP, kv: ArrayLike = DEFAULT_KV) -> None:
        self.kp = vector("kp", kp, nonnegative=True)
        self.kv = vector("kv", kv, nonnegative=True)
        self._tmp = np.zeros(6)

    def compute(self, e: NDArray[np.float64], de: NDArray[np.float64], dt: float,
                out: NDArray[np.float64]) -> NDArray[np.float64]:
        np.multiply(self.kp, e, out=out)
        np.multiply(self.kv, de, out=self._tmp)
        out += self._tmp
        return out

    def params(self) -> dict[str, list[float]]:
        return {"kp": self.kp.tolist(), "kv": self.kv.tolist()}

    def kernel(self, dt: float) -> Kernel:
        """``u = (Kp, Kv)·(e, ė)`` summed: one multiplication on the stacked buffer."""
        if not self._own_kernel(PDLaw):
            return super().kernel(dt)
        gains = np.stack([self.kp, self.kv])
        g = np.empty((2, 6))
        g_e, g_de = g[0], g[1]
        mul, add = np.multiply, np.add

        def pd(err: NDArray[np.float64], u: NDArray[np.float64]) -> None:
            mul(gains, err, g)
            add(g_e, g_de, u)

        return pd

    # batched form (pumactl.sim.lockstep): same operations on (2, n, 6) / (n, 6) arrays

    def batch_key(self) -> tuple | None:
        """PD laws stack whatever their gains; ``None`` if ``compute`` was replaced."""
        return (PDLaw,) if type(self) is PDLaw and self._own_kernel(PDLaw) else None

    def batched_kernel(self, dt: float, n: int) -> BatchedKernel:
        """The batched kernel of ``n`` copies of this law (see :data:`BatchedKernel`)."""
        return type(self).stacked_kernel([self] * int(n), dt)

    @classmethod
    def stacked_kernel(cls, laws: list, dt: float) -> BatchedKernel:
        """One kernel for ``laws`` (each with its own gains): ``u_i = Kp_i·e_i + Kv_i·ė_i``,
        the same operations as :meth:`kernel` per element (bit-identical per run)."""
        gains = np.ascontiguousarray(np.stack([np.stack([lw.kp for lw in laws]),
                                               np.stack([lw.kv for lw in laws])]))
        g = np.empty_like(gains)
        g_e, g_de = g[0], g[1]
        mul, add = np.multiply, np.add

        def pd(err: NDArray[np.float64], u: NDArray[np.float64]) -> None:
            mul(gains, err, g)
            add(g_e, g_de, u)

        return pd


class PIDLaw(PDLaw):
    """``u = Kp·e + Kv·ė + Ki·∫e dt``, the integral reset at the start of every run.

    Args:
        kp: proportional gain [s⁻²], ≥ 0.
        kv: derivative gain [s⁻¹], ≥ 0.
        ki: integral gain [s⁻³], ≥ 0.
        integral_limit: optional anti-windup clamp on ``|∫e dt|`` per joint [rad·s]
            (``None``: no clamp, the paper's default law). The integral is clamped after
            each update, as the fuzzy PID's is; the tuner tunes the clamp of both integral
            laws alike (registry tunable ``integral_limit``, 1e-4 to 10 rad·s).
    """

    name = "pid"

    def __init__(self, kp: ArrayLike = DEFAULT_KP, kv: ArrayLike = DEFAULT_KV,
                 ki: ArrayLike = DEFAULT_KI, integral_limit: ArrayLike | None = None) -> None:
        super().__init__(kp, kv)
        self.ki = vector("ki", ki, nonnegative=True)
        self.integral_limit = (None if integral_limit is None else
                               vector("integral_limit", integral_limit, positive=True))
        self.integral = np.zeros(6)
        """Running ``∫e dt`` [rad·s]."""

    def reset(self) -> None:
        self.integral[:] = 0.0

    def compute(self, e: NDArray[np.float64], de: NDArray[np.float64], dt: float,
                out: NDArray[np.float64]) -> NDArray[np.float64]:
        np.multiply(e, dt, out=self._tmp)
        self.integral += self._tmp
        if self.integral_limit is not None:
            np.clip(self.integral, -self.integral_limit, self.integral_limit,
                    out=self.integral)
        super().compute(e, de, dt, out)
        np.multiply(self.ki, self.integral, out=self._tmp)
        out += self._tmp
        return out

    def params(self) -> dict[str, list[float]]:
        p = super().params()
        p["ki"] = self.ki.tolist()
        if self.integral_limit is not None:
            p["integral_limit"] = self.integral_limit.tolist()
        return p

    def kernel(self, dt: float) -> Kernel:
        """:meth:`compute` on the stacked buffer, the integral updated in place."""
        if not self._own_kernel(PIDLaw):
            return OuterLoopLaw.kernel(self, dt)
        return _pid_kernel(np.stack([self.kp, self.kv]), self.ki, self.integral,
                           self.integral_limit, dt)

    def batch_key(self) -> tuple | None:
        """PID laws stack whatever their gains and clamps."""
        return (PIDLaw,) if type(self) is PIDLaw and self._own_kernel(PIDLaw) else None

    @classmethod
    def stacked_kernel(cls, laws: list, dt: float) -> BatchedKernel:
        """One kernel for ``laws``: a fresh (n, 6) integral (as after ``reset``), updated
        and clamped as :meth:`kernel` does per run (a run without a clamp has ±inf, which
        ``clip`` leaves exact)."""
        gains = np.ascontiguousarray(np.stack([np.stack([lw.kp for lw in laws]),
                                               np.stack([lw.kv for lw in laws])]))
        return _pid_kernel(gains, np.stack([lw.ki for lw in laws]), np.zeros((len(laws), 6)),
                           stacked_integral_limit(laws), dt)



def stacked_integral_limit(laws: list) -> NDArray[np.float64] | None:
    """The (n, 6) clamps on the integrals of ``laws`` (±inf for a law without one, which
    ``clip`` leaves exact), or ``None`` when no law has one (then nothing is clipped)."""
    if all(lw.integral_limit is None for lw in laws):
        return None
    return np.stack([np.full(6, np.inf) if lw.integral_limit is None else lw.integral_limit
                     for lw in laws])


def _pid_kernel(gains: NDArray[np.float64], ki: NDArray[np.float64],
                integral: NDArray[np.float64], limit: NDArray[np.float64] | None,
                dt: float) -> Kernel:
    """The PID kernel of one run (``gains`` (2, 6), ``integral`` (6,), the law's own) or of
    stacked runs (``gains`` (2, n, 6), ``integral`` (n, 6)): ``∫e += e·dt``, clamped to
    ``±limit`` unless it is ``None``, then ``u = Kp·e + Kv·ė + Ki·∫e``, in the order of
    :meth:`PIDLaw.compute`. ``integral`` is updated in place."""
    g = np.empty_like(gains)
    g_e, g_de = g[0], g[1]
    tmp = np.empty_like(integral)
    clamped = limit is not None
    neg_limit = None if limit is None else -limit
    mul, add, clip = np.multiply, np.add, np.clip

    def pid(err: NDArray[np.float64], u: NDArray[np.float64]) -> None:
        mul(err[0], dt, tmp)
        add(integral, tmp, integral)
        if clamped:
            clip(integral, neg_limit, limit, out=integral)
        mul(gains, err, g)
        add(g_e, g_de, u)
        mul(ki, integral, tmp)
        add(u, tmp, u)

    return pid
