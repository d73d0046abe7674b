"""Fuzzy PID: the paper's FLC plus integral action, ``u = S_u·f(e/S_e, ė/S_de) + Ki·∫e dt``.

The paper's FLC has no integral action, so it leaves a steady error under a constant
disturbance or an unmodelled load (the error at which ``S_u·f`` balances the disturbance).
MATLAB's Fuzzy Logic Toolbox ships the usual remedy, fuzzy PID: the fuzzy PD surface plus
``Ki·∫e dt``. Conventions as everywhere: ``e = q_d − q`` [rad], ``ė = qd_d − qd`` [rad/s],
``u`` [rad/s²], ``Ki`` [s⁻³], ``∫e dt`` [rad·s].

**Anti-windup: clamping.** After each update the integral is clamped per joint to
``|∫e dt| ≤ integral_limit``. The default (``"auto"``) is ``S_u / Ki``: the integral term
alone can then never ask for more than the fuzzy term's full authority ``S_u``, so after a
large transient (a saturated joint, a collision) it cannot wind up beyond what the fuzzy
surface could ever cancel. Clamping, not conditional integration, because the controller
does not know the plant's torque limits (hardware profiles saturate at the plant, unseen),
and a clamp keeps the law a pure function of the error history. With the defaults
(``S_u`` = 66.45 rad/s², ``Ki`` = 200 s⁻³) the clamp is 0.33 rad·s, while holding the
paper's 6 kg payload needs about 0.16 rad·s on joint 5.

The integral is updated before it is used, as in :class:`~pumactl.controllers.linear.PIDLaw`:
``I_k = clamp(I_{k−1} + e_k·T)``, ``u_k = S_u·f(...) + Ki·I_k``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl._validate import vector
from pumactl.controllers.base import BatchedKernel, Kernel, OuterLoopLaw
from pumactl.controllers.fuzzy import FuzzyLaw
from pumactl.controllers.fuzzy.law import engine_runner, fpid_kernel, fuzzy_stacked
from pumactl.controllers.linear import DEFAULT_KI

__all__ = ["FuzzyPIDLaw"]


class FuzzyPIDLaw(FuzzyLaw):
    """The FLC plus ``Ki·∫e dt`` with a clamped integral (see the module docstring).

    Args:
        e_scale, de_scale, u_scale: the FLC's scalings (see :class:`FuzzyLaw`).
        ki: integral gain [s⁻³], scalar or 6 values, ≥ 0 (default 200, as PID-CTC's).
        integral_limit: clamp on ``|∫e dt|`` per joint [rad·s]: ``"auto"`` (``S_u/Ki``),
            ``None`` (no clamp) or a positive number or 6 numbers.
        rule_table, n_points, engine: as for :class:`FuzzyLaw`.
    """

    name = "fpid"

    def __init__(self, e_scale: ArrayLike = 1.0, de_scale: ArrayLike | None = None,
                 u_scale: ArrayLike | None = None, *, ki: ArrayLike = DEFAULT_KI,
                 integral_limit: ArrayLike | str | None = "auto", **fuzzy: Any) -> None:
        super().__init__(e_scale, de_scale, u_scale, **fuzzy)
        self._set_integral(ki, integral_limit)

    @classmethod
    def from_fuzzy(cls, flc: FuzzyLaw, *, ki: ArrayLike | None = None,
                   integral_limit: ArrayLike | str | None = "auto") -> FuzzyPIDLaw:
        """The fuzzy PID with the scalings, rule table and engine of ``flc``."""
        law = cls.__new__(cls)
        law.__dict__.update({k: (v.copy() if isinstance(v, np.ndarray) else v)
                             for k, v in vars(flc).items()})
        law._set_integral(DEFAULT_KI if ki is None else ki, integral_limit)
        return law

    def _set_integral(self, ki: ArrayLike, integral_limit: ArrayLike | str | None) -> None:
        self.ki = vector("ki", ki, nonnegative=True)
        if isinstance(integral_limit, str):
            if integral_limit != "auto":
                raise ValueError(f"integral_limit must be 'auto', None or a positive number, "
                                 f"got {integral_limit!r}")
            with np.errstate(divide="ignore"):
                limit = np.where(self.ki > 0, self.u_scale / np.where(self.ki > 0, self.ki, 1),
                                 np.inf)
            self.integral_limit: NDArray[np.float64] | None = limit
            self._limit_mode = "auto"
        elif integral_limit is None:
            self.integral_limit = None
            self._limit_mode = "none"
        else:
            self.integral_limit = vector("integral_limit", integral_limit, positive=True)
            self._limit_mode = "given"
        self.integral = np.zeros(6)
        """Running ``∫e dt`` [rad·s]."""
        self._itmp = np.zeros(6)

    def reset(self) -> None:
        self.integral[:] = 0.0

    def compute(self, e: NDArray[np.float64], de: NDArray[np.float64], dt: float,
                out: NDArray[np.float64]) -> NDArray[np.float64]:
        np.multiply(e, dt, out=self._itmp)
        self.integral += self._itmp
        if self.integral_limit is not None:
            np.clip(self.integral, -self.integral_limit, self.integral_limit,
                    out=self.integral)
        FuzzyLaw.compute(self, e, de, dt, out)
        np.multiply(self.ki, self.integral, out=self._itmp)
        out += self._itmp
        return out

    def kernel(self, dt: float) -> Kernel:
        """:meth:`compute` on the stacked ``(e, ė)`` buffer (bit-identical)."""
        if not self._own_kernel(FuzzyPIDLaw):
            return OuterLoopLaw.kernel(self, dt)
        x = np.empty((2, 6))
        f = np.empty(6)
        return fpid_kernel(np.stack([self.e_scale, self.de_scale]), x,
                           engine_runner(self.engine, x[0], x[1], f), f, self.u_scale,
                           self.ki, self.integral, self.integral_limit, dt)

    def batch_key(self) -> tuple | None:
        """Fuzzy PIDs with the same rule table and grid stack (any scalings, gains,
        clamps)."""
        if type(self) is not FuzzyPIDLaw or not self._own_kernel(FuzzyPIDLaw) \
                or self.engine.name != "fast" or self.rule_table is None:
            return None
        return (FuzzyPIDLaw, tuple(map(tuple, self.rule_table)), self.n_points)

    @classmethod
    def stacked_kernel(cls, laws: list, dt: float) -> BatchedKernel:
        """One kernel for ``laws``: :meth:`kernel`'s operations on (n, 6) arrays, the
        integral fresh (as after ``reset``) and kept per run."""
        return fuzzy_stacked(laws, dt, integral=True)

    def params(self) -> dict[str, Any]:  # type: ignore[override]
        p = super().params()
        p["ki"] = self.ki.tolist()
        p["integral_limit"] = ("auto" if self._limit_mode == "auto" else None
                               if self.integral_limit is None else self.integral_limit.tolist())
        return p

    def info(self) -> dict[str, Any]:
        out = super().info()
        if self.integral_limit is not None:
            out["integral_limit_rad_s"] = [float(x) for x in self.integral_limit]
        return out
