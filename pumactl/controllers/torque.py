"""The torque-law interface: what every controller of pumactl is.

A :class:`TorqueLaw` maps what the controller measures and the reference to the joint
torque ``tau`` [N·m], on the controller's *nominal* model (never the plant). Computed torque
(:class:`~pumactl.controllers.ctc.ComputedTorque`, around an
:class:`~pumactl.controllers.base.OuterLoopLaw`) is one torque law; PD with gravity
compensation (:mod:`pumactl.controllers.pdg`) is another. Every loop — the serial loop, the
lockstep loop and the viewer — runs a torque law through the same control step.

Conventions:

* joints ``j1..j6`` in order; ``q`` [rad], ``qd`` [rad/s], ``tau`` [N·m], all shape (6,);
* ``q``, ``qd`` given to a law are what the controller *measures* (after the hardware
  profile's sensor: quantised, noisy ``q``, estimated ``qd``; exact on ``ideal`` hardware);
* errors ``e = q_d − q`` [rad], ``ė = qd_d − qd`` [rad/s];
* a disturbance ``tau_d`` is *added* to the plant's generalised forces: the plant is
  ``M(q)·q̈ + c(q, q̇) + g(q) = tau + tau_d``;
* the law runs every control period (``model.control_period_s``) and its torque is held in
  between (zero-order hold), then delayed and saturated by the hardware's torque path;
* what the plant received over the last period (after that path: the motor-current
  measurement of a real arm) is ``model.applied`` [N·m] (6,) during the call, ``None`` when
  no loop reports it; reading it is optional (the disturbance observer does:
  :mod:`pumactl.controllers.dob`).

**Batched form** (optional; the lockstep loop's fast path). A law class may also implement
the classmethod :meth:`TorqueLaw.batched`: given the laws of ``n`` runs (one class, equal
:meth:`TorqueLaw.batch_key`) and a
:class:`~pumactl.controllers.nominal_batch.NominalBatch` (their nominal models at the
measured state, as arrays over runs), it returns an object whose
``torque(t, q, qd, ref, nominal, out)`` does for all ``n`` runs at once what
:meth:`TorqueLaw.torque` does for one: ``q``, ``qd`` (n, 6) measured [rad, rad/s]
(read-only), ``ref`` the :class:`Reference` of the sample (shared by the runs), ``nominal``
the batch, ``out`` (n, 6) receives ``tau`` [N·m]. Its state (an integral, an estimate) is
held in arrays inside that object, starting as :meth:`TorqueLaw.reset` leaves a law; what the
per-run step does not pass but a law may need is on the batch (``nominal.applied``: the
torque applied over the last period, as :attr:`NominalModel.applied` per run;
``nominal.view(i)``: run ``i``'s
:class:`NominalModel`). If the law reports :meth:`TorqueLaw.signals`, the object must also
have ``signals(i)``: run ``i``'s signals, the same keys and shapes. The batched form must
give the per-run numbers (the built-in laws: ≤ 1e-10 rad on every sample, tested). A law
without it runs per run in the lockstep loop, as before, with the same numbers; a subclass
that overrides ``torque`` or ``reset`` but not ``batched`` runs per run too (its parent's
batched form would compute the parent's law). Example: ``examples/my_batched_law.py``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Hashable, Mapping, Sequence
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl.controllers.base import LawOutputError, take_output

__all__ = ["FLANGE_SITE", "LawOutputError", "NominalModel", "Reference", "TorqueLaw",
           "batched_form", "logs_signals", "take_output"]

FLANGE_SITE = "flange"
"""The site at link 6's origin (the tool flange) that :meth:`NominalModel.jacobian` and
:meth:`NominalModel.flange_pose` refer to."""


class Reference:
    """The reference at one sample: ``q`` [rad], ``qd`` [rad/s], ``qdd`` [rad/s²] (6,) and
    ``t`` [s]. The arrays are read-only views valid during one law call (copy to keep)."""

    __slots__ = ("q", "qd", "qdd", "t")

    def __init__(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, t: float = 0.0) -> None:
        self.q, self.qd, self.qdd = q, qd, qdd
        self.t = t

    def __repr__(self) -> str:
        return (f"Reference(t={self.t!r}, q={np.asarray(self.q).tolist()}, "
                f"qd={np.asarray(self.qd).tolist()}, qdd={np.asarray(self.qdd).tolist()})")


class NominalModel:
    """The controller's view of its nominal model (what the designer believes; never the
    plant): dynamics and kinematics at any state, each call returning a new array.

    Args:
        model: the nominal ``MjModel`` (6 joints, ``qpos`` = ``qvel`` = ``j1..j6``); it is
            only read.
        data: an ``MjData`` of ``model``'s layout for this view's exclusive use (default: a
            new one).
        control_period_s: the run's control period [s] (> 0).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData | None = None, *,
                 control_period_s: float = 0.001) -> None:
        if not isinstance(model, mujoco.MjModel):
            raise ValueError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        if model.nq != 6 or model.nv != 6:
            raise ValueError(f"the nominal model must have 6 joints (nq = nv = 6), got "
                             f"nq={model.nq}, nv={model.nv}")
        if not (isinstance(control_period_s, (int, float)) and control_period_s > 0):
            raise ValueError(f"control_period_s must be > 0, got {control_period_s!r}")
        self.mjmodel = model
        """The nominal ``MjModel`` itself: read it, never edit it."""
        self.data = mujoco.MjData(model) if data is None else data
        self.control_period_s = float(control_period_s)
        """The run's control period [s]: the time between two calls of the law."""
        self.applied: NDArray[np.float64] | None = None
        """The torque the plant received over the last control period [N·m] (6,),
        read-only: the command after the hardware's torque path (delayed, saturated) — what
        a real arm's motor-current measurement gives; zero before the first step. Set by
        the loop that runs the law (serial, lockstep, viewer) and current during each
        ``torque`` call; ``None`` where no loop reports it (a law called on its own, e.g.
        the damping linearisation on the ideal nominal loop, where the plant receives the
        command itself). A law may read it; none has to (the ``torque`` signature is
        unchanged)."""
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, FLANGE_SITE)
        self._site = int(site)
        self._jac = np.zeros((6, 6))

    # ------------------------------------------------------------------ dynamics

    def M(self, q: ArrayLike) -> NDArray[np.float64]:  # noqa: N802 - the textbook name
        """Joint-space inertia ``M(q)`` [kg·m²], (6, 6), reflected motor inertia ``G²·Jm``
        (MuJoCo's armature) included."""
        m, d = self.mjmodel, self.data
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        out = np.empty((6, 6))
        mujoco.mj_fullM(m, d, out)
        return out

    def inverse(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> NDArray[np.float64]:
        """Inverse dynamics [N·m], (6,): the torque that gives ``qdd`` [rad/s²] at ``(q, qd)``
        (``mj_inverse``: ``M(q)·qdd + bias(q, qd)``, friction as the nominal model has it)."""
        m, d = self.mjmodel, self.data
        d.qpos[:] = q
        d.qvel[:] = qd
        d.qacc[:] = qdd
        mujoco.mj_inverse(m, d)
        return d.qfrc_inverse.copy()

    def bias(self, q: ArrayLike, qd: ArrayLike) -> NDArray[np.float64]:
        """``c(q, qd) + g(q)`` plus the nominal friction [N·m], (6,): the torque that holds
        ``q̈ = 0`` at ``(q, qd)`` (``inverse(q, qd, 0)``)."""
        return self.inverse(q, qd, _ZERO6)

    def gravity(self, q: ArrayLike) -> NDArray[np.float64]:
        """Gravity torque ``g(q)`` [N·m], (6,): the torque that holds the arm at rest at ``q``
        (``inverse(q, 0, 0)``; friction vanishes at rest)."""
        return self.inverse(q, _ZERO6, _ZERO6)

    # ------------------------------------------------------------------ kinematics

    def _flange_site(self) -> int:
        if self._site < 0:
            raise ValueError(f"the nominal model has no site {FLANGE_SITE!r}")
        return self._site

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """The flange's Jacobian at ``q``, (6, 6): rows 0-2 the linear velocity [m/s per
        rad/s], rows 3-5 the angular velocity [rad/s per rad/s], both in the world frame,
        at the flange site (link 6's origin)."""
        m, d = self.mjmodel, self.data
        site = self._flange_site()
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        out = np.empty((6, 6))
        mujoco.mj_jacSite(m, d, out[:3], out[3:], site)
        return out

    def jacobian_dot(self, q: ArrayLike, qd: ArrayLike) -> NDArray[np.float64]:
        """Time derivative of :meth:`jacobian` along ``qd`` [rad/s], (6, 6) (``mj_jacDot``):
        the flange's acceleration is ``J(q)·q̈ + J̇(q, q̇)·q̇``."""
        m, d = self.mjmodel, self.data
        site = self._flange_site()
        d.qpos[:] = q
        d.qvel[:] = qd
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        out = np.empty((6, 6))
        mujoco.mj_jacDot(m, d, out[:3], out[3:], d.site_xpos[site],
                         int(m.site_bodyid[site]))
        return out

    def flange_pose(self, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The flange's position [m], (3,), and rotation matrix, (3, 3), in the world frame."""
        m, d = self.mjmodel, self.data
        site = self._flange_site()
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        return d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy()


_ZERO6 = np.zeros(6)
_ZERO6.flags.writeable = False


class TorqueLaw(ABC):
    """A control law that returns the joint torque (see the module's conventions).

    Subclasses set :attr:`name` and implement :meth:`torque` and :meth:`params`; optional
    class attributes for the registry (as for outer-loop plugins): ``label``, ``colour``,
    ``defaults`` and ``tunable`` (``(name, low, high[, log])`` tuples or
    :class:`~pumactl.controllers.registry.Tunable`).
    """

    #: Registry name (``"pdg"``; a plugin is named by its ``package.module:Class`` path).
    name: str = ""

    def reset(self, model: NominalModel) -> None:  # noqa: B027 - stateless laws keep it
        """Clear the law's state for a new run (called before its first :meth:`torque`);
        ``model`` is the run's nominal model (e.g. for an initial parameter estimate)."""

    @abstractmethod
    def torque(self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64],
               ref: Reference, model: NominalModel,
               out: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """Write the torque ``tau`` [N·m] for this control period into ``out`` (6,).

        Args:
            t: time [s] of the sample.
            q, qd: measured joint positions [rad] and velocities [rad/s] (read-only).
            ref: the reference at ``t`` (:class:`Reference`).
            model: the nominal model (:class:`NominalModel`).
            out: receives ``tau`` [N·m]; return it, ``None``, or a (6,) array (copied into
                ``out`` by the caller).
        """

    @abstractmethod
    def params(self) -> dict[str, Any]:
        """Every parameter used, as plain data whose keys are the factory's keywords."""

    def info(self) -> dict[str, Any]:
        """Derived figures worth reporting that are not parameters (default: none)."""
        return {}

    def signals(self) -> Mapping[str, Any]:
        """Internal signals to log after each control step (a parameter estimate, a sliding
        variable): ``{name: float or 1-D array}``, the same keys and lengths every call.
        Default: none (and then nothing is logged)."""
        return {}

    def batch_key(self) -> Hashable | None:
        """Which runs of this class one batched form can serve together: runs whose laws'
        keys are equal (default ``()``: all of them; the batched form stacks their
        parameters). ``None``: this law runs per run."""
        return ()

    @classmethod
    def batched(cls, laws: Sequence[TorqueLaw], nominal: Any) -> Any:
        """The batched form of ``laws`` (see the module): an object with
        ``torque(t, q, qd, ref, nominal, out)`` (and ``signals(i)`` for a law with signals),
        or ``None`` (default: no batched form, the laws run per run).

        Its runs follow one reference: the lockstep loop calls a plugin's form once per
        distinct reference of a batch (``ref.q``, ``ref.qd``, ``ref.qdd`` rows (6,)), so
        runs of different moves get a form each.

        Args:
            laws: the runs' laws, one class, equal :meth:`batch_key`; read them, never edit.
            nominal: their :class:`~pumactl.controllers.nominal_batch.NominalBatch`.
        """
        return None


def batched_form(law: Any) -> bool:
    """True if ``law``'s class has a batched form of its own law: a :meth:`TorqueLaw.batched`
    other than the default, and no subclass below the class that defines it overrides
    ``torque`` or ``reset``."""
    mro = type(law).__mro__
    for c in mro:
        if "batched" in c.__dict__:
            return c is not TorqueLaw
        if "torque" in c.__dict__ or "reset" in c.__dict__:
            return False
    return False


def logs_signals(law: Any) -> bool:
    """True if ``law`` overrides :meth:`TorqueLaw.signals` (only those are polled)."""
    own = getattr(type(law), "signals", None)
    return callable(own) and own is not TorqueLaw.signals
