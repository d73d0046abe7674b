"""The outer-loop law interface shared by PD, PID and the fuzzy controller.

Every controller in pumactl has the computed-torque structure

    tau = M(q) (qdd_d + u) + N(q, qd)

and differs only in the outer-loop law ``u = law(e, ė)``. Conventions:

* error ``e = q_d − q`` [rad], error rate ``ė = qd_d − qd`` [rad/s];
* ``u`` is a joint acceleration correction [rad/s²].
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray


class OuterLoopLaw(ABC):
    """An outer-loop law: maps the tracking error to an acceleration correction."""

    #: Short name used on the command line and in results (``"pd"``, ``"pid"``, ``"flc"``).
    name: str = ""

    def reset(self) -> None:  # noqa: B027 - stateless laws keep the default
        """Clear any internal state (integrators); called at the start of every run."""

    @abstractmethod
    def compute(
        self, e: NDArray[np.float64], de: NDArray[np.float64], dt: float,
        out: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """Write ``u`` [rad/s²] for error ``e`` [rad] and rate ``de`` [rad/s] into ``out``.

        Args:
            e: ``q_d − q`` [rad], shape (6,).
            de: ``qd_d − qd`` [rad/s], shape (6,).
            dt: time since the previous call [s] (the control period).
            out: preallocated array of shape (6,) that receives ``u``; also returned.
        """

    @abstractmethod
    def params(self) -> dict[str, list[float]]:
        """Every gain and scaling actually used, as plain lists (JSON-ready)."""
