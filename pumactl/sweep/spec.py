"""What a sweep run is: :class:`RunSpec`, its ranges, grids and random samples, the columns.

See :mod:`pumactl.sweep` for the meaning of each field.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from pumactl import moves, params
from pumactl.config import DEFAULT_DT_S, DEFAULT_DURATION_S, DEFAULT_HOLD_S
from pumactl.controllers.registry import get_controller
from pumactl.hardware import HARDWARE, HardwareProfile, get_hardware
from pumactl.metrics import METRIC_KEYS
from pumactl.params_file import check_params

PAPER_DISTURBANCE_SCALE: float = 0.1
"""``disturbance_scale`` of the paper's ``tau_d`` (10 % of the move's peak torque)."""

NOISE_BANDWIDTH_HZ: float = 5.0
"""Cut-off of the band-limited noise disturbance [Hz]."""

SINE_FREQUENCY_HZ: float = 1.0
"""Frequency of a ``sine`` disturbance [Hz] (as the named ``sine`` scenario)."""

DT_S: float = DEFAULT_DT_S
"""Control period of every sweep run [s], and its default physics step (the model's
timestep): a spec's ``dt_s`` may be a whole fraction of it (:data:`MAX_SUBSTEPS` at most)."""
MAX_SUBSTEPS: int = 100
"""Most physics steps per control period of a spec (``dt_s`` ≥ 10 µs)."""

RANGES: dict[str, tuple[float, float]] = {
    "payload_kg": (0.0, 10.0),
    "disturbance_scale": (0.0, 0.5),
    "mass_error": (-0.2, 0.2),
    "gain_scale": (0.1, 10.0),
    "noise_scale": (0.0, 0.5),
    "duration_s": (0.001, 600.0),
    "hold_s": (0.0, 600.0),
    "payload_x_m": (-0.2, 0.2),
    "payload_y_m": (-0.2, 0.2),
    "payload_z_m": (-0.2, 0.2),
}
"""Allowed closed range ``[lo, hi]`` of each float field of :class:`RunSpec`."""

SEED_MAX = 2**63 - 1

MAX_RANDOM_SAMPLES: int = 100_000
"""Most samples ``pumactl sweep --random N`` draws in one go (each is a run per controller;
at ~1 s a run, 100 000 samples of 3 controllers are ~3.5 core-days)."""

SAMPLE_FIELDS: tuple[str, ...] = (
    "payload_kg", "disturbance_scale", "mass_error", "gain_scale", "noise_scale",
)
"""Fields :func:`random_sample` can draw; always drawn in this order."""


def _controller_name(value: Any) -> str:
    return get_controller(value).name


def _check_range(name: str, value: Any) -> float:
    lo, hi = RANGES[name]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise ValueError(f"{name} must be a real number in [{lo:g}, {hi:g}], got {value!r}")
    x = float(value)
    if not (math.isfinite(x) and lo <= x <= hi):
        raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], got {value!r}")
    return x + 0.0  # -0.0 -> 0.0, so that equal runs have equal keys


def physics_step(value: Any, name: str = "dt_s") -> float:
    """``value`` [s] checked as a spec's physics step: ``DT_S / n`` for a whole ``n`` in
    ``[1, MAX_SUBSTEPS]`` (the control period stays :data:`DT_S`); returned as exactly
    ``DT_S / n`` (so that equal steps have equal keys), or ``ValueError`` naming ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise ValueError(f"{name} must be a real number [s], got {value!r}")
    x = float(value)
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be > 0 s, got {value!r}")
    n = round(DT_S / x)
    if not 1 <= n <= MAX_SUBSTEPS or abs(DT_S / x - n) > 1e-6 * n:
        raise ValueError(f"{name} = {x:g} s must divide the control period {DT_S:g} s "
                         f"({DT_S:g} s / n for a whole n in 1..{MAX_SUBSTEPS}: 0.001, "
                         f"0.0005, 0.00025, ...)")
    return DT_S if n == 1 else DT_S / n


def spec_control_every(spec: Any) -> int:
    """Physics steps per control period of ``spec`` (``DT_S / spec.dt_s``)."""
    return int(round(DT_S / spec.dt_s))


def _whole_steps(name: str, value: float) -> None:
    n = value / DT_S
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise ValueError(
            f"{name} must be a whole number of {DT_S * 1000:g} ms steps, got {value!r}")


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run of a sweep. Every field is range-checked on construction.

    Attributes:
        controller: ``"pd"``, ``"pid"`` or ``"flc"``.
        payload_kg: payload on the plant's link 6 [kg], in [0, 10].
        disturbance_scale: constant joint disturbance as a fraction of the move's peak
            torque, in [0, 0.5]; 0.1 is the paper's ``tau_d``.
        mass_error: relative error of the nominal model's link masses and inertias, in
            [−0.2, 0.2]; +0.2 means the controller believes they are 1.2× the plant's.
        gain_scale: factor on the controller's default gains, in [0.1, 10].
        noise_scale: RMS of the band-limited noise disturbance as a fraction of the peak
            torque, in [0, 0.5] (0: none).
        seed: seed of the noise disturbance, an integer in [0, 2**63 − 1].
        duration_s: length of the move [s], in [0.001, 600], whole 1 ms steps.
        hold_s: time the goal is held after the move [s], in [0, 600], whole 1 ms steps.
        hardware: a built-in hardware profile name (``ideal``, ``puma``) or a custom
            profile as canonical JSON (``HardwareProfile.to_dict``).
        params: the controller's base parameters as canonical JSON (``""``: the registry's
            defaults); ``gain_scale`` multiplies them.
        disturbance_kind: the time shape of the ``disturbance_scale`` torque: ``constant``
            (the paper's), ``step`` (zero until half the move, ``duration_s / 2``, then
            constant) or ``sine`` (1 Hz, the torque as amplitude).
        payload_x_m, payload_y_m, payload_z_m: where the payload sits in the link-6 frame
            [m], each in [−0.2, 0.2]; default the paper's ``[0, 0, 0.1]``.
        dt_s: the physics step [s] (the plant's timestep): :data:`DT_S` (1 ms, default) or a
            whole fraction ``DT_S / n`` of it (``n`` ≤ :data:`MAX_SUBSTEPS`). The controller
            still runs every :data:`DT_S` (``control_every = n``: :func:`spec_control_every`)
            and a disturbance is still the 1 ms grid's, held over the ``n`` steps
            (:func:`~pumactl.sweep.runs.spec_scenario`), so a finer ``dt_s`` changes the
            plant's integration only.
        move: what the arm follows: ``""`` (default) the paper's ``jtraj(q0, qf)`` over
            ``duration_s``; else a reference's plain data as canonical JSON
            (:meth:`pumactl.references.Reference.to_dict`, e.g. a drawn move of
            :func:`pumactl.moves.draw_move`: a ``joint`` move or a ``cartesian`` line),
            which sets the start, the goal and the path; ``duration_s`` must then be its
            duration.
        link_mass_errors: ``""`` (default: every link's error is ``mass_error``) or six
            relative errors, one per link (j1–j6), as canonical JSON, each in [−0.2, 0.2]:
            link ``i``'s mass and inertia in the nominal model are ``1 + e_i`` times the
            plant's. ``mass_error`` must then be 0.
        disturbance_direction: ``""`` (default: the paper's ``tau_d`` direction) or six
            numbers of unit Euclidean norm as canonical JSON: the direction ``u`` of the
            disturbance in torque-limit-normalised coordinates. Its amplitude is then
            ``(disturbance_scale / 0.1)·‖tau_d ⊘ τ_lim‖·(u ⊙ τ_lim)`` [N·m] (``τ_lim`` the
            ``puma`` torque limits, ``⊘``/``⊙`` elementwise): the paper's disturbance has
            the same limit-normalised size in its own direction, where this is exactly
            ``(disturbance_scale / 0.1)·tau_d``. A noise disturbance's per-joint RMS is
            the same vector's magnitude with ``noise_scale``.
    """

    controller: str = "pd"
    payload_kg: float = 0.0
    disturbance_scale: float = 0.0
    mass_error: float = 0.0
    gain_scale: float = 1.0
    noise_scale: float = 0.0
    seed: int = 0
    duration_s: float = DEFAULT_DURATION_S
    hold_s: float = DEFAULT_HOLD_S
    hardware: str = "ideal"
    params: str = ""
    disturbance_kind: str = "constant"
    payload_x_m: float = 0.0
    payload_y_m: float = 0.0
    payload_z_m: float = 0.1
    dt_s: float = DT_S
    move: str = ""
    link_mass_errors: str = ""
    disturbance_direction: str = ""

    def __post_init__(self) -> None:
        if self.disturbance_kind not in DISTURBANCE_KINDS:
            raise ValueError(f"disturbance_kind must be one of {', '.join(DISTURBANCE_KINDS)}, "
                             f"got {self.disturbance_kind!r}")
        try:
            object.__setattr__(self, "controller", _controller_name(self.controller))
        except ValueError as exc:
            raise ValueError(f"controller: {exc}") from None
        object.__setattr__(self, "hardware", hardware_field(self.hardware))
        object.__setattr__(self, "params", params_field(self.controller, self.params))
        for name in RANGES:
            object.__setattr__(self, name, _check_range(name, getattr(self, name)))
        seed = self.seed
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) \
                or not 0 <= seed <= SEED_MAX:
            raise ValueError(f"seed must be an integer in [0, 2**63 - 1], got {seed!r}")
        object.__setattr__(self, "seed", int(seed))
        object.__setattr__(self, "dt_s", physics_step(self.dt_s))
        _whole_steps("duration_s", self.duration_s)
        _whole_steps("hold_s", self.hold_s)
        object.__setattr__(self, "move", move_field(self.move, self.duration_s))
        object.__setattr__(self, "link_mass_errors", link_errors_field(self.link_mass_errors))
        if self.link_mass_errors and self.mass_error != 0.0:
            raise ValueError(f"mass_error must be 0 when link_mass_errors is given (one or "
                             f"the other), got mass_error = {self.mass_error!r}")
        object.__setattr__(self, "disturbance_direction",
                           direction_field(self.disturbance_direction))

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (JSON-ready). Every field holds a str, int or float
        after construction, so this is ``dataclasses.asdict`` without its recursive copy
        (~30x cheaper; a sweep writes one per row)."""
        return {name: getattr(self, name) for name in _FIELD_NAMES}

    def key(self) -> str:
        """A stable 16-hex-digit identifier: a SHA-256 of the fields' canonical JSON.

        Equal specs have equal keys in every process and on every machine (floats are
        written with ``repr``, ``-0.0`` is normalised to ``0.0``). ``hardware`` and
        ``params`` enter only when they are not the defaults, so that the keys of tables
        written before those fields existed stay valid.
        """
        key = self.__dict__.get("_key")
        if key is None:  # computed once per spec (frozen: the fields never change)
            key = spec_key(self.to_dict())
            object.__setattr__(self, "_key", key)
        return key


_FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in fields(RunSpec))


def spec_key(values: Mapping[str, Any]) -> str:
    """:meth:`RunSpec.key` of a spec's field values (already normalised, as ``to_dict``)."""
    fields_ = {k: v for k, v in values.items()
               if k not in _LATER_DEFAULTS or v != _LATER_DEFAULTS[k]}
    text = json.dumps({"v": 1, **fields_}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


DISTURBANCE_KINDS: tuple[str, ...] = ("constant", "step", "sine")
"""Time shapes of a spec's ``disturbance_scale`` torque."""

_LATER_DEFAULTS: dict[str, Any] = {
    "hardware": "ideal", "params": "", "disturbance_kind": "constant",
    "payload_x_m": 0.0, "payload_y_m": 0.0, "payload_z_m": 0.1, "dt_s": DT_S,
    "move": "", "link_mass_errors": "", "disturbance_direction": "",
}
"""Fields added after the first sweep tables: left out of the key at these values."""


def hardware_field(value: Any) -> str:
    """A built-in profile name, or a custom profile as canonical JSON."""
    if isinstance(value, str) and value in HARDWARE:
        return value
    if isinstance(value, str) and value.startswith("{"):
        value = json.loads(value)
    profile = get_hardware(value)
    for name, builtin in HARDWARE.items():
        if profile == builtin:  # a built-in, however it was given (object, dict, file)
            return name
    data = profile.to_dict() if isinstance(profile, HardwareProfile) else dict(profile)
    data.pop("resolution_rad", None)
    return json.dumps(data, sort_keys=True, separators=(",", ":"))


def params_field(controller: str, value: Any) -> str:
    """The controller's base parameters as canonical JSON (``""`` for the defaults)."""
    if value in ("", None, {}):
        return ""
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except json.JSONDecodeError as exc:
            raise ValueError(f"params must be a JSON object, got {value[:80]!r}: {exc.msg}"
                             ) from None
    if not isinstance(value, Mapping):
        raise ValueError(f"params must be a mapping of parameter names to values, got "
                         f"{type(value).__name__}")
    check_params(controller, value, source="params", bounds=False)
    plain = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v)
             for k, v in value.items()}
    return json.dumps(plain, sort_keys=True, separators=(",", ":"))


def _six_numbers(name: str, value: Any) -> list[float]:
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{name} must be six numbers as JSON, got {value[:80]!r}: "
                             f"{exc.msg}") from None
    try:
        ok = not isinstance(value, (str, bytes, Mapping)) and len(value) == 6 and all(
            not isinstance(v, (bool, np.bool_)) and isinstance(v, (int, float, np.number))
            for v in value)
    except TypeError:
        ok = False
    if not ok:
        raise ValueError(f"{name} must be six numbers (one per joint or link), got "
                         f"{str(value)[:80]!r}")
    out = [float(v) + 0.0 for v in value]  # -0.0 -> 0.0
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} must be finite, got {out}")
    return out


def _unset(value: Any) -> bool:
    """``""`` or ``None`` (never compares an array elementwise)."""
    return value is None or (isinstance(value, str) and value == "")


def _json_list(values: Sequence[float]) -> str:
    return json.dumps(list(values), separators=(",", ":"))


def move_field(value: Any, duration_s: float) -> str:
    """A spec's ``move``: ``""`` or a reference's plain data as canonical JSON
    (:func:`pumactl.moves.move_text`), checked by building it (once per process) and
    against ``duration_s``."""
    if _unset(value) or (isinstance(value, Mapping) and not value):
        return ""
    text = moves.move_text(value)
    ref = moves.move_reference(text)
    if abs(ref.duration_s - duration_s) > 1e-9:
        raise ValueError(f"duration_s must be the move's duration {ref.duration_s!r} s, got "
                         f"{duration_s!r}")
    return text


def link_errors_field(value: Any) -> str:
    """A spec's ``link_mass_errors``: ``""`` or six errors in ``RANGES['mass_error']``."""
    if _unset(value):
        return ""
    errs = _six_numbers("link_mass_errors", value)
    lo, hi = RANGES["mass_error"]
    for i, e in enumerate(errs):
        if not lo <= e <= hi:
            raise ValueError(f"link_mass_errors[{i}] must be in [{lo:g}, {hi:g}], got {e!r}")
    return _json_list(errs)


DIRECTION_NORM_TOL: float = 1e-9
"""How far from 1 the norm of a ``disturbance_direction`` may be."""


def direction_field(value: Any) -> str:
    """A spec's ``disturbance_direction``: ``""`` or six numbers of norm 1 (to
    :data:`DIRECTION_NORM_TOL`)."""
    if _unset(value):
        return ""
    u = _six_numbers("disturbance_direction", value)
    norm = math.sqrt(sum(v * v for v in u))
    if abs(norm - 1.0) > DIRECTION_NORM_TOL:
        raise ValueError(f"disturbance_direction must have Euclidean norm 1, got norm "
                         f"{norm!r}")
    return _json_list(u)


SPEC_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(RunSpec))
INT_FIELDS = frozenset({"seed"})
STR_FIELDS = frozenset({"controller", "key", "status", "message", "hardware", "params",
                         "disturbance_kind", "move", "link_mass_errors",
                         "disturbance_direction"})

COLUMNS: tuple[str, ...] = (
    *SPEC_FIELDS, "key", "status", "message", "wall_s", *METRIC_KEYS,
    *(f"{m}_{j}" for m in METRIC_KEYS for j in params.JOINT_NAMES),
)
"""Columns of the results CSV, in order."""

# --------------------------------------------------------------------------------------------
# grids and samples


def _axis(name: str, values: Any) -> list[Any]:
    if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
        return [values]
    out = list(values)
    if not out:
        raise ValueError(f"{name} must not be empty")
    return out


def grid(controllers: str | Sequence[str], *,
         payload_kg: float | Sequence[float] = 0.0,
         disturbance_scale: float | Sequence[float] = 0.0,
         mass_error: float | Sequence[float] = 0.0,
         gain_scale: float | Sequence[float] = 1.0,
         noise_scale: float | Sequence[float] = 0.0,
         seed: int | Sequence[int] = 0,
         duration_s: float | Sequence[float] = DEFAULT_DURATION_S,
         hold_s: float | Sequence[float] = DEFAULT_HOLD_S) -> list[RunSpec]:
    """The cartesian product of the given axes (a scalar is a one-value axis).

    The order is that of :func:`itertools.product` over ``controllers`` then the keywords
    in the order above (the last one varies fastest).

    Returns:
        One :class:`RunSpec` per combination.

    Raises:
        ValueError: an empty axis, or a value out of range (names the field).
    """
    axes = {"controller": _axis("controllers", controllers),
            "payload_kg": _axis("payload_kg", payload_kg),
            "disturbance_scale": _axis("disturbance_scale", disturbance_scale),
            "mass_error": _axis("mass_error", mass_error),
            "gain_scale": _axis("gain_scale", gain_scale),
            "noise_scale": _axis("noise_scale", noise_scale),
            "seed": _axis("seed", seed),
            "duration_s": _axis("duration_s", duration_s),
            "hold_s": _axis("hold_s", hold_s)}
    names = list(axes)
    return [RunSpec(**dict(zip(names, combo, strict=True)))
            for combo in itertools.product(*axes.values())]


def random_sample(n: int, controllers: str | Sequence[str],
                  ranges: Mapping[str, tuple[float, float]], seed: int = 0,
                  **fixed: Any) -> list[RunSpec]:
    """``n`` random scenarios, each run with every controller (paired comparison).

    Sample ``i`` is drawn from its own generator seeded by ``(seed, i)``: its values and its
    run seed do not depend on ``n``, so growing ``n`` keeps the earlier samples (and a
    resumed sweep skips them). Each field of :data:`SAMPLE_FIELDS` is drawn uniformly in
    order, whether it has a range or not, so adding a range never changes the others.

    Args:
        n: number of samples, ≥ 0.
        controllers: controller name(s); each sample gives one spec per controller.
        ranges: ``{field: (lo, hi)}`` uniform ranges for fields of :data:`SAMPLE_FIELDS`
            (within :data:`RANGES`); the others take ``fixed`` or the defaults.
        seed: master seed, ≥ 0.
        **fixed: constant values of other fields (e.g. ``duration_s=2.0``); not ``seed``.

    Returns:
        ``n · len(controllers)`` specs, sample-major; sample ``i`` has run seed derived from
        ``(seed, i)`` shared by its controllers.

    Raises:
        ValueError: bad ``n``, unknown or out-of-range ranges, unknown fixed fields.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n must be an integer >= 0, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    ctrls = _axis("controllers", controllers)
    for c in ctrls:  # checked even when n = 0, so that a larger n cannot fail later
        try:
            _controller_name(c)
        except ValueError as exc:
            raise ValueError(f"controllers: {exc}") from None
    if not isinstance(ranges, Mapping):
        raise ValueError(f"ranges must be a dict {{field: (lo, hi)}}, got {ranges!r:.80}")
    for name, rng_ in ranges.items():
        if name not in SAMPLE_FIELDS:
            raise ValueError(f"cannot sample {name!r}; valid: {', '.join(SAMPLE_FIELDS)}")
        try:
            lo, hi = (float(v) for v in rng_)
        except (TypeError, ValueError):
            raise ValueError(f"ranges[{name!r}] must be a pair (lo, hi), got {rng_!r}") from None
        _check_range(name, lo)
        _check_range(name, hi)
        if lo > hi:
            raise ValueError(f"ranges[{name!r}] must have lo <= hi, got {rng_!r}")
    bad = sorted(set(fixed) - (set(SPEC_FIELDS) - {"controller", "seed"}))
    if bad:
        raise ValueError(f"unknown fixed field(s) {bad}; valid: "
                         f"{', '.join(f for f in SPEC_FIELDS if f not in ('controller', 'seed'))}")
    clash = sorted(set(fixed) & set(ranges))
    if clash:
        raise ValueError(f"field(s) {clash} are both sampled and fixed")
    specs = []
    for i in range(int(n)):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), i]))
        run_seed = int(rng.integers(0, 2**63 - 1))
        u = rng.random(len(SAMPLE_FIELDS))
        values = dict(fixed)
        for name, ui in zip(SAMPLE_FIELDS, u, strict=True):
            if name in ranges:
                lo, hi = (float(v) for v in ranges[name])
                values[name] = min(hi, lo + float(ui) * (hi - lo))
        specs += [RunSpec(controller=c, seed=run_seed, **values) for c in ctrls]
    return specs

