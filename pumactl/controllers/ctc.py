"""Computed torque on a nominal model: ``tau = M(q)(qdd_d + u) + N(q, qd)``.

The wrapper owns a *nominal* ``MjModel``/``MjData`` pair — what the designer believes: no
payload, no disturbance, friction as configured. Each control step it writes the plant's
measured ``q``, ``qd`` and the commanded acceleration ``qacc = qdd_d + u`` into the nominal
data and calls ``mj_inverse``, whose ``qfrc_inverse`` is exactly ``M(q)·qacc + N(q, qd)``
(``M`` includes the reflected motor inertia ``G²·Jm``; ``N`` gravity, Coriolis/centrifugal
terms and, when the nominal model has them, viscous and Coulomb friction). It never reads or
edits the plant's model.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from pumactl.controllers.base import OuterLoopLaw


class ComputedTorque:
    """Computed-torque controller around an outer-loop law.

    Args:
        nominal: the controller's own model (never the plant's). A private ``MjData`` is
            made for it unless ``data`` is given.
        law: the outer-loop law that maps ``(e, ė)`` to ``u`` [rad/s²].
        data: an ``MjData`` of ``nominal``'s layout for the controller's exclusive use
            (:func:`pumactl.simulate.simulate` lends one from
            :func:`pumactl.model.pooled_data`).
    """

    def __init__(self, nominal: mujoco.MjModel, law: OuterLoopLaw, *,
                 data: mujoco.MjData | None = None) -> None:
        self.check(nominal, law)
        if data is not None and not isinstance(data, mujoco.MjData):
            raise ValueError(f"data must be a mujoco.MjData or None, got "
                             f"{type(data).__name__}")
        self.nominal = nominal
        self.data = mujoco.MjData(nominal) if data is None else data
        self.law = law
        self.e = np.zeros(6)
        """Last error ``q_d − q`` [rad]."""
        self.de = np.zeros(6)
        """Last error rate ``qd_d − qd`` [rad/s]."""
        self.u = np.zeros(6)
        """Last outer-loop output [rad/s²]."""

    @staticmethod
    def check(nominal: Any, law: Any) -> None:
        """Raise ``ValueError`` unless ``nominal`` is a 6-dof ``MjModel`` and ``law`` an
        :class:`OuterLoopLaw`."""
        if not isinstance(nominal, mujoco.MjModel):
            raise ValueError(f"nominal must be a mujoco.MjModel, got {type(nominal).__name__}")
        if nominal.nv != 6:
            raise ValueError(f"nominal model must have 6 dofs, got nv={nominal.nv}")
        if not isinstance(law, OuterLoopLaw):
            raise ValueError(f"law must be an OuterLoopLaw, got {type(law).__name__}")

    @property
    def name(self) -> str:
        return self.law.name

    def reset(self) -> None:
        """Reset the law's state (integrators) for a new run."""
        self.law.reset()
        self.e[:] = 0.0
        self.de[:] = 0.0
        self.u[:] = 0.0

    def torque(self, q: NDArray[np.float64], qd: NDArray[np.float64],
               q_d: NDArray[np.float64], qd_d: NDArray[np.float64],
               qdd_d: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        """Joint torques [N·m] for the measured state and the reference.

        Args:
            q, qd: measured joint positions [rad] and velocities [rad/s] of the plant.
            q_d, qd_d, qdd_d: reference position [rad], velocity [rad/s], acceleration
                [rad/s²].
            dt: control period [s] (used by integrating laws).

        Returns:
            A view of the nominal data's ``qfrc_inverse`` (6,), valid until the next call.
        """
        np.subtract(q_d, q, out=self.e)
        np.subtract(qd_d, qd, out=self.de)
        self.law.compute(self.e, self.de, dt, self.u)
        d = self.data
        d.qpos[:] = q
        d.qvel[:] = qd
        np.add(qdd_d, self.u, out=d.qacc)
        mujoco.mj_inverse(self.nominal, d)
        return d.qfrc_inverse

    def params(self) -> dict[str, list[float]]:
        return self.law.params()
