"""One control step — measure → law → torque path → apply — for every loop.

The serial loop (:mod:`pumactl.sim.serial`), the lockstep loop
(:mod:`pumactl.sim.lockstep`) and the viewer (:mod:`pumactl.viewer`) run a controller
through :class:`ControlStep`, chosen once at set-up:

1. **measure**: on ``ideal`` hardware the controller reads the true ``(q, qd)``; otherwise
   the profile's :class:`~pumactl.hardware.Sensor` turns it into the measurement (logged as
   :attr:`ControlStep.meas`);
2. **law**: a step kernel ``kernel(k, meas, tau)`` (:data:`~pumactl.controllers.ctc.StepKernel`)
   computes the torque law's command for sample ``k`` (:func:`law_kernel`: computed torque
   through its prebound kernel, any other :class:`~pumactl.controllers.torque.TorqueLaw`
   through its ``torque`` method); the lockstep loop's kernel does the same for ``n`` runs;
3. **torque path**: on ``ideal`` hardware the command is applied as it is; otherwise the
   profile's :class:`~pumactl.hardware.TorquePath` delays and saturates it (the command is
   logged as :attr:`ControlStep.cmd`);
4. **apply**: the result lands in the array the loop hands to the plant (``data.ctrl``).

Between control steps the applied torque is held (zero-order hold): the loops call the step
every ``control_every`` physics steps.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pumactl.controllers.ctc import ComputedTorque, StepKernel
from pumactl.controllers.torque import (
    LawOutputError,
    NominalModel,
    Reference,
    TorqueLaw,
    logs_signals,
    take_output,
)
from pumactl.hardware import HardwareProfile, Sensor, TorquePath

__all__ = ["ControlStep", "SignalLog", "applied_buffer", "calls_torque", "law_kernel"]


class ControlStep:
    """measure → law → torque path, for one run (``n=None``: arrays (6,)) or ``n`` runs in
    lockstep (arrays (n, 6)).

    Args:
        kernel: ``kernel(k, meas, tau)``: the law's command for sample ``k`` from the
            measured ``(q, qd)`` into ``tau``.
        hardware: the hardware profile (``ideal``: no sensor, no torque path).
        ctrl_dt_s: the control period [s] (the sensor's velocity estimate needs it).
        n: runs in lockstep, or ``None`` for one run.
        seeds: per-run sensor-noise seeds (lockstep only; default the profile's).
        last_applied: a buffer ((6,) or (n, 6)) that receives, at each control step before
            the law runs, the torque applied over the last control period [N·m] (what
            ``applied`` holds on entry: zero before the first step), for the law's
            :attr:`~pumactl.controllers.torque.NominalModel.applied`; ``None``: not kept.

    Attributes:
        run: ``run(k, state, applied)``: one control step from the true ``state`` ((2, 6)
            or (2, n, 6): ``q`` [rad], ``qd`` [rad/s]) at sample ``k`` into ``applied``
            [N·m], the torque the plant gets. On ideal hardware it *is* ``kernel``.
        ideal: the hardware is ideal (then :attr:`meas` and :attr:`cmd` are ``None``).
        meas: the last measurement ((2, 6) or (2, n, 6)).
        cmd: the last command before the torque path ((6,) or (n, 6)) [N·m].
    """

    def __init__(self, kernel: StepKernel, hardware: HardwareProfile, ctrl_dt_s: float, *,
                 n: int | None = None, seeds: Sequence[int] | None = None,
                 last_applied: NDArray[np.float64] | None = None) -> None:
        self.ideal = hardware.is_ideal
        self.meas: NDArray[np.float64] | None = None
        self.cmd: NDArray[np.float64] | None = None
        if self.ideal and last_applied is not None:
            last, inner = last_applied, kernel

            def ideal_run(k: int, state: NDArray[np.float64],
                          applied: NDArray[np.float64]) -> None:
                last[...] = applied  # the law writes into ``applied`` itself: keep it first
                inner(k, state, applied)

            self.run: StepKernel = ideal_run
            return
        if self.ideal:
            self.run = kernel
            return
        shape = (6,) if n is None else (n, 6)
        if n is None:
            sensor, path = Sensor(hardware, ctrl_dt_s), TorquePath(hardware)
        else:
            sensor = Sensor(hardware, ctrl_dt_s, n=n, seeds=seeds)
            path = TorquePath(hardware, n=n)
        meas = self.meas = np.zeros((2, *shape))
        cmd = self.cmd = np.zeros(shape)
        measure, apply = sensor.measure, path.apply

        if last_applied is None:

            def run(k: int, state: NDArray[np.float64], applied: NDArray[np.float64]) -> None:
                measure(state[0], state[1], meas)
                kernel(k, meas, cmd)
                apply(cmd, applied)
        else:
            last = last_applied

            def run(k: int, state: NDArray[np.float64], applied: NDArray[np.float64]) -> None:
                last[...] = applied
                measure(state[0], state[1], meas)
                kernel(k, meas, cmd)
                apply(cmd, applied)

        self.run = run


class SignalLog:
    """The signals a torque law reports (:meth:`~pumactl.controllers.torque.TorqueLaw.
    signals`), one row per control step, held over the physics steps in between.

    Args:
        law: the law (named in errors).
        n_rows: samples of the run (``N + 1``).
        control_every: physics steps per control step.
    """

    def __init__(self, law: Any, n_rows: int, control_every: int) -> None:
        self.law = law
        self.n_rows = n_rows
        self.control_every = control_every
        self.rows = (n_rows - 1) // control_every + 1
        self.logs: dict[str, NDArray[np.float64]] = {}
        self._sizes: dict[str, int] = {}

    def record(self, k: int) -> None:
        """Log the law's signals after its control step at sample ``k``."""
        values = self.law.signals()
        if not isinstance(values, Mapping):
            raise LawOutputError(f"law {_name(self.law)!r}: signals() must return a dict of "
                                 f"name -> number or 1-D array, got {type(values).__name__}")
        row = k // self.control_every
        if not self.logs:
            for name, v in values.items():
                arr = _signal_value(self.law, name, v)
                if not (isinstance(name, str) and name.isidentifier()):
                    raise LawOutputError(f"law {_name(self.law)!r}: signal names must be "
                                         f"identifiers, got {name!r}")
                self.logs[name] = np.full((self.rows, arr.size), np.nan)
                self._sizes[name] = arr.size
        if values.keys() != self.logs.keys():
            raise LawOutputError(f"law {_name(self.law)!r}: signals() changed its names at "
                                 f"sample {k} (from {sorted(self.logs)} to {sorted(values)})")
        for name, v in values.items():
            arr = _signal_value(self.law, name, v)
            if arr.size != self._sizes[name]:
                raise LawOutputError(f"law {_name(self.law)!r}: signal {name!r} changed its "
                                     f"length at sample {k} ({self._sizes[name]} -> {arr.size})")
            self.logs[name][row] = arr

    def expanded(self) -> dict[str, NDArray[np.float64]]:
        """Every signal per sample, (N + 1, m), each control step's value held until the
        next one."""
        idx = np.arange(self.n_rows) // self.control_every
        return {name: np.ascontiguousarray(log[idx]) for name, log in self.logs.items()}


def _name(law: Any) -> str:
    return getattr(law, "name", "") or type(law).__name__


def _signal_value(law: Any, name: Any, value: Any) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim > 1:
        raise LawOutputError(f"law {_name(law)!r}: signal {name!r} must be a number or a 1-D "
                             f"array, got {type(value).__name__}")
    return arr.reshape(-1)


def calls_torque(law: Any) -> bool:
    """Whether :func:`law_kernel` runs ``law`` through its ``torque`` method (every torque
    law but plain computed torque, whose prebound kernel reads no ``model.applied``)."""
    return not (isinstance(law, ComputedTorque) and type(law).torque is ComputedTorque.torque)


def applied_buffer(model: NominalModel, law: Any) -> NDArray[np.float64] | None:
    """A (6,) buffer for :class:`ControlStep`'s ``last_applied``, shown read-only to ``law``
    as ``model.applied``; ``None`` (and ``model.applied`` left alone) for a law that cannot
    read it (:func:`calls_torque`)."""
    if not calls_torque(law):
        return None
    buf = np.zeros(6)
    view = buf.view()
    view.flags.writeable = False
    model.applied = view
    return buf


def law_kernel(law: TorqueLaw, model: NominalModel, ref: NDArray[np.float64],
               qdd_d: NDArray[np.float64], time_s: NDArray[np.float64],
               signals: SignalLog | None = None,
               rows: tuple[Sequence, Sequence] | None = None) -> StepKernel:
    """The step kernel ``kernel(k, meas, tau)`` of ``law`` for one run (after its
    ``reset``).

    Computed torque (:class:`~pumactl.controllers.ctc.ComputedTorque`) runs through its
    prebound :meth:`~pumactl.controllers.ctc.ComputedTorque.step_kernel`; any other torque
    law through ``law.torque(t, q, qd, ref, model, out)`` with read-only copies of the
    measurement and of the reference at sample ``k``, a returned torque used (see
    :func:`~pumactl.controllers.torque.take_output`), and its signals logged into
    ``signals`` when given.

    Args:
        law: the torque law.
        model: the run's nominal model.
        ref: (N+1, 2, 6) reference ``(q_d, qd_d)`` [rad, rad/s] per sample.
        qdd_d: (N+1, 6) reference acceleration [rad/s²].
        time_s: (N+1,) sample times [s].
        signals: where to log the law's signals, or ``None``.
        rows: ``ref`` and ``qdd_d`` as lists of their rows
            (:func:`~pumactl.sim.setup.reference_rows`), cheaper to index; computed torque
            takes them when given.
    """
    if not calls_torque(law):
        if rows is not None:
            return law.step_kernel(model, *rows)
        return law.step_kernel(model, ref, qdd_d)
    torque = law.torque
    buf = np.zeros((2, 6))
    q_ro, qd_ro = buf[0].view(), buf[1].view()
    q_ro.flags.writeable = False
    qd_ro.flags.writeable = False
    ref_ro = np.asarray(ref).view()
    ref_ro.flags.writeable = False
    qdd_ro = np.asarray(qdd_d).view()
    qdd_ro.flags.writeable = False
    sample = Reference(ref_ro[0, 0], ref_ro[0, 1], qdd_ro[0], float(time_s[0]))
    record: Callable[[int], None] | None = None
    if signals is not None and logs_signals(law):
        record = signals.record

    def kernel(k: int, meas: NDArray[np.float64], tau: NDArray[np.float64]) -> None:
        buf[...] = meas
        row = ref_ro[k]
        t = float(time_s[k])
        sample.q, sample.qd, sample.qdd, sample.t = row[0], row[1], qdd_ro[k], t
        take_output(torque(t, q_ro, qd_ro, sample, model, tau), tau, law, "tau")
        if record is not None:
            record(k)

    return kernel
