"""Hardware profiles: what the real arm's actuators and sensors do to a controller.

A :class:`HardwareProfile` says how the controller's view of the plant and its command to the
plant differ from the ideal (exact ``q`` and ``qd`` read from MuJoCo, torque applied at once
and without limit). Its parts, in the order a control period sees them:

1. **Measurement of q** (:class:`Sensor`): seeded Gaussian noise of standard deviation
   ``q_noise_rad`` is added to the true joint angle, then the sum is quantised to the
   encoder's resolution ``2π / (counts_per_rev · |G|)`` rad at the joint (``counts_per_rev``
   per *motor* revolution, ``G`` the gear ratio of :data:`pumactl.params.GEAR_RATIO`):
   ``q_m = r · round((q + n) / r)``. So a measured angle is always a whole number of counts.
2. **Velocity estimate** (``velocity = "estimated"``): ``qd`` is not measured. A backward
   difference of the measured angles over the control period ``T``,
   ``v_k = (q_m[k] − q_m[k−1]) / T``, goes through a first-order low-pass filter (a discrete
   exponential smoother, the zero-order-hold discretisation of ``1/(τs + 1)`` with
   ``τ = 1/(2π·f_c)``): ``qd_m[k] = qd_m[k−1] + α·(v_k − qd_m[k−1])`` with
   ``α = 1 − exp(−2π·f_c·T)``. The filter starts at rest: ``q_m[−1] = q_m[0]`` and
   ``qd_m[−1] = 0`` (the arm starts at rest at ``q0``). With ``velocity = "measured"``
   ``qd`` is read exactly (a tachometer with no noise).
3. **Delay** of ``delay_periods`` whole control periods: the torque computed from the
   measurement at control step ``k`` is applied at control step ``k + d`` (a ring buffer);
   for the first ``d`` periods the plant gets the first computed torque (the amplifier holds
   its first command while the pipeline fills).
4. **Saturation** at the plant: each joint's torque is clipped to ``±torque_limit_nm``
   (MuJoCo's ``ctrlrange`` on the plant's motors enforces the same limits). The controller
   does not know the limits: its nominal model has none.

5. **Speed limits** (checked, not enforced): a sample whose plant joint speed ``|qd_j|``
   exceeds ``speed_limit_rad_s[j]`` counts against the run
   (``speed_limit_fraction`` in :mod:`pumactl.metrics`); the plant is not slowed down.

The ``ideal`` profile turns every part off and gives bit-identical results to a run without
any profile. The ``puma`` profile holds the real arm's constraints, from these sources:

* **encoders**: 1000, 800, 1000, 1000, 1000, 500 counts per *motor* revolution (Corke 1996,
  *Visual Control of Robot Manipulators*, ch. 2, the PUMA 560 tables). With the gear ratios
  of :data:`pumactl.params.GEAR_RATIO` that is 173.92, 239.59, 149.18, 211.21, 199.79,
  106.51 counts per joint degree, the figures of an independent 1990 listing
  (:data:`PUMA_COUNTS_PER_JOINT_DEG_1990`): a resolution at the joint of 1.00e-4, 7.28e-5,
  1.17e-4, 8.26e-5, 8.74e-5, 1.64e-4 rad (0.00575, 0.00417, 0.00670, 0.00473, 0.00501,
  0.00939°). Until this profile was sourced it assumed 1000 counts on every joint;
* **torque limits** ``[97.6, 186.4, 89.4, 24.2, 20.1, 21.3]`` N·m: the figures commonly
  quoted from Armstrong, Khatib & Burdick (1986), Table 7, kept as they were. Stated
  against the current loop's bound ``Km·I_max·|G|`` (Corke 1996: torque constants
  :data:`PUMA_TORQUE_CONSTANT_NM_PER_A`, current-loop limits :data:`PUMA_CURRENT_LIMIT_A`;
  :func:`current_loop_torque_nm`): 125.5, 215.6, 111.7, 22.7, 22.8, 18.4 N·m. On joints 1–3
  the quoted limits lie 22, 14 and 20 % below it (the motor's Coulomb friction through the gear,
  ``|G|·Tc``, 25, 14 and 7 N·m, and gear losses take part of it); on joints 4 and 6 they lie
  7 % and 16 % above it, so a wrist command the quoted limit passes could not be produced by
  the amplifier. They are kept because every PUMA study quotes them and the wrist torques
  stay far below either figure (the four paper laws' default peaks in the paper's four
  scenarios on this profile: at most 7.4, 8.2 and 0.21 N·m on joints 4–6, ``pumactl bench
  --controllers pd,pid,flc,fpid --hardware puma``), so the smaller bound would change no such
  run; ``PUMA_TORQUE_LIMITS_NM`` is the single place to change them;
* **joint speed limits** 1.92, 1.51, 2.40, 5.34, 5.09, 5.74 rad/s (Corke 1996, ch. 2;
  :data:`pumactl.params.JOINT_SPEED_LIMIT_RAD_S`, which the references also use);
* **servo period**: the real controller samples every 924 µs (Corke 1996, ch. 2;
  :data:`PUMA_SERVO_PERIOD_S`). The ``puma`` profile keeps the 1 ms control period of every
  run so far; the ``puma-924us`` profile is the same profile with ``servo_period_s`` set, so a
  run on it steps the plant and the controller every 924 µs (see ``servo_period_s`` below);
* ``q`` noise of 1e-5 rad standard deviation (about a tenth of a count: electrical jitter on
  the encoder edges; it decorrelates the quantisation error), seed 0: an assumption;
* velocity estimated with ``f_c = 50 Hz`` (``τ = 3.2 ms``): the arm has no tachometer (Corke
  1996), so ``qd`` comes from the encoders. 50 Hz is our choice: well above the 10 rad/s
  (1.6 Hz) closed-loop bandwidth of the default gains, low enough to smooth the difference
  of single counts (one count over 1 ms is 0.07–0.16 rad/s of velocity);
* one control period of delay (the torque is computed from the sample taken one period
  before it is applied, as in a controller that reads the encoders, computes, and writes the
  DACs at the next tick): an assumption.

``servo_period_s`` (``None`` by default): the control period the hardware imposes [s]. A run
on a profile that sets it uses ``dt_s = servo_period_s / control_every`` and rounds its move
and hold up to whole steps (:class:`pumactl.config.RunConfig`); a run that asks for another
``dt_s`` is refused.

Custom profiles are JSON files with the same fields (see :meth:`HardwareProfile.from_dict`);
every field is validated and unknown fields are refused.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pumactl import params
from pumactl._validate import finite_float, short_repr, vector
from pumactl.io import read_json_file

__all__ = [
    "FIELDS", "HARDWARE", "HardwareProfile", "PUMA_COUNTS_PER_JOINT_DEG_1990",
    "PUMA_CURRENT_LIMIT_A", "PUMA_ENCODER_COUNTS_PER_REV", "PUMA_SERVO_PERIOD_S",
    "PUMA_TORQUE_CONSTANT_NM_PER_A", "PUMA_TORQUE_LIMITS_NM", "Sensor", "TorquePath",
    "current_loop_torque_nm", "get_hardware",
]

PUMA_TORQUE_LIMITS_NM = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])
"""Joint torque limits [N·m], quoted from Armstrong, Khatib & Burdick (1986), Table 7."""

PUMA_ENCODER_COUNTS_PER_REV = np.array([1000.0, 800.0, 1000.0, 1000.0, 1000.0, 500.0])
"""Encoder counts per motor revolution, joints 1–6 (Corke 1996, *Visual Control of Robot
Manipulators*, ch. 2)."""

PUMA_COUNTS_PER_JOINT_DEG_1990 = np.array([173.92, 239.59, 149.18, 211.21, 199.79, 106.51])
"""Encoder counts per joint degree from an independent 1990 listing: equal to
``PUMA_ENCODER_COUNTS_PER_REV · |G| / 360`` to the listing's 5 digits (a cross-check of the
counts and the gear ratios)."""

PUMA_TORQUE_CONSTANT_NM_PER_A = np.array([0.227, 0.228, 0.238, 0.0675, 0.0718, 0.0534])
"""Motor torque constants ``Km`` [N·m/A], joints 1–6 (Corke 1996, ch. 2)."""

PUMA_CURRENT_LIMIT_A = np.array([8.83, 8.77, 8.74, 4.42, 4.42, 4.49])
"""Current-loop limits ``I_max`` [A], joints 1–6 (Corke 1996, ch. 2)."""

PUMA_SERVO_PERIOD_S = 924e-6
"""The PUMA controller's servo period [s] (Corke 1996, ch. 2); the ``puma-924us`` profile's
``servo_period_s``."""


def current_loop_torque_nm() -> NDArray[np.float64]:
    """The largest joint torque the current loop allows, ``Km · I_max · |G|`` [N·m] (motor
    side, before friction and gear losses): 125.5, 215.6, 111.7, 22.7, 22.8, 18.4."""
    return PUMA_TORQUE_CONSTANT_NM_PER_A * PUMA_CURRENT_LIMIT_A * np.abs(params.GEAR_RATIO)


VELOCITY_MODES = ("measured", "estimated")

MAX_DELAY_PERIODS: int = 10_000
"""Largest ``delay_periods`` accepted (10 s at a 1 ms control period; the ring buffer holds
one torque per period)."""
MAX_ENCODER_COUNTS_PER_REV: float = 2.0**32
"""Largest ``encoder_counts_per_rev`` accepted (a 32-bit count; real encoders have <= 2^24)."""

FIELDS: dict[str, str] = {
    "name": "profile name (string)",
    "description": "one sentence for humans (string)",
    "torque_limit_nm": "joint torque limits [N·m]: null (unlimited), a number or 6 numbers > 0",
    "encoder_counts_per_rev": "encoder counts per motor revolution: null (exact q), a number "
                              "or 6 numbers in (0, 2^32]",
    "q_noise_rad": "standard deviation of Gaussian noise on q [rad]: a number or 6 numbers "
                   ">= 0 (0: none)",
    "noise_seed": "seed of the q noise: an integer >= 0",
    "velocity": "'measured' (exact qd) or 'estimated' (backward difference + low-pass)",
    "velocity_filter_hz": "cut-off f_c of the velocity low-pass [Hz], > 0 (used when "
                          "velocity is 'estimated')",
    "delay_periods": f"control delay in whole control periods: an integer 0..{MAX_DELAY_PERIODS}",
    "speed_limit_rad_s": "joint speed limits [rad/s] a run is checked against (not enforced): "
                         "null (none), a number or 6 numbers > 0",
    "servo_period_s": "control period the hardware imposes [s]: null (the run's), or a "
                      "number > 0 (the run then uses dt_s = servo_period_s / control_every)",
}
"""Fields of a profile (and of a profile JSON file) and what each accepts."""


def _optional_vector(name: str, value: Any) -> NDArray[np.float64] | None:
    if value is None:
        return None
    return vector(name, value, positive=True)


def _whole(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and math.isfinite(value) and value == int(value):
            value = int(value)
        else:
            raise ValueError(f"{name} must be a whole number >= 0, got {short_repr(value)}")
    if value < 0:
        raise ValueError(f"{name} must be a whole number >= 0, got {value}")
    return int(value)


@dataclass(frozen=True, eq=False)
class HardwareProfile:
    """Actuator and sensor limits of the plant (see the module docstring for the model).

    Attributes:
        name: profile name (``ideal``, ``puma`` or a custom one).
        description: one sentence for humans.
        torque_limit_nm: (6,) joint torque limits [N·m], or ``None`` (unlimited).
        encoder_counts_per_rev: (6,) encoder counts per motor revolution, or ``None`` (``q``
            exact).
        q_noise_rad: (6,) standard deviation of the noise on ``q`` [rad], ≥ 0.
        noise_seed: seed of the noise generator.
        velocity: ``"measured"`` (exact ``qd``) or ``"estimated"``.
        velocity_filter_hz: the low-pass cut-off ``f_c`` [Hz] of the velocity estimate.
        delay_periods: control delay in whole control periods.
        speed_limit_rad_s: (6,) joint speed limits [rad/s] the run is checked against, or
            ``None``.
        servo_period_s: the control period the hardware imposes [s], or ``None`` (the run's
            own).
    """

    name: str = "ideal"
    description: str = "Ideal actuators and sensors: exact q and qd, no delay, no torque limit."
    torque_limit_nm: NDArray[np.float64] | None = None
    encoder_counts_per_rev: NDArray[np.float64] | None = None
    q_noise_rad: NDArray[np.float64] = field(default_factory=lambda: np.zeros(6))
    noise_seed: int = 0
    velocity: str = "measured"
    velocity_filter_hz: float = 50.0
    delay_periods: int = 0
    speed_limit_rad_s: NDArray[np.float64] | None = None
    servo_period_s: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"name must be a non-empty string, got {short_repr(self.name)}")
        if not isinstance(self.description, str):
            raise ValueError(f"description must be a string, got {short_repr(self.description)}")
        set_ = object.__setattr__
        set_(self, "torque_limit_nm", _optional_vector("torque_limit_nm", self.torque_limit_nm))
        set_(self, "encoder_counts_per_rev",
             _optional_vector("encoder_counts_per_rev", self.encoder_counts_per_rev))
        set_(self, "q_noise_rad", vector("q_noise_rad", self.q_noise_rad, nonnegative=True))
        set_(self, "noise_seed", _whole("noise_seed", self.noise_seed))
        if self.velocity not in VELOCITY_MODES:
            raise ValueError(f"velocity must be one of {', '.join(VELOCITY_MODES)}, got "
                             f"{short_repr(self.velocity)}")
        set_(self, "velocity_filter_hz",
             finite_float("velocity_filter_hz", self.velocity_filter_hz, positive=True))
        set_(self, "delay_periods", _whole("delay_periods", self.delay_periods))
        if self.delay_periods > MAX_DELAY_PERIODS:
            raise ValueError(f"delay_periods must be at most {MAX_DELAY_PERIODS} control "
                             f"periods, got {self.delay_periods}")
        set_(self, "speed_limit_rad_s",
             _optional_vector("speed_limit_rad_s", self.speed_limit_rad_s))
        if self.servo_period_s is not None:
            if isinstance(self.servo_period_s, (str, bytes, bool)):
                raise ValueError(f"servo_period_s must be null or a number > 0 [s], got "
                                 f"{short_repr(self.servo_period_s)}")
            set_(self, "servo_period_s",
                 finite_float("servo_period_s", self.servo_period_s, positive=True))
        counts = self.encoder_counts_per_rev
        if counts is not None and np.any(counts > MAX_ENCODER_COUNTS_PER_REV):
            raise ValueError(f"encoder_counts_per_rev must be at most 2^32 = "
                             f"{MAX_ENCODER_COUNTS_PER_REV:.0f} counts per revolution, got "
                             f"{counts.tolist()}")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, HardwareProfile):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(json.dumps(self.to_dict(), sort_keys=True))

    # ------------------------------------------------------------------ derived properties

    @property
    def is_ideal(self) -> bool:
        """True when every part is off: the step loop then reads the plant's state exactly."""
        return (self.torque_limit_nm is None and self.encoder_counts_per_rev is None
                and not np.any(self.q_noise_rad) and self.velocity == "measured"
                and self.delay_periods == 0 and self.speed_limit_rad_s is None
                and self.servo_period_s is None)

    @property
    def measures_exactly(self) -> bool:
        """True when the controller sees the plant's exact ``q`` and ``qd``."""
        return (self.encoder_counts_per_rev is None and not np.any(self.q_noise_rad)
                and self.velocity == "measured")

    @property
    def resolution_rad(self) -> NDArray[np.float64] | None:
        """Encoder resolution at each joint ``2π/(counts·|G|)`` [rad], or ``None``."""
        if self.encoder_counts_per_rev is None:
            return None
        return 2.0 * np.pi / (self.encoder_counts_per_rev * np.abs(params.GEAR_RATIO))

    # ------------------------------------------------------------------ plain data

    def to_dict(self) -> dict[str, Any]:
        """The profile as plain data (JSON-ready; what ``simulate --json`` reports)."""
        def arr(a: NDArray[np.float64] | None) -> list[float] | None:
            return None if a is None else [float(x) for x in a]

        return {
            "name": self.name, "description": self.description,
            "torque_limit_nm": arr(self.torque_limit_nm),
            "encoder_counts_per_rev": arr(self.encoder_counts_per_rev),
            "q_noise_rad": arr(self.q_noise_rad), "noise_seed": self.noise_seed,
            "velocity": self.velocity, "velocity_filter_hz": self.velocity_filter_hz,
            "delay_periods": self.delay_periods,
            "speed_limit_rad_s": arr(self.speed_limit_rad_s),
            "servo_period_s": self.servo_period_s,
            "resolution_rad": arr(self.resolution_rad),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "profile") -> HardwareProfile:
        """A profile from plain data with the fields of :data:`FIELDS`.

        Missing fields take the ideal profile's values; ``resolution_rad`` (derived, as
        written by :meth:`to_dict`) is accepted and checked against the encoder counts.

        Raises:
            ValueError: not a mapping, an unknown field, or a field with a bad value (the
                message names ``source`` and the field).
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"{source}: a hardware profile must be a JSON object, got "
                             f"{type(data).__name__}")
        unknown = sorted(set(data) - set(FIELDS) - {"resolution_rad"})
        if unknown:
            raise ValueError(f"{source}: unknown hardware field {unknown[0]!r}; valid: "
                             f"{', '.join(FIELDS)}")
        kwargs = {k: v for k, v in data.items() if k != "resolution_rad"}
        kwargs.setdefault("name", "custom")
        kwargs.setdefault("description", f"custom hardware profile from {source}")
        try:
            profile = cls(**kwargs)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None
        if "resolution_rad" in data and data["resolution_rad"] is not None:
            given = vector("resolution_rad", data["resolution_rad"], positive=True)
            derived = profile.resolution_rad
            if derived is None or not np.allclose(given, derived, rtol=1e-9, atol=0.0):
                raise ValueError(f"{source}: resolution_rad does not follow from "
                                 "encoder_counts_per_rev and the gear ratios; give the counts")
        return profile

    @classmethod
    def from_json(cls, path: str | Path) -> HardwareProfile:
        """Read a profile from a JSON file (see :meth:`from_dict`)."""
        data = read_json_file(path, "hardware profile")
        return cls.from_dict(data, source=str(path))


_PUMA = HardwareProfile(
    name="puma",
    description="The real PUMA 560's constraints: AKB torque limits (quoted), Corke's encoder "
                "counts and joint speed limits, 1e-5 rad q noise, velocity from a 50 Hz "
                "filtered difference (no tachometer), one control period of delay.",
    torque_limit_nm=PUMA_TORQUE_LIMITS_NM.copy(),
    encoder_counts_per_rev=PUMA_ENCODER_COUNTS_PER_REV.copy(),
    q_noise_rad=np.full(6, 1e-5),
    noise_seed=0,
    velocity="estimated",
    velocity_filter_hz=50.0,
    delay_periods=1,
    speed_limit_rad_s=params.JOINT_SPEED_LIMIT_RAD_S.copy(),
)

HARDWARE: dict[str, HardwareProfile] = {
    "ideal": HardwareProfile(),
    "puma": _PUMA,
    "puma-924us": dataclasses.replace(
        _PUMA, name="puma-924us", servo_period_s=PUMA_SERVO_PERIOD_S,
        description=_PUMA.description[:-1] + ", at the real controller's 924 µs servo period."),
}
"""Named hardware profiles."""


def get_hardware(spec: str | Path | HardwareProfile | Mapping[str, Any] | None
                 ) -> HardwareProfile:
    """A profile by name (``ideal``, ``puma``), from a JSON file path, a dict, or itself.

    ``None`` is the ideal profile.

    Raises:
        ValueError: an unknown name (lists the valid ones and says a file needs ``.json``), an
            unreadable file or a bad field.
    """
    if spec is None:
        return HARDWARE["ideal"]
    if isinstance(spec, HardwareProfile):
        return spec
    if isinstance(spec, Mapping):
        return HardwareProfile.from_dict(spec)
    if isinstance(spec, Path) or (isinstance(spec, str) and spec.lower().endswith(".json")):
        return HardwareProfile.from_json(spec)
    if isinstance(spec, str) and spec in HARDWARE:
        return HARDWARE[spec]
    raise ValueError(f"unknown hardware profile {short_repr(spec)}; valid: "
                     f"{', '.join(HARDWARE)}, or a FILE.json with the fields "
                     f"{', '.join(FIELDS)}")


class Sensor:
    """What the controller measures: quantised, noisy ``q`` and estimated ``qd``.

    One instance per run; :meth:`measure` is called once per control period, in order.

    Args:
        profile: the hardware profile.
        ctrl_dt: the control period ``T`` [s].
        n: number of parallel runs (1 for the serial loop; the lockstep loop uses ``N``).
            Arrays are then ``(n, 6)``; with ``n = 1`` :meth:`measure` takes ``(6,)`` rows.
        seeds: per-run noise seeds (default: the profile's seed for every run).
    """

    def __init__(self, profile: HardwareProfile, ctrl_dt: float, n: int = 1,
                 seeds: ArrayLike | None = None) -> None:
        self.profile = profile
        self.ctrl_dt = finite_float("ctrl_dt", ctrl_dt, positive=True)
        self.n = int(n)
        self.resolution = profile.resolution_rad
        self.noise = profile.q_noise_rad if np.any(profile.q_noise_rad) else None
        self.estimate = profile.velocity == "estimated"
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * profile.velocity_filter_hz * self.ctrl_dt)
        seed_list = ([profile.noise_seed] * self.n if seeds is None
                     else [int(s) for s in np.atleast_1d(seeds)])
        if len(seed_list) != self.n:
            raise ValueError(f"seeds must have {self.n} entries, got {len(seed_list)}")
        # one generator per distinct seed (runs with equal seeds draw equal noise, so the
        # batch draws it once and repeats it: bit-identical to a generator per run)
        unique = list(dict.fromkeys(seed_list))
        self._rngs = [np.random.default_rng(s) for s in unique]
        self._rng_of_run = np.array([unique.index(s) for s in seed_list], dtype=np.intp)
        self._one_rng = len(unique) == 1
        self._z_unique = np.zeros((len(unique), 6))
        self._q_prev = np.zeros((self.n, 6))
        self._qd = np.zeros((self.n, 6))
        self._q = np.zeros((self.n, 6))
        self._z = np.zeros((self.n, 6))
        self._raw = np.zeros((self.n, 6))
        self._started = False

    def measure(self, q: NDArray[np.float64], qd: NDArray[np.float64],
                out: NDArray[np.float64]) -> NDArray[np.float64]:
        """Write the measured ``(q_m, qd_m)`` into ``out`` ((2, 6), or (2, n, 6)).

        Args:
            q: true joint angles [rad], (6,) or (n, 6).
            qd: true joint velocities [rad/s], same shape.
            out: receives the measurement: ``out[0]`` angles [rad], ``out[1]`` velocities
                [rad/s].
        """
        q_m, z = self._q, self._z
        q_m[...] = np.reshape(q, (self.n, 6))
        if self.noise is not None:
            if self._one_rng:  # the usual case: every run draws the same noise
                self._rngs[0].standard_normal(out=z[0])
                z[1:] = z[0]
            else:
                zu = self._z_unique
                for row, rng in zip(zu, self._rngs, strict=True):
                    rng.standard_normal(out=row)
                z[...] = zu[self._rng_of_run]
            np.multiply(z, self.noise, out=z)
            np.add(q_m, z, out=q_m)
        if self.resolution is not None:
            np.divide(q_m, self.resolution, out=q_m)
            np.round(q_m, out=q_m)
            np.multiply(self.resolution, q_m, out=q_m)
        if self.estimate:
            if not self._started:
                self._q_prev[...] = q_m
                self._started = True
            raw = self._raw
            np.subtract(q_m, self._q_prev, out=raw)
            np.divide(raw, self.ctrl_dt, out=raw)
            np.subtract(raw, self._qd, out=raw)
            np.multiply(raw, self.alpha, out=raw)
            np.add(self._qd, raw, out=self._qd)
            self._q_prev[...] = q_m
            qd_m = self._qd
        else:
            qd_m = np.reshape(qd, (self.n, 6))
        out[0] = q_m.reshape(np.shape(out[0]))
        out[1] = qd_m.reshape(np.shape(out[1]))
        return out


class TorquePath:
    """From the computed torque to the plant: delay ring buffer, then saturation.

    Args:
        profile: the hardware profile.
        n: number of parallel runs; arrays are ``(n, 6)`` (``(6,)`` rows when ``n = 1``).
    """

    def __init__(self, profile: HardwareProfile, n: int = 1) -> None:
        self.delay = profile.delay_periods
        self.limit = profile.torque_limit_nm
        self.n = int(n)
        self._ring = np.zeros((self.delay + 1, self.n, 6))
        self._count = 0
        self._neg = None if self.limit is None else -self.limit

    def apply(self, tau_cmd: NDArray[np.float64], out: NDArray[np.float64]
              ) -> NDArray[np.float64]:
        """Push the command computed now; write the torque to apply now into ``out``.

        Args:
            tau_cmd: torque the controller computed this control period [N·m].
            out: receives the torque applied to the plant [N·m] (delayed, then clipped).
        """
        cmd = np.reshape(tau_cmd, (self.n, 6))
        d = self.delay
        if d == 0:
            applied = cmd
        else:
            if self._count == 0:
                self._ring[...] = cmd  # the pipeline fills with the first command
            slot = self._count % (d + 1)
            self._ring[slot] = cmd
            applied = self._ring[(self._count - d) % (d + 1)] if self._count >= d \
                else self._ring[0]
            self._count += 1
        shaped = np.reshape(out, (self.n, 6))
        if self.limit is not None:
            np.clip(applied, self._neg, self.limit, out=shaped)
        else:
            shaped[...] = applied
        return out
