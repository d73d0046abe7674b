"""Computed torque as a torque law: ``tau = M(q)(qdd_d + u) + N(q, qd)``, ``u = law(e, ė)``.

:class:`ComputedTorque` composes the nominal model and an
:class:`~pumactl.controllers.base.OuterLoopLaw`. Each control step it writes the measured
``q``, ``qd`` and the commanded acceleration ``qacc = qdd_d + u`` into the nominal model's
data and calls ``mj_inverse``, whose ``qfrc_inverse`` is exactly ``M(q)·qacc + N(q, qd)``
(``M`` includes the reflected motor inertia ``G²·Jm``; ``N`` gravity, Coriolis/centrifugal
terms and, when the nominal model has them, viscous and Coulomb friction). It never reads or
edits the plant's model.

:meth:`ComputedTorque.step_kernel` is the same computation prebound for the step loops (the
outer-loop law's own ``kernel``, one strided state copy): bit for bit what
:meth:`ComputedTorque.torque` computes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from pumactl.controllers.base import OuterLoopLaw
from pumactl.controllers.torque import NominalModel, Reference, TorqueLaw, take_output
from pumactl.model import state_of

__all__ = ["ComputedTorque", "StepKernel", "as_torque_law", "checked_kernel"]

StepKernel = Callable[[int, NDArray[np.float64], NDArray[np.float64]], None]
"""``kernel(k, meas, tau)``: the torque law's command for sample ``k`` from the measured
``meas = (q, qd)`` ((2, 6) [rad, rad/s]) into ``tau`` (6,) [N·m]; the reference and the
nominal model are bound when the kernel is made."""


class ComputedTorque(TorqueLaw):
    """Computed-torque control around an outer-loop law.

    Args:
        law: the outer-loop law that maps ``(e, ė)`` to ``u`` [rad/s²].
    """

    def __init__(self, law: OuterLoopLaw) -> None:
        if not isinstance(law, OuterLoopLaw):
            raise ValueError(f"law must be an OuterLoopLaw, got {type(law).__name__}")
        self.law = law
        self.e = np.zeros(6)
        """Last error ``q_d − q`` [rad]."""
        self.de = np.zeros(6)
        """Last error rate ``qd_d − qd`` [rad/s]."""
        self.u = np.zeros(6)
        """Last outer-loop output [rad/s²]."""
        self._dt = 0.0

    @property
    def name(self) -> str:  # type: ignore[override]
        return self.law.name

    def reset(self, model: NominalModel) -> None:
        """Reset the outer-loop law's state (integrators) for a new run."""
        self.law.reset()
        self.e[:] = 0.0
        self.de[:] = 0.0
        self.u[:] = 0.0
        self._dt = model.control_period_s

    def torque(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64],
               ref: Reference, model: NominalModel,
               out: NDArray[np.float64]) -> NDArray[np.float64]:
        np.subtract(ref.q, q, out=self.e)
        np.subtract(ref.qd, qd, out=self.de)
        take_output(self.law.compute(self.e, self.de, self._dt, self.u), self.u, self.law,
                    "u")
        d = model.data
        d.qpos[:] = q
        d.qvel[:] = qd
        np.add(ref.qdd, self.u, out=d.qacc)
        mujoco.mj_inverse(model.mjmodel, d)
        out[...] = d.qfrc_inverse
        return out

    def params(self) -> dict[str, Any]:
        return self.law.params()

    def info(self) -> dict[str, Any]:
        return self.law.info()

    def step_kernel(self, model: NominalModel, ref: NDArray[np.float64],
                    qdd_d: NDArray[np.float64]) -> StepKernel:
        """The prebound ``kernel(k, meas, tau)`` of this law (after :meth:`reset`).

        Args:
            model: the run's nominal model.
            ref: (n+1, 2, 6) the reference ``(q_d, qd_d)`` [rad, rad/s] per sample (an
                array, or a list of its rows: cheaper to index).
            qdd_d: (n+1, 6) the reference acceleration [rad/s²] (array or list of rows).

        The operations are :meth:`torque`'s, in its order, with the per-call overhead
        stripped: the error is one subtraction on the stacked ``(e, ė)`` buffer, the law runs
        through its prebound ``kernel(err, u)``, and ``(q, qd)`` goes into the nominal data as
        one strided block (:func:`~pumactl.model.state_of`).
        """
        kernel = checked_kernel(self.law, model.control_period_s)
        err = np.zeros((2, 6))
        u = self.u
        nominal, nd = model.mjmodel, model.data
        n_state, n_qacc, n_qfrc = state_of(nd), nd.qacc, nd.qfrc_inverse
        inverse, add, sub = mujoco.mj_inverse, np.add, np.subtract

        def ctc(k: int, meas: NDArray[np.float64], tau: NDArray[np.float64]) -> None:
            sub(ref[k], meas, err)
            kernel(err, u)
            add(qdd_d[k], u, n_qacc)
            n_state[...] = meas
            inverse(nominal, nd)
            tau[...] = n_qfrc

        return ctc


def checked_kernel(law: OuterLoopLaw, dt: float) -> Callable[[NDArray, NDArray], Any]:
    """``law.kernel(dt)`` as the loops call it. A kernel of pumactl's own (the built-in laws'
    and :meth:`OuterLoopLaw.kernel`, which already takes a returned ``u``) is used as it is;
    a plugin's own ``kernel`` is wrapped so that a ``u`` it *returns* instead of writing is
    used (see :func:`~pumactl.controllers.torque.take_output`), never dropped."""
    kernel = law.kernel(dt)
    if _own_code(getattr(type(law), "kernel", None)):
        return kernel

    def checked(err: NDArray[np.float64], u: NDArray[np.float64]) -> None:
        take_output(kernel(err, u), u, law, "u")

    return checked


def _own_code(func: Any) -> bool:
    """True if ``func`` is defined in pumactl's controllers (not in a user's plugin)."""
    return str(getattr(func, "__module__", "")).startswith("pumactl.controllers.")


def as_torque_law(law: Any) -> TorqueLaw:
    """The torque law every loop runs: ``law`` itself, or an outer-loop law wrapped in
    :class:`ComputedTorque`.

    Raises:
        ValueError: ``law`` is neither.
    """
    if isinstance(law, TorqueLaw):
        return law
    if isinstance(law, OuterLoopLaw):
        return ComputedTorque(law)
    raise ValueError(f"law must be a TorqueLaw or an OuterLoopLaw, got {type(law).__name__}")
