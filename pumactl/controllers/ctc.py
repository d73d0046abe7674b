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
from pumactl.controllers.linear import PDLaw
from pumactl.controllers.torque import NominalModel, Reference, TorqueLaw, take_output
from pumactl.model import state_of

try:  # the optional compiled PD-CTC step (setup.py; _ctc_step.c): the same bits, one call
    from pumactl.controllers._ctc_step import PDStep as _PDStep
except ImportError:  # no C compiler at install: the NumPy step (the same numbers)
    _PDStep = None

__all__ = ["ComputedTorque", "StepKernel", "as_torque_law", "checked_kernel", "pd_step_error"]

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
        fused = _pd_step(self.law, ref, qdd_d, err, u, nd)
        if fused is not None:  # PD's operations and the state copy in one compiled call

            def pd_ctc(k: int, meas: NDArray[np.float64], tau: NDArray[np.float64]) -> None:
                fused(k, meas)
                inverse(nominal, nd)
                tau[...] = n_qfrc

            return pd_ctc

        def ctc(k: int, meas: NDArray[np.float64], tau: NDArray[np.float64]) -> None:
            sub(ref[k], meas, err)
            kernel(err, u)
            add(qdd_d[k], u, n_qacc)
            n_state[...] = meas
            inverse(nominal, nd)
            tau[...] = n_qfrc

        return ctc


def pd_step_error() -> str | None:
    """Why the serial loop's compiled PD-CTC step (``_ctc_step.c``) is not used (``None``:
    it is): then PD-CTC's step runs on NumPy, the same numbers bit for bit, slower."""
    if _PDStep is None:
        return ("the compiled PD-CTC step is not built; reinstall pumactl with a C compiler "
                "present (pip install -e .)")
    return None


def _pd_step(law: OuterLoopLaw, ref: Any, qdd_d: Any, err: NDArray[np.float64],
             u: NDArray[np.float64], nd: mujoco.MjData) -> Callable[[int, NDArray], None] | None:
    """``step(k, meas)``: PD-CTC's step less ``mj_inverse`` — ``err = ref_k − meas``,
    :meth:`PDLaw.kernel`'s ``g = (Kp, Kv)·err`` and ``u = g_e + g_de``, ``qacc = qdd_k + u``
    and ``meas`` into the nominal state — in one compiled call (``_ctc_step.c``: the same
    IEEE operations as those NumPy calls, so the same bits), for a law whose kernel is
    :class:`~pumactl.controllers.linear.PDLaw`'s own and a reference given as lists of
    C-contiguous rows (what the loops pass); ``None`` otherwise or where the extension is
    not built (then the NumPy step runs)."""
    if (_PDStep is None or not isinstance(law, PDLaw) or type(law).kernel is not PDLaw.kernel
            or not law._own_kernel(PDLaw) or not isinstance(ref, list)
            or not isinstance(qdd_d, list)):
        return None
    if not ref or not all(isinstance(r, np.ndarray) and r.dtype == np.float64
                          and r.flags.c_contiguous for r in (ref[0], qdd_d[0])):
        return None  # (the compiled step checks every row it reads, as these two)
    gains = np.ascontiguousarray(np.stack([law.kp, law.kv]), dtype=np.float64)  # PDLaw's
    return _PDStep(ref, qdd_d, gains, err, np.empty((2, 6)), u, nd.qacc, nd.qpos,
                   nd.qvel).step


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
