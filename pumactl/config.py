"""One run configuration: timing, start and goal, hardware — validated once.

Every command and API that runs the closed loop (``simulate``, sweeps, ``bench``,
``reproduce``, ``perf``, the lockstep loop, the tuner) takes a :class:`RunConfig`; its
defaults are the paper's run and stand only here:

* the move ``q0 → qf`` along ``jtraj`` takes ``duration_s`` = 5 s, then ``qf`` is held for
  ``hold_s`` = 1 s;
* physics at ``dt_s`` = 1 ms (the model's timestep, ``implicitfast``), the controller every
  ``control_every`` = 1 physics step (zero-order hold in between);
* ``q0`` = the zero pose, ``qf`` = the paper's goal ``[90, −90, 90, 45, 66, 15]°``;
* ``hardware`` = the ``ideal`` profile (exact ``q``, ``qd``; no delay, no torque limit); a
  profile with a ``servo_period_s`` (``puma-924us``) sets ``dt_s`` to it over
  ``control_every`` and rounds the move and the hold up to whole steps of it;
* ``reference`` = ``None``: the paper's ``jtraj(q0, qf)``. A
  :class:`~pumactl.references.Reference` (a multi-segment, Cartesian line, path or circle)
  replaces it: then ``q0``, ``qf`` are its start and end and ``duration_s`` its length
  rounded up to a whole number of ``dt_s``.

Angles are radians here (the CLI takes degrees where an option says so).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl import params
from pumactl._validate import finite_float, short_repr, vector
from pumactl.hardware import HardwareProfile, get_hardware
from pumactl.references import Reference
from pumactl.references import from_dict as reference_from_dict

__all__ = ["DEFAULT_DT_S", "DEFAULT_DURATION_S", "DEFAULT_HOLD_S", "RunConfig"]

DEFAULT_DURATION_S: float = 5.0
"""Length of the paper's move [s]."""
DEFAULT_HOLD_S: float = 1.0
"""Time the goal is held after the move [s]."""
DEFAULT_DT_S: float = 0.001
"""Physics time step [s] (the model's ``opt.timestep``)."""
MAX_STEPS: int = 10**9
"""Largest number of physics steps of one run (a guard against absurd requests)."""


def whole_steps(name: str, total_s: float, dt_s: float) -> int:
    """``total_s / dt_s`` as an integer, or ``ValueError`` if it is not whole."""
    n = total_s / dt_s
    if not math.isfinite(n) or n > MAX_STEPS:  # (round(inf) would be an OverflowError)
        raise ValueError(f"{name} = {total_s:g} s at dt {dt_s:g} s is more than {MAX_STEPS:,} "
                         "steps; a shorter run or a larger dt")
    n_int = int(round(n))
    if abs(n - n_int) > 1e-6 * max(1.0, n):
        raise ValueError(f"{name} = {total_s} s is not a whole number of steps of dt {dt_s} s")
    return n_int


def _tuple6(name: str, value: ArrayLike) -> tuple[float, ...]:
    return tuple(float(x) for x in vector(name, value))


_SCALAR_FIELDS = frozenset({"duration_s", "hold_s", "dt_s", "control_every"})


@dataclass(frozen=True)
class RunConfig:
    """Timing, start and goal and hardware of a closed-loop run (validated on construction).

    Attributes:
        duration_s: length of the move [s], > 0, a whole number of ``dt_s``.
        hold_s: time ``qf`` is held after the move [s], ≥ 0, a whole number of ``dt_s``.
        dt_s: physics time step [s], > 0.
        control_every: control period in physics steps (zero-order hold), ≥ 1 and shorter
            than the run (and, times the hardware's ``delay_periods``, shorter than the
            run: otherwise the loop would run open-loop).
        q0, qf: start and goal [rad], 6 values each.
        hardware: the :class:`~pumactl.hardware.HardwareProfile` (a name, a JSON path or a
            dict is converted).
        reference: what the arm follows: ``None`` (default) the paper's ``jtraj(q0, qf)``
            over ``duration_s``; or a :class:`~pumactl.references.Reference` (its plain
            data is converted), which then sets ``q0``, ``qf`` (its start and end) and
            ``duration_s`` (its length, rounded up to whole steps).
        tool_m: the tool point in the flange frame [m] whose errors a run reports (position
            [mm], orientation [deg]); default the flange. A Cartesian reference's tool point
            is taken when this is left at the flange.
    """

    duration_s: float = DEFAULT_DURATION_S
    hold_s: float = DEFAULT_HOLD_S
    dt_s: float = DEFAULT_DT_S
    control_every: int = 1
    q0: tuple[float, ...] = tuple(float(x) for x in params.Q_ZERO_RAD)
    qf: tuple[float, ...] = tuple(float(x) for x in params.Q_GOAL_RAD)
    hardware: HardwareProfile = field(default_factory=lambda: get_hardware("ideal"))
    reference: Reference | None = None
    tool_m: tuple[float, ...] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        ref = self.reference
        if isinstance(ref, Mapping):
            ref = reference_from_dict(ref)
        if ref is not None and not isinstance(ref, Reference):
            raise ValueError(f"reference must be a pumactl.references.Reference, its plain "
                             f"data or None, got {short_repr(ref)}")
        object.__setattr__(self, "reference", ref)
        tool = tuple(vector("tool_m", self.tool_m, 3, scalar_ok=False).tolist())
        ref_tool = getattr(ref, "tool_m", None)
        if ref_tool is not None and any(ref_tool):
            if any(tool) and tool != tuple(ref_tool):
                raise ValueError(f"tool_m = {list(tool)} m differs from the reference's tool "
                                 f"point {list(ref_tool)} m")
            tool = tuple(ref_tool)
        object.__setattr__(self, "tool_m", tool)
        for name, value, kw in (("duration_s", self.duration_s, {"positive": True}),
                                ("hold_s", self.hold_s, {"nonnegative": True}),
                                ("dt_s", self.dt_s, {"positive": True})):
            if isinstance(value, (str, bytes, bool)):
                raise ValueError(f"{name} must be a real number, got {short_repr(value)}")
            object.__setattr__(self, name, finite_float(name, value, **kw))
        ce = self.control_every
        if isinstance(ce, bool) or not isinstance(ce, (int, np.integer)) or ce < 1:
            raise ValueError(f"control_every must be an integer >= 1, got {short_repr(ce)}")
        object.__setattr__(self, "control_every", int(ce))
        hw = get_hardware(self.hardware)
        object.__setattr__(self, "hardware", hw)
        if hw.servo_period_s is not None:
            self._take_servo_period(hw)
        if ref is not None:
            steps = math.ceil(ref.duration_s / self.dt_s - 1e-9)
            object.__setattr__(self, "duration_s", steps * self.dt_s)
            object.__setattr__(self, "q0", tuple(ref.q_start.tolist()))
            object.__setattr__(self, "qf", tuple(ref.q_end.tolist()))
        object.__setattr__(self, "q0", _tuple6("q0", self.q0))
        object.__setattr__(self, "qf", _tuple6("qf", self.qf))
        whole_steps("duration_s", self.duration_s, self.dt_s)
        n = self.n_steps
        if n > MAX_STEPS:
            raise ValueError(f"duration_s + hold_s = {self.duration_s + self.hold_s:g} s at dt_s "
                             f"= {self.dt_s:g} s is {n:,} steps; at most {MAX_STEPS:,} allowed")
        if self.control_every >= n:
            raise ValueError(f"control_every = {self.control_every} is not shorter than the "
                             f"run ({n} steps): the loop would run open-loop")
        lag = self.hardware.delay_periods * self.control_every
        if lag >= n:
            raise ValueError(f"hardware delay_periods = {self.hardware.delay_periods} control "
                             f"periods ({lag} steps) is not shorter than the run ({n} steps): "
                             "no computed torque would reach the plant")

    def _take_servo_period(self, hw: HardwareProfile) -> None:
        """A profile with a ``servo_period_s``: ``dt_s = servo_period_s / control_every``
        (refused if another ``dt_s`` than the default was asked for), the move and the hold
        rounded up to whole steps of it."""
        dt = hw.servo_period_s / self.control_every
        if self.dt_s != DEFAULT_DT_S and not math.isclose(self.dt_s, dt, rel_tol=1e-12):
            raise ValueError(f"dt_s = {self.dt_s:g} s does not fit hardware {hw.name!r}, "
                             f"whose servo period is {hw.servo_period_s:g} s: dt_s must be "
                             f"servo_period_s / control_every = {dt:g} s (or left out)")
        object.__setattr__(self, "dt_s", dt)
        for name in ("duration_s", "hold_s"):
            steps = math.ceil(getattr(self, name) / dt - 1e-9)
            object.__setattr__(self, name, steps * dt)

    # ------------------------------------------------------------------ derived

    @property
    def n_steps(self) -> int:
        """Physics steps ``N = (duration_s + hold_s) / dt_s``."""
        return whole_steps("duration_s + hold_s", self.duration_s + self.hold_s, self.dt_s)

    @property
    def ctrl_dt_s(self) -> float:
        """Control period ``control_every · dt_s`` [s]."""
        return self.control_every * self.dt_s

    @property
    def q0_rad(self) -> NDArray[np.float64]:
        return np.array(self.q0)

    @property
    def qf_rad(self) -> NDArray[np.float64]:
        return np.array(self.qf)

    @property
    def time_s(self) -> NDArray[np.float64]:
        """Sample times ``k·dt_s``, ``k = 0..N`` [s]."""
        return np.arange(self.n_steps + 1) * self.dt_s

    def replace(self, **changes: Any) -> RunConfig:
        """A copy with some fields changed (validated again); ``self`` when every change is a
        timing field given the value it already has (frozen: nothing can tell them apart)."""
        unknown = [k for k in changes if k not in {f.name for f in dataclasses.fields(self)}]
        if unknown:
            raise ValueError(f"unknown RunConfig field {unknown[0]!r}; valid: "
                             f"{', '.join(f.name for f in dataclasses.fields(self))}")
        if all(k in _SCALAR_FIELDS and type(v) is type(getattr(self, k))
               and v == getattr(self, k) for k, v in changes.items()):
            return self
        if changes.get("reference", self.reference) is not None:
            clash = [k for k in ("q0", "qf", "duration_s") if k in changes
                     and not np.array_equal(np.asarray(changes[k], dtype=float),
                                            np.asarray(getattr(self, k), dtype=float))]
            if clash:
                raise ValueError(f"{clash[0]} comes from the reference (its start, end and "
                                 f"length): give {clash[0]} or a reference, not both")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON-ready); :meth:`from_dict` reads it back."""
        out = {"duration_s": self.duration_s, "hold_s": self.hold_s, "dt_s": self.dt_s,
               "control_every": self.control_every, "q0_rad": list(self.q0),
               "qf_rad": list(self.qf), "hardware": self.hardware.to_dict()}
        if self.reference is not None:
            out["reference"] = self.reference.to_dict()
        if any(self.tool_m):
            out["tool_m"] = list(self.tool_m)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunConfig:
        """Inverse of :meth:`to_dict` (``q0``/``qf`` are also accepted as keys)."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a run configuration must be a mapping, got "
                             f"{type(data).__name__}")
        d = dict(data)
        for k in ("q0", "qf"):
            if f"{k}_rad" in d:
                d[k] = d.pop(f"{k}_rad")
        hw = d.get("hardware")
        if isinstance(hw, Mapping):
            d["hardware"] = HardwareProfile.from_dict(hw, source="hardware")
        valid = {f.name for f in dataclasses.fields(cls)}
        unknown = [k for k in d if k not in valid]
        if unknown:
            raise ValueError(f"unknown run configuration field {unknown[0]!r}; valid: "
                             f"{', '.join(sorted(valid))}")
        return cls(**d)

    def describe(self) -> str:
        """One line for humans."""
        extra = "" if self.control_every == 1 else f", control every {self.control_every} steps"
        ref = "" if self.reference is None else f" ({self.reference.describe()})"
        return (f"{self.duration_s:g} s move{ref} + {self.hold_s:g} s hold, dt {self.dt_s:g} s"
                f"{extra}, hardware {self.hardware.name}")
