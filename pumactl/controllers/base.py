"""The outer-loop law interface shared by PD, PID and the fuzzy controller.

Every controller in pumactl has the computed-torque structure

    tau = M(q) (qdd_d + u) + N(q, qd)

and differs only in the outer-loop law ``u = law(e, ė)``. Conventions:

* error ``e = q_d − q`` [rad], error rate ``ė = qd_d − qd`` [rad/s];
* ``u`` is a joint acceleration correction [rad/s²].
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

Kernel = Callable[[NDArray[np.float64], NDArray[np.float64]], Any]
"""``kernel(err, u)``: ``err`` is the stacked ``(e, ė)`` buffer of shape (2, 6) [rad, rad/s];
writes ``u`` [rad/s²] into ``u`` (6,). What the step loop calls once per control period."""

BatchedKernel = Callable[[NDArray[np.float64], NDArray[np.float64]], Any]
"""``kernel(err, u)`` for ``n`` runs in lockstep (:mod:`pumactl.sim.lockstep`): ``err`` is the
stacked ``(e, ė)`` of every run, shape (2, n, 6) [rad, rad/s]; writes ``u`` [rad/s²] into
``u`` (n, 6), row ``i`` exactly what run ``i``'s own law computes from row ``i`` (the law's
state, e.g. an integral, is kept per run inside the kernel). A law offers it as
``batched_kernel(dt, n)`` (``n`` copies of itself); the built-in laws also stack laws with
different parameters: ``batch_key()`` (equal keys stack; ``None``: no batched form) and
``type(law).stacked_kernel(laws, dt)``."""


class LawError(RuntimeError):
    """A user law failed while a run was going (it raised, or wrote a ``u`` of the wrong
    shape): a failed run (exit status 1), not bad usage, even when the law's own error was a
    ``ValueError``."""


class LawOutputError(LawError):
    """A law returned something that is neither ``None``, its ``out`` array, nor a (6,)
    array of numbers (the run fails: CLI exit 1)."""


def take_output(value: Any, out: NDArray[np.float64], who: Any, what: str) -> None:
    """Make ``out`` hold a law's result, whichever way the law gave it.

    A law writes into ``out`` and returns ``None`` or ``out``; a law that *returns* its
    result instead (a fresh array) has it copied into ``out`` — never silently dropped.

    Args:
        value: what the law's method returned.
        out: the (6,) array the law was to write into.
        who: the law (named in the message).
        what: ``"u"`` or ``"tau"`` (named in the message).

    Raises:
        LawOutputError: ``value`` is not ``None``, ``out``, or shape-(6,) real numbers.
    """
    if value is None or value is out:
        return
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != out.shape:
        got = type(value).__name__ if arr is None else f"shape {arr.shape}"
        name = getattr(who, "name", "") or type(who).__name__
        raise LawOutputError(
            f"law {name!r} returned {got} for {what}; write {what} into its out argument "
            f"(shape {out.shape}) or return an array of that shape")
    out[...] = arr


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
            out: preallocated array of shape (6,) that receives ``u``; also returned. (A law
                that returns a fresh (6,) array instead has it used; see :meth:`kernel`.)
        """

    @abstractmethod
    def params(self) -> dict[str, Any]:
        """Every gain and scaling actually used, as plain data (JSON-ready).

        The keys are keyword arguments of the law's registry factory, so that
        ``make_law(name, **law.params())`` rebuilds the same law (one spelling in and out).
        """

    def info(self) -> dict[str, Any]:
        """Derived figures worth reporting that are not parameters (default: none)."""
        return {}

    def kernel(self, dt: float) -> Kernel:
        """A prebound ``kernel(err, u)`` for the step loop, with ``dt`` the control period [s].

        It must compute exactly what :meth:`compute` computes (bit for bit). The default
        calls :meth:`compute` on the two rows of ``err`` and, when ``compute`` *returns* its
        ``u`` instead of writing it into ``out``, copies the returned array into ``u`` (a
        returned array of another shape raises
        :class:`LawOutputError`); built-in laws return a kernel
        with the per-call overhead stripped. A law whose ``compute`` is replaced (on the
        instance or in a subclass that does not also provide ``kernel``) gets the default.
        """
        compute = self.compute

        def call(err: NDArray[np.float64], u: NDArray[np.float64]) -> None:
            r = compute(err[0], err[1], dt, u)
            if r is not None and r is not u:
                take_output(r, u, self, "u")

        return call

    def _own_kernel(self, owner: type) -> bool:
        """True if ``compute`` is ``owner``'s own (not replaced on the instance or below)."""
        return "compute" not in vars(self) and type(self).compute is owner.compute
