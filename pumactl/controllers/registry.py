"""The one registry of controllers: names, labels, colours, factories, defaults, tunables.

Everything that lists, builds, labels, colours, scales or tunes a controller reads this
registry: the CLI, ``bench``, ``sweep``, the plots, ``perf``, the batched engine and the
tuner. The built-in entries are the paper's three laws and the fuzzy PID:

========  ==========  ==========================================================
name      label       law (``e = q_d − q`` [rad], ``ė = qd_d − qd`` [rad/s])
========  ==========  ==========================================================
``pd``    PD-CTC      computed torque, ``u = Kp·e + Kv·ė`` [rad/s²]
``pid``   PID-CTC     computed torque, ``u = Kp·e + Kv·ė + Ki·∫e dt``
``flc``   FLC         computed torque, ``u = S_u·f(e/S_e, ė/S_Δe)`` (the paper's table)
``fpid``  Fuzzy PID   computed torque, the FLC plus ``Ki·∫e dt`` (clamped integral)
``pdg``   PD+g        ``tau = Kp·e + Kd·ė + g(q)`` [N·m] (a torque law, no CTC)
``osc``   OSC         operational space on the flange pose, ``tau = Jᵀ·Λ·a + b``
``cpd``   Cart. PD+g  Cartesian PD on the flange pose, ``tau = Jᵀ·(Kp·e_x + Kd·ė_x) + g``
========  ==========  ==========================================================

An entry's ``kind`` says what its factory builds: ``"outer"`` an :class:`OuterLoopLaw` (run
inside computed torque, :class:`~pumactl.controllers.ctc.ComputedTorque`) or ``"torque"`` a
:class:`~pumactl.controllers.torque.TorqueLaw` (the general interface: measured state,
reference, nominal model in; torque out).

**User controllers**: any class that implements the :class:`OuterLoopLaw` interface
(``compute(e, de, dt, out)``, ``params()``, ``reset()``) or the
:class:`~pumactl.controllers.torque.TorqueLaw` interface (``torque(t, q, qd, ref, model,
out)``, ``params()``, ``reset(model)``) is named by its import path
``package.module:ClassName`` (importable from ``sys.path``; the current folder is appended
to it, as ``python -m`` would) wherever a controller name is accepted. Its keyword
parameters are its constructor's; optional class attributes refine the entry: ``label``
(display name: plain text of at most 60 characters), ``colour`` (``#rrggbb`` or a CSS
named colour), ``defaults`` (a dict of constructor
keywords; default: the constructor's own defaults) and ``tunable`` (a sequence of
``(name, low, high)`` or ``(name, low, high, log)`` tuples or :class:`Tunable`).

**Parameter names are one spelling in and out**: every law's ``params()`` returns keyword
arguments its entry's factory accepts (``{"kp": [...], "kv": [...]}`` for PD), so
``make_law(name, **law.params())`` rebuilds the same law.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import math
import os
import re
import sys
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pumactl._validate import css_colour, display_label, short_repr
from pumactl.controllers import adaptive, dob, passivity, smc, switching
from pumactl.controllers.base import LawError, OuterLoopLaw
from pumactl.controllers.linear import DEFAULT_KI, DEFAULT_KP, DEFAULT_KV, PDLaw, PIDLaw
from pumactl.controllers.pdg import DEFAULT_PDG_KD, DEFAULT_PDG_KP, PDGravityLaw
from pumactl.controllers.taskspace import (
    DEFAULT_CPD_KD,
    DEFAULT_CPD_KP,
    CartesianPDLaw,
    OperationalSpaceLaw,
)
from pumactl.controllers.torque import TorqueLaw

Law = OuterLoopLaw | TorqueLaw
"""What a registry factory builds: an outer-loop law or a torque law."""
KINDS: tuple[str, ...] = ("outer", "torque")

__all__ = [
    "BUILTIN", "EXTRA_COLOURS", "PAPER_CONTROLLERS", "REGISTRY", "ControllerEntry", "Nesting",
    "PerJointParamsError", "Tunable",
    "colour", "controller_names", "file_stem", "get_controller", "is_plugin_name", "label",
    "make_law", "nesting_map", "nesting_pairs",
]

_PLUGIN_RE = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*$")
EXTRA_COLOURS: tuple[str, ...] = ("#CC79A7", "#E69F00", "#56B4E9", "#882255", "#555555")
"""Colour-blind-safe colours for controllers beyond the built-ins (none is a built-in's)."""


class PerJointParamsError(ValueError):
    """A controller's constructor rejects per-joint values (a list of six) for parameters it
    accepts as one number (a plugin written for scalars only).

    Attributes:
        controller: the controller's name.
        names: the parameters it rejects as per-joint values.
        params: what was passed.
        cause: the constructor's own error.
    """

    def __init__(self, controller: str, names: tuple[str, ...], params: Mapping[str, Any],
                 cause: BaseException) -> None:
        self.controller, self.names, self.params, self.cause = controller, names, \
            dict(params), cause
        super().__init__(
            f"bad parameters for controller {controller!r}: its constructor takes "
            f"{_quoted(names)} as one number only, and was given one value per joint "
            f"({_shown(names, params)}; it raised {_cause(cause)}); give one number, or make "
            f"the constructor accept a number or 6 values (one per joint), e.g. "
            f"{_broadcast_hint(names[0])}")


def _quoted(names: tuple[str, ...]) -> str:
    return ", ".join(repr(n) for n in names)


def _shown(names: tuple[str, ...], params: Mapping[str, Any]) -> str:
    return ", ".join(f"{n}={short_repr(_plain(params[n]))}" for n in names)


def _plain(value: Any) -> Any:
    arr = np.asarray(value)
    return arr.tolist() if arr.dtype.kind in "fiu" else value


def _cause(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def _broadcast_hint(name: str) -> str:
    return f"{name} = numpy.broadcast_to(numpy.asarray({name}, dtype=float), (6,))"


@dataclass(frozen=True)
class Tunable:
    """A parameter the tuner may change, with its search range.

    Attributes:
        name: the factory keyword.
        low, high: closed search range (``0 < low < high`` when ``log``).
        log: search on a log scale (gains and scalings span decades).
        unit: unit for humans (``"1/s^2"``, ``"rad"``...).
        description: one phrase for humans.
        per_joint: the law takes one value per joint (a gain structure may give each joint
            group its own); ``False`` for a scalar of the whole law (an adaptation gain).
    """

    name: str
    low: float
    high: float
    log: bool = True
    unit: str = ""
    description: str = ""
    per_joint: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"tunable name must be an identifier, got {short_repr(self.name)}")
        for bound in ("low", "high"):
            v = getattr(self, bound)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"tunable {self.name}: {bound} must be a finite number, "
                                 f"got {short_repr(v)}")
        if not self.low < self.high:
            raise ValueError(f"tunable {self.name}: low must be < high, got "
                             f"[{self.low}, {self.high}]")
        if self.log and self.low <= 0:
            raise ValueError(f"tunable {self.name}: a log-scale range needs low > 0, got "
                             f"{self.low}")

    def contains(self, value: Any) -> bool:
        """True if ``value`` (a number or per-joint values) lies in ``[low, high]``."""
        arr = np.asarray(value, dtype=np.float64)
        return bool(np.all(np.isfinite(arr)) and np.all(arr >= self.low)
                    and np.all(arr <= self.high))


@dataclass(frozen=True)
class Nesting:
    """A law that contains another: at one parameter point it *is* the other law.

    ``law`` (the entry that declares it) with the parameters :meth:`map` gives — its
    defaults, overridden by the nested law's values of :attr:`carried`, overridden by
    :attr:`fixed` — computes the same torque as ``nested`` with the nested law's parameters
    (tested per declared pair to 1e-9 rad on a whole run).

    Attributes:
        nested: the registry name of the contained law.
        carried: the nested law's parameters that keep their name and value (``kp``, ``kv``).
        fixed: the values of the nesting law's own parameters at the nesting point
            (``{"k_o": 0.0}``); each lies in its declared tuning range.
    """

    nested: str
    carried: tuple[str, ...]
    fixed: Mapping[str, Any]

    def map(self, law_defaults: Mapping[str, Any], params: Mapping[str, Any],
            nested_defaults: Mapping[str, Any]) -> dict[str, Any]:
        """The nesting law's parameters that equal the nested law with ``params`` (the nested
        law's keywords; a missing one is its default)."""
        src = {**nested_defaults, **params}
        return {**law_defaults, **{k: src[k] for k in self.carried}, **self.fixed}


@dataclass(frozen=True)
class ControllerEntry:
    """One controller of the registry.

    Attributes:
        name: the registry key (``pd``... or ``package.module:ClassName``).
        label: display name (tables, legends, video overlays).
        colour: colour of its curves: ``#rrggbb`` or a CSS named colour (checked).
        description: one line: what ``u`` is.
        factory: builds the law from keyword parameters.
        default_params: ``() -> dict``: the parameters of the default law as explicit
            numbers (what the tuner's first trial uses; building the law from them gives the
            default law).
        tunable: the parameters the tuner may change, with ranges.
        gain_params: keywords multiplied by a sweep's ``gain_scale`` (with their default
            values from ``gain_defaults``).
        gain_defaults: ``() -> dict`` of the default values of ``gain_params``.
        batched: the batched engine has a vectorised kernel for it.
        plugin: a user controller loaded by import path.
        kind: ``"outer"`` (the factory builds an :class:`OuterLoopLaw`) or ``"torque"`` (a
            :class:`~pumactl.controllers.torque.TorqueLaw`).
        nests: the laws this one contains (:class:`Nesting`): what the study hands over as
            start points and checks (a nesting law's training objective ≤ the nested one's).
        source: the law's textbook or paper source, for humans (the leaderboard).
    """

    name: str
    label: str
    colour: str
    description: str
    factory: Callable[..., Law]
    default_params: Callable[[], dict[str, Any]]
    tunable: tuple[Tunable, ...] = ()
    gain_params: tuple[str, ...] = ()
    gain_defaults: Callable[[], dict[str, Any]] = field(default=lambda: {})
    batched: bool = False
    plugin: bool = False
    kind: str = "outer"
    nests: tuple[Nesting, ...] = ()
    source: str = ""

    def __post_init__(self) -> None:
        # every entry, not only a plugin's: the label and the colour reach HTML, SVG and JS
        css_colour(f"controller {self.name!r}: colour", self.colour)
        display_label(f"controller {self.name!r}: label", self.label)
        if self.kind not in KINDS:
            raise ValueError(f"controller {self.name!r}: kind must be one of "
                             f"{', '.join(KINDS)}, got {self.kind!r}")

    def scale_gains(self, params: Mapping[str, Any], factor: float) -> dict[str, Any]:
        """``params`` with every gain multiplied by ``factor`` (a sweep's ``gain_scale``).

        The gains are :attr:`gain_params`, taken from ``params`` or, when absent, from
        :attr:`gain_defaults`. For the fuzzy laws given by their scalings (``u_scale`` in
        ``params``), the output scale ``S_u`` is the gain (scaling ``S_u`` scales both
        small-signal slopes, as scaling ``kp`` and ``kv`` does).
        """
        out = dict(params)
        names = list(self.gain_params)
        if "u_scale" in out and "kp" in names:
            names = ["u_scale"] + [n for n in names if n not in ("kp", "kv")]
        defaults = self.gain_defaults()
        for n in names:
            value = out.get(n, defaults.get(n))
            if value is None:
                continue
            arr = np.asarray(value, dtype=np.float64) * factor
            out[n] = float(arr) if arr.ndim == 0 else arr
        return out

    def accepted_params(self) -> tuple[str, ...] | None:
        """Keywords the factory accepts (``None``: it takes ``**kwargs``)."""
        sig = inspect.signature(self.factory)
        if any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values()):
            return None
        return tuple(n for n, p in sig.parameters.items()
                     if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))

    def check_params(self, given: Mapping[str, Any], *, source: str = "params"
                     ) -> dict[str, Any]:
        """Check that every key of ``given`` is a parameter of this controller.

        Raises:
            ValueError: not a mapping or an unknown key (lists the valid ones).
        """
        if not isinstance(given, Mapping):
            raise ValueError(f"{source} must be a mapping of parameter names to values, got "
                             f"{type(given).__name__}")
        valid = self.accepted_params()
        if valid is not None:
            unknown = [k for k in given if k not in valid]
            if unknown:
                raise ValueError(
                    f"{source}: unknown parameter {unknown[0]!r} for controller "
                    f"{self.name!r}; valid: {', '.join(valid) or '(none)'}")
        return dict(given)

    def make(self, **params: Any) -> Law:
        """Build the law (an :class:`OuterLoopLaw` or a
        :class:`~pumactl.controllers.torque.TorqueLaw`, as :attr:`kind` says); unknown or
        bad parameters raise ``ValueError`` naming them."""
        if params:  # (no keywords: nothing to check, and inspect.signature costs ~0.1 ms)
            self.check_params(params)
        try:
            law = self.factory(**params)
        except (TypeError, ValueError) as exc:  # e.g. a missing required argument of a plugin
            rejected = self.per_joint_rejected(params)
            if rejected:
                raise PerJointParamsError(self.name, rejected, params, exc) from None
            raise ValueError(f"bad parameters for controller {self.name!r}: {exc}") from None
        want = TorqueLaw if self.kind == "torque" else OuterLoopLaw
        if not isinstance(law, want):
            raise ValueError(f"controller {self.name!r}: its factory returned a "
                             f"{type(law).__name__}, not an {want.__name__}")
        return law

    def per_joint_rejected(self, params: Mapping[str, Any]) -> tuple[str, ...]:
        """The keywords of ``params`` given as several values (one per joint) that the
        factory rejects although it accepts each of them as one number: what a constructor
        that takes scalars only (``float(kp)``) makes of per-joint gains. Empty when the
        factory also fails with those values as numbers (another fault) or none is several
        values. Called on a failed construction only (it builds the law up to 2 + n times)."""
        several = [k for k, v in params.items() if np.ndim(v) > 0 and np.size(v) > 0]
        if not several:
            return ()
        try:
            as_one = {k: float(np.ravel(np.asarray(params[k], dtype=np.float64))[0])
                      for k in several}
        except (TypeError, ValueError):
            return ()

        def builds(p: Mapping[str, Any]) -> bool:
            try:
                self.factory(**p)
            except (TypeError, ValueError):
                return False
            return True

        if not builds({**params, **as_one}):
            return ()
        alone = tuple(k for k in several if not builds({**params, **as_one, k: params[k]}))
        return alone or tuple(several)  # only together: name them all

    def tunable_by_name(self) -> dict[str, Tunable]:
        return {t.name: t for t in self.tunable}


# ----------------------------------------------------------------------------- built-ins

def _pd(kp: Any = DEFAULT_KP, kv: Any = DEFAULT_KV) -> OuterLoopLaw:
    return PDLaw(kp, kv)


def _pid(kp: Any = DEFAULT_KP, kv: Any = DEFAULT_KV, ki: Any = DEFAULT_KI,
         integral_limit: Any = None) -> OuterLoopLaw:
    return PIDLaw(kp, kv, ki, integral_limit)


def _flc(e_scale: Any = None, de_scale: Any = None, u_scale: Any = None, kp: Any = None,
         kv: Any = None, rule_table: Any = None, n_points: Any = None,
         engine: str = "fast", fis: Any = None) -> OuterLoopLaw:
    """The FLC either from its scalings (``e_scale``, ``de_scale``, ``u_scale``) or matched to
    PD slopes (``kp``, ``kv`` [and ``e_scale``]); not both. With ``fis`` (a MATLAB ``.fis``
    file instead of ``rule_table``) and none of those, the scalings are the half-widths of
    the file's ranges (the system as its author wrote it)."""
    # the fuzzy package is imported when a fuzzy law is made, not with the registry:
    # `pumactl --help` and the PD/PID runs do without it (~65 ms)
    from pumactl.controllers.fuzzy import (
        DEFAULT_E_SCALE_RAD,
        N_POINTS,
        PAPER_RULE_TABLE,
        FuzzyLaw,
    )
    from pumactl.controllers.fuzzy.law import fis_system

    n = N_POINTS if n_points is None else n_points
    if fis is not None:
        if rule_table is not None:
            raise ValueError("give either rule_table or fis (whose rules are the table), "
                             "not both")
        fis = fis_system(fis)
        if all(v is None for v in (e_scale, de_scale, u_scale, kp, kv)):
            if fis.scales == NORMALISED_SCALES:
                _warn_normalised(fis.path)
            return FuzzyLaw(*fis.scales, n_points=n, engine=engine, fis=fis)
    rt = PAPER_RULE_TABLE if rule_table is None else rule_table
    e = DEFAULT_E_SCALE_RAD if e_scale is None else e_scale
    if kp is not None or kv is not None or (de_scale is None and u_scale is None):
        if de_scale is not None or u_scale is not None:
            raise ValueError("give either kp/kv (slopes to match) or de_scale/u_scale "
                             "(scalings), not both")

        return FuzzyLaw.matching_pd(DEFAULT_KP if kp is None else kp,
                                    DEFAULT_KV if kv is None else kv, e,
                                    rule_table=rt, n_points=n, engine=engine, fis=fis)
    return FuzzyLaw(e, de_scale, u_scale, rule_table=rt, n_points=n, engine=engine, fis=fis)


NORMALISED_SCALES: tuple[float, float, float] = (1.0, 1.0, 1.0)
"""The half-widths of a ``.fis`` file on normalised ranges ([-1, 1] for e, ė and u), as MATLAB
users write them with the gains outside the FIS."""


def _warn_normalised(path: str) -> None:
    """Say that a ``.fis`` file on normalised ranges, with no scalings or gains, runs an FLC
    whose output scale is 1 rad/s², and how to give it the built-in's."""
    warnings.warn(
        f"fis {path}: its ranges are normalised to [-1, 1] and no scalings or gains were "
        f"given, so the FLC's output scale S_u is 1 rad/s^2 (the built-in's: "
        f"{_defaults_flc()['u_scale']:.4g}) and it will barely track; give the gains outside "
        f"the FIS (--kp {DEFAULT_KP:g} --kv {DEFAULT_KV:g}: the built-in's, or kp/kv in "
        "--params) or the scalings (--e-scale with de_scale, u_scale in --params)",
        UserWarning, stacklevel=3)


def _fpid(e_scale: Any = None, de_scale: Any = None, u_scale: Any = None, kp: Any = None,
          kv: Any = None, ki: Any = None, integral_limit: Any = "auto",
          rule_table: Any = None, n_points: Any = None, engine: str = "fast",
          fis: Any = None) -> OuterLoopLaw:
    from pumactl.controllers.fpid import FuzzyPIDLaw  # the fuzzy package: see _flc

    flc = _flc(e_scale, de_scale, u_scale, kp, kv, rule_table, n_points, engine, fis)
    return FuzzyPIDLaw.from_fuzzy(flc, ki=ki, integral_limit=integral_limit)


def _pdg(kp: Any = DEFAULT_PDG_KP, kd: Any = DEFAULT_PDG_KD) -> TorqueLaw:
    return PDGravityLaw(kp, kd)


def _defaults_pdg() -> dict[str, Any]:
    return {"kp": list(DEFAULT_PDG_KP), "kd": list(DEFAULT_PDG_KD)}


def _defaults_smc() -> dict[str, Any]:
    return {"lam": smc.DEFAULT_SMC_LAMBDA, "k": smc.DEFAULT_SMC_K, "phi": smc.DEFAULT_SMC_PHI}


def _defaults_pbc() -> dict[str, Any]:
    return {"lam": adaptive.DEFAULT_SL_LAMBDA, "kd": list(adaptive.DEFAULT_SL_KD)}


def _defaults_adaptive() -> dict[str, Any]:
    return {**_defaults_pbc(), "gamma_m": adaptive.DEFAULT_GAMMA_M,
            "gamma_c": adaptive.DEFAULT_GAMMA_C, "gamma_i": adaptive.DEFAULT_GAMMA_I}


def _defaults_dob() -> dict[str, Any]:
    return {"kp": DEFAULT_KP, "kv": DEFAULT_KV, "k_o": dob.DEFAULT_DOB_KO}


def _defaults_smc_ctc() -> dict[str, Any]:
    return {"kp": DEFAULT_KP, "kv": DEFAULT_KV, "lam": switching.DEFAULT_SW_LAMBDA,
            "k": switching.DEFAULT_SW_K_NM, "phi": switching.DEFAULT_SW_PHI}


def _defaults_pbc_ctc() -> dict[str, Any]:
    return {"kp": DEFAULT_KP, "kv": DEFAULT_KV, "lam": passivity.DEFAULT_PC_LAMBDA,
            "mu": passivity.DEFAULT_PC_MU}


def _defaults_adaptive_ctc() -> dict[str, Any]:
    return {**_defaults_pbc_ctc(), "gamma_m": passivity.DEFAULT_PC_GAMMA_M,
            "gamma_c": passivity.DEFAULT_PC_GAMMA_C, "gamma_i": passivity.DEFAULT_PC_GAMMA_I}


def _osc(kp: Any = DEFAULT_KP, kv: Any = DEFAULT_KV) -> TorqueLaw:
    return OperationalSpaceLaw(kp, kv)


def _defaults_osc() -> dict[str, Any]:
    return {"kp": [DEFAULT_KP] * 6, "kv": [DEFAULT_KV] * 6}


def _cpd(kp: Any = DEFAULT_CPD_KP, kd: Any = DEFAULT_CPD_KD) -> TorqueLaw:
    return CartesianPDLaw(kp, kd)


def _defaults_cpd() -> dict[str, Any]:
    return {"kp": list(DEFAULT_CPD_KP), "kd": list(DEFAULT_CPD_KD)}


def _scalings(law: Any) -> dict[str, Any]:
    return {"e_scale": float(law.e_scale[0]), "de_scale": float(law.de_scale[0]),
            "u_scale": float(law.u_scale[0])}


def _defaults_pd() -> dict[str, Any]:
    return {"kp": DEFAULT_KP, "kv": DEFAULT_KV}


def _defaults_pid() -> dict[str, Any]:
    return {**_defaults_pd(), "ki": DEFAULT_KI}


def _defaults_flc() -> dict[str, Any]:
    return _scalings(_flc())


def _defaults_fpid() -> dict[str, Any]:
    flc = _defaults_flc()
    # the "auto" clamp S_u/Ki as a number: the same law, and a start for the tuner
    return {**flc, "ki": DEFAULT_KI, "integral_limit": flc["u_scale"] / DEFAULT_KI}


# Ranges wide enough that no tuned value sits near a bound (pumactl tune reports any within
# 10 % of its range in log space): with a value per joint group the wrist's best Kp is ~4e4.
_KP = Tunable("kp", 1.0, 1e6, unit="1/s^2", description="proportional gain")
_KV = Tunable("kv", 0.1, 1e4, unit="1/s", description="derivative gain")
_KI = Tunable("ki", 1.0, 1e7, unit="1/s^3", description="integral gain")
_CLAMP = Tunable("integral_limit", 1e-4, 10.0, unit="rad*s",
                 description="anti-windup clamp on |integral of e dt| per joint")
_LAMBDA = Tunable("lam", 0.5, 100.0, unit="1/s", description="sliding-surface slope Λ")
_KD_SL = Tunable("kd", 0.01, 1e4, unit="N*m*s/rad", description="damping gain K_D on s")
# Linear ranges from 0 where 0 is a law's nesting point (log scales exclude it): the search
# normalises every range to [0, 1], so a linear one costs it nothing.
_MU = Tunable("mu", 0.0, 1.0, log=False, unit="1",
              description="Coriolis weight μ (0: computed torque, 1: passivity-based)",
              per_joint=False)
_GAMMAS_FROM_0 = (
    Tunable("gamma_m", 0.0, 500.0, log=False, unit="kg^2/(N*m*rad)",
            description="adaptation gain of the masses", per_joint=False),
    Tunable("gamma_c", 0.0, 50.0, log=False, unit="(kg*m)^2/(N*m*rad)",
            description="adaptation gain of the first moments", per_joint=False),
    Tunable("gamma_i", 0.0, 5.0, log=False, unit="(kg*m^2)^2/(N*m*rad)",
            description="adaptation gain of the inertias", per_joint=False))
_PD_CARRIED = ("kp", "kv")
_FLC_TUNABLE = (
    Tunable("e_scale", 1e-4, 10.0, unit="rad", description="error universe half-width S_e"),
    Tunable("de_scale", 1e-3, 1e3, unit="rad/s", description="error-rate universe S_de"),
    Tunable("u_scale", 1.0, 1e6, unit="rad/s^2", description="output scale S_u"),
)

BUILTIN: dict[str, ControllerEntry] = {
    "pd": ControllerEntry(
        "pd", "PD-CTC", "#0072B2", "PD-CTC: u = Kp·e + Kv·ė", _pd, _defaults_pd,
        tunable=(_KP, _KV), gain_params=("kp", "kv"), gain_defaults=_defaults_pd,
        batched=True, source="computed torque: Spong, Hutchinson & Vidyasagar, Robot Modeling "
                             "and Control (2006), §8.3; Craig (2005), §10.5"),
    "pid": ControllerEntry(
        "pid", "PID-CTC", "#D55E00", "PID-CTC: u = Kp·e + Kv·ė + Ki·∫e dt", _pid,
        _defaults_pid, tunable=(_KP, _KV, _KI, _CLAMP), gain_params=("kp", "kv", "ki"),
        gain_defaults=_defaults_pid, batched=True,
        source="computed torque with integral action: Spong, Hutchinson & Vidyasagar "
               "(2006), §8.3"),
    "flc": ControllerEntry(
        "flc", "FLC", "#009E73",
        "FLC: u = S_u·fuzzy(e/S_e, ė/S_de), the paper's Mamdani controller (Table 1)", _flc,
        _defaults_flc, tunable=_FLC_TUNABLE, gain_params=("kp", "kv"),
        gain_defaults=_defaults_pd, batched=True,
        source="the paper's Mamdani FLC in computed torque (Table 1)"),
    "fpid": ControllerEntry(
        "fpid", "Fuzzy PID", "#7B3294",
        "Fuzzy PID: the FLC + Ki·∫e dt (integral clamped to |Ki·∫e| <= S_u)", _fpid,
        _defaults_fpid, tunable=(*_FLC_TUNABLE, _KI, _CLAMP), gain_params=("kp", "kv", "ki"),
        gain_defaults=_defaults_pid, batched=True,
        source="the paper's FLC plus a clamped integral (fuzzy PID)"),
    "pdg": ControllerEntry(
        "pdg", "PD+g", "#999933",
        "PD + gravity compensation: tau = Kp·e + Kd·ė + g(q) [N·m] (Takegaki-Arimoto)",
        _pdg, _defaults_pdg,
        tunable=(Tunable("kp", 1.0, 1e5, unit="N*m/rad", description="proportional gain"),
                 Tunable("kd", 0.1, 1e4, unit="N*m*s/rad", description="derivative gain")),
        gain_params=("kp", "kd"), gain_defaults=_defaults_pdg, kind="torque",
        source="Takegaki & Arimoto, J. Dyn. Sys. Meas. Control 103(2), 1981"),
    "smc": ControllerEntry(
        "smc", "SMC", "#CC6677",
        "Sliding-mode CTC: tau = M(q)(qdd_d + Λė + K·sat(s/φ)) + N(q, qd), s = ė + Λe "
        "(Slotine-Li, boundary layer)", smc.SlidingModeLaw, _defaults_smc,
        tunable=(_LAMBDA,
                 Tunable("k", 0.5, 1e4, unit="rad/s^2", description="switching gain K"),
                 Tunable("phi", 1e-3, 100.0, unit="rad/s",
                         description="boundary-layer width φ")),
        gain_params=("k",), gain_defaults=_defaults_smc, kind="torque",
        source="Slotine & Li, Applied Nonlinear Control (1991), §7.1-7.2 (switching inside "
               "M(q))"),
    "adaptive": ControllerEntry(
        "adaptive", "Adaptive", "#332288",
        "Slotine-Li adaptive: tau = Y(q, qd, qr_d, qr_dd)·â + K_D·s, â' = Γ·Yᵀ·s (link 6 and "
        "its load adapted)", adaptive.SlotineLiLaw, _defaults_adaptive,
        tunable=(_LAMBDA, _KD_SL,
                 Tunable("gamma_m", 0.01, 1e4, unit="kg^2/(N*m*rad)",
                         description="adaptation gain of the masses", per_joint=False),
                 Tunable("gamma_c", 1e-3, 1e3, unit="(kg*m)^2/(N*m*rad)",
                         description="adaptation gain of the first moments", per_joint=False),
                 Tunable("gamma_i", 1e-4, 1e2, unit="(kg*m^2)^2/(N*m*rad)",
                         description="adaptation gain of the inertias", per_joint=False)),
        gain_params=("kd",), gain_defaults=_defaults_adaptive, kind="torque",
        source="Slotine & Li, IJRR 6(3), 1987; Applied Nonlinear Control (1991), §9.2"),
    "pbc": ControllerEntry(
        "pbc", "Passivity-based", "#AA4499",
        "Passivity-based: tau = M(q)qr_dd + C(q, qd)qr_d + g(q) + K_D·s on the nominal "
        "parameters (Slotine-Li without adaptation)", adaptive.PassivityBasedLaw,
        _defaults_pbc, tunable=(_LAMBDA, _KD_SL), gain_params=("kd",),
        gain_defaults=_defaults_pbc, kind="torque",
        source="Slotine & Li (1991), §9.2, without adaptation"),
    "dob": ControllerEntry(
        "dob", "CTC + DOB", "#44AA99",
        "CTC with a disturbance observer: tau = M(q)(qdd_d + Kp·e + Kv·ė) + N(q, qd) − d̂, "
        "d̂ from the generalized-momentum observer (K_O/(s + K_O))",
        dob.DisturbanceObserverLaw, _defaults_dob,
        tunable=(_KP, _KV, Tunable("k_o", 0.0, 300.0, log=False, unit="1/s",
                                   description="observer bandwidth K_O (0: PD-CTC)")),
        gain_params=("kp", "kv"), gain_defaults=_defaults_dob, kind="torque",
        nests=(Nesting("pd", _PD_CARRIED, {"k_o": 0.0}),),
        source="momentum observer: De Luca & Mattone, ICRA 2005; Haddadin et al., IEEE T-RO "
               "33(6), 2017"),
    "osc": ControllerEntry(
        "osc", "OSC", "#117733",
        "operational space (Khatib) on the flange pose: tau = J^T Lambda (xdd_d + Kv de + "
        "Kp e - Jdot qd) + b [N·m]", _osc, _defaults_osc,
        tunable=(Tunable("kp", 1.0, 1e4, unit="1/s^2", description="task stiffness"),
                 Tunable("kv", 0.1, 1e3, unit="1/s", description="task damping")),
        gain_params=("kp", "kv"), gain_defaults=_defaults_osc, kind="torque",
        source="Khatib, IEEE J. Robot. Autom. 3(1), 1987"),
    "cpd": ControllerEntry(
        "cpd", "Cartesian PD+g", "#DDCC77",
        "Cartesian PD on the flange pose + gravity: tau = J^T (Kp e + Kd de) + g(q) [N·m]",
        _cpd, _defaults_cpd,
        tunable=(Tunable("kp", 1.0, 1e5, unit="N/m, N*m/rad", description="stiffness"),
                 Tunable("kd", 0.1, 1e4, unit="N*s/m, N*m*s/rad", description="damping")),
        gain_params=("kp", "kd"), gain_defaults=_defaults_cpd, kind="torque",
        source="Cartesian PD + gravity: Takegaki & Arimoto (1981) in task space"),
    "smc_ctc": ControllerEntry(
        "smc_ctc", "SMC (CTC + switching)", "#661100",
        "Sliding mode on PD-CTC: tau = M(q)(qdd_d + Kp·e + Kv·ė) + N(q, qd) + K·sat(s/φ), "
        "s = ė + Λe, K in N·m", switching.SwitchingCTCLaw, _defaults_smc_ctc,
        tunable=(_KP, _KV, _LAMBDA,
                 Tunable("k", 0.0, 50.0, log=False, unit="N*m",
                         description="switching torque K (0: PD-CTC)"),
                 Tunable("phi", 1e-3, 100.0, unit="rad/s",
                         description="boundary-layer width φ")),
        gain_params=("kp", "kv"), gain_defaults=_defaults_smc_ctc, kind="torque",
        nests=(Nesting("pd", _PD_CARRIED, {"k": 0.0}),),
        source="Slotine & Li, Applied Nonlinear Control (1991), §7.1-7.2: equivalent control "
               "(PD-CTC) + torque-level K·sat(s/φ)"),
    "pbc_ctc": ControllerEntry(
        "pbc_ctc", "Passivity-based (PD-CTC + C·s)", "#AA4466",
        "Passivity-based with a stiffness: tau = M(q)(qdd_d + Kp·e + Kv·ė) + N(q, qd) + "
        "μ·C(q, qd)·s, s = ė + Λe (μ = 1: C·qr_d; μ = 0: PD-CTC)",
        passivity.PassivityCTCLaw, _defaults_pbc_ctc, tunable=(_KP, _KV, _LAMBDA, _MU),
        gain_params=("kp", "kv"), gain_defaults=_defaults_pbc_ctc, kind="torque",
        nests=(Nesting("pd", _PD_CARRIED, {"mu": 0.0}),),
        source="Slotine & Li, IJRR 6(3), 1987 (C·qr_d); Paden & Panja, IJC 47(6), 1988 "
               "(PD+); the weight μ joins them to computed torque"),
    "adaptive_ctc": ControllerEntry(
        "adaptive_ctc", "Adaptive (PD-CTC + Slotine-Li)", "#3344AA",
        "Adaptive with a stiffness: pbc_ctc + Y(q, qd, qr_d, qr_dd)·(â − θ0), â' = "
        "Proj(Γ·Yᵀ·s/m²) (link 6 and its load, physically consistent)",
        passivity.AdaptiveCTCLaw, _defaults_adaptive_ctc,
        tunable=(_KP, _KV, _LAMBDA, _MU, *_GAMMAS_FROM_0),
        gain_params=("kp", "kv"), gain_defaults=_defaults_adaptive_ctc, kind="torque",
        nests=(Nesting("pbc_ctc", ("kp", "kv", "lam", "mu"),
                       {"gamma_m": 0.0, "gamma_c": 0.0, "gamma_i": 0.0}),),
        source="Slotine & Li, IJRR 6(3), 1987, with a stiffness (§9.2 remarks); normalised "
               "gradient (Ioannou & Sun 1996); consistent projection (Wensing et al., RA-L "
               "2018)"),
}
"""The built-in controllers, in display order."""

REGISTRY: dict[str, ControllerEntry] = dict(BUILTIN)
"""Every controller known to this process: the built-ins and user controllers loaded so far
(by :func:`get_controller`)."""


PAPER_CONTROLLERS: tuple[str, ...] = ("pd", "pid", "flc")
"""The paper's three controllers: the default of ``bench``, ``sweep``, ``reproduce`` and
``video --compare``."""


def controller_names() -> list[str]:
    """Names of the built-in controllers, in display order."""
    return list(BUILTIN)


def file_stem(name: str) -> str:
    """A controller's name as a file or folder name may hold it, on every OS: a plugin's
    ``package.module:ClassName`` with its colon (which Windows and macOS's Finder refuse) as
    ``-``, ``my_pdg-MyPDG``; a built-in's name as it is. Distinct names stay distinct (a
    module or class name has no ``-``).

    Raises:
        ValueError: ``name`` is neither a built-in's name nor a plugin path.
    """
    if name in BUILTIN:
        return name
    if not is_plugin_name(name):
        raise ValueError(f"unknown controller {short_repr(name)}; valid: {', '.join(BUILTIN)}, "
                         "or package.module:ClassName for your own law")
    return name.replace(":", "-")


def is_plugin_name(name: Any) -> bool:
    """True if ``name`` looks like ``package.module:ClassName``."""
    return isinstance(name, str) and bool(_PLUGIN_RE.match(name))


def _tunables_of(cls: type, name: str) -> tuple[Tunable, ...]:
    raw = getattr(cls, "tunable", ())
    out = []
    try:
        for t in raw:
            if isinstance(t, Tunable):
                out.append(t)
            elif isinstance(t, Mapping):
                out.append(Tunable(**t))
            else:
                out.append(Tunable(*t))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"controller {name!r}: bad 'tunable' attribute: {exc}") from None
    return tuple(out)


def _load_plugin(name: str) -> ControllerEntry:
    module_name, _, cls_name = name.partition(":")
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)  # as `python -m` would: modules in the current folder import
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # ImportError, or anything the module raises on import
        raise ValueError(f"controller {name!r}: cannot import module {module_name!r} "
                         f"({type(exc).__name__}: {' '.join(str(exc).split())})") from None
    except SystemExit as exc:  # the module cannot end the command, least with success
        raise ValueError(f"controller {name!r}: importing module {module_name!r} called "
                         f"sys.exit({short_repr(exc.code)})") from None
    cls = getattr(module, cls_name, None)
    if cls is None:
        raise ValueError(f"controller {name!r}: module {module_name!r} has no "
                         f"{cls_name!r}")
    if not isinstance(cls, type):
        raise ValueError(f"controller {name!r}: {cls_name!r} is a "
                         f"{type(cls).__name__}, not a class")
    kind = _kind_of(cls, name, cls_name)
    defaults_attr = getattr(cls, "defaults", None)
    if defaults_attr is not None and not isinstance(defaults_attr, Mapping):
        raise ValueError(f"controller {name!r}: 'defaults' must be a dict, got "
                         f"{type(defaults_attr).__name__}")

    def defaults() -> dict[str, Any]:
        if defaults_attr is not None:
            return dict(defaults_attr)
        sig = inspect.signature(cls)
        return {n: p.default for n, p in sig.parameters.items()
                if p.default is not inspect.Parameter.empty
                and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}

    run_cls = _guarded_class(cls, name, kind)

    def factory(**kw: Any) -> Law:
        return run_cls(**kw)

    factory.__signature__ = inspect.signature(cls)  # type: ignore[attr-defined]
    tunable = _tunables_of(cls, name)
    # checked here, before any run: a label and a colour reach tables, legends, video
    # overlays, SVG, HTML and the replay's JavaScript
    colour = getattr(cls, "colour", None)
    colour = _fallback_colour(name) if colour is None else css_colour(
        f"controller {name!r}: its 'colour' attribute", colour)
    raw_label = getattr(cls, "label", None)
    if raw_label is None or (isinstance(raw_label, str) and not raw_label.strip()):
        raw_label = cls_name
    shown = display_label(f"controller {name!r}: its 'label' attribute", raw_label)
    return ControllerEntry(
        name=name, label=shown, colour=colour,
        description=(inspect.getdoc(cls) or cls_name).splitlines()[0],
        factory=factory, default_params=defaults, tunable=tunable,
        gain_params=tuple(t.name for t in tunable), gain_defaults=defaults,
        batched=kind == "outer" and callable(getattr(cls, "batched_kernel", None)),
        plugin=True, kind=kind)


def _kind_of(cls: type, name: str, cls_name: str) -> str:
    """``"torque"`` or ``"outer"``: which interface the plugin class implements (checked;
    a duck-typed class is registered as a virtual subclass of its interface)."""
    if issubclass(cls, TorqueLaw) or (callable(getattr(cls, "torque", None))
                                      and not issubclass(cls, OuterLoopLaw)):
        missing = [m for m in ("torque", "params", "reset")
                   if not callable(getattr(cls, m, None))]
        if missing:
            raise ValueError(f"controller {name!r}: {cls_name} is not a torque law: it lacks "
                             f"{', '.join(missing)} (see pumactl.controllers.torque.TorqueLaw)")
        if not issubclass(cls, TorqueLaw):
            TorqueLaw.register(cls)  # duck-typed: implements the interface
        return "torque"
    missing = [m for m in ("compute", "params", "reset") if not callable(getattr(cls, m, None))]
    if missing:
        raise ValueError(
            f"controller {name!r}: {cls_name} is neither an outer-loop law (it lacks "
            f"{', '.join(missing)}; see pumactl.controllers.base.OuterLoopLaw) nor a torque "
            "law (torque, params, reset; see pumactl.controllers.torque.TorqueLaw)")
    if not issubclass(cls, OuterLoopLaw):
        OuterLoopLaw.register(cls)  # duck-typed: implements the interface
    return "outer"


def _guarded_class(cls: type, name: str, kind: str = "outer") -> type:
    """A subclass of the user law ``cls`` whose ``compute``, ``kernel`` and
    ``batched_kernel`` (a torque law: ``torque``) turn an exception raised during a run into a
    :class:`LawError` naming the law (a failed run, exit 1), not a ``ValueError`` that reads
    as bad usage (exit 2). A subclass, not per-instance wrappers, so that a copied law keeps
    its own state."""
    def guard(fn: Callable[..., Any], what: str) -> Callable[..., Any]:
        def call(*args: Any) -> Any:
            try:
                return fn(*args)
            except LawError:
                raise
            except SystemExit as exc:  # a plugin cannot end the command, least with success
                raise LawError(_exit_message(name, what, exc)) from None
            except Exception as exc:
                raise LawError(f"controller {name!r}: {what} raised {type(exc).__name__}: "
                               f"{' '.join(str(exc).split())}") from exc
        return call

    def method(fn: Callable[..., Any], what: str, makes_kernel: bool) -> Callable[..., Any]:
        guarded = guard(fn, what)

        def call(self: Any, *args: Any) -> Any:
            made = guarded(self, *args)
            if makes_kernel and callable(made):
                return guard(made, f"the kernel from {what}")
            return made
        functools.update_wrapper(call, fn)
        return call

    ns: dict[str, Any] = {"__module__": cls.__module__, "__qualname__": cls.__qualname__,
                          "__doc__": cls.__doc__}
    for meth in ("__init__", "params", "reset"):
        own = getattr(cls, meth, None)
        if callable(own) and own is not getattr(object, meth, None):
            ns[meth] = _no_exit(own, name, f"{meth}()")
    if kind == "torque":
        ns["torque"] = method(cls.torque, "torque()", False)
        return type(cls)(cls.__name__, (cls,), ns)
    ns["compute"] = method(cls.compute, "compute()", False)
    for meth in ("kernel", "batched_kernel"):
        own = getattr(cls, meth, None)
        if callable(own) and own is not getattr(OuterLoopLaw, meth, None):
            ns[meth] = method(own, f"{meth}()", True)
    return type(cls)(cls.__name__, (cls,), ns)


def _exit_message(name: str, what: str, exc: SystemExit) -> str:
    return (f"controller {name!r}: {what} called sys.exit({short_repr(exc.code)}); a law "
            "cannot end the command")


def _no_exit(fn: Callable[..., Any], name: str, what: str) -> Callable[..., Any]:
    """``fn`` with a ``SystemExit`` it raises turned into a :class:`LawError` (other errors
    pass as they are: a constructor's ``ValueError`` is bad parameters)."""
    def call(*args: Any, **kw: Any) -> Any:
        try:
            return fn(*args, **kw)
        except SystemExit as exc:
            raise LawError(_exit_message(name, what, exc)) from None
    functools.update_wrapper(call, fn)
    return call


def get_controller(name: Any) -> ControllerEntry:
    """The registry entry of a built-in name or a ``package.module:ClassName`` path.

    Raises:
        ValueError: an unknown name (lists the valid ones), or a plugin path that does not
            import, names no class, or a class that is not an outer-loop law.
    """
    if isinstance(name, ControllerEntry):
        return name
    if isinstance(name, str) and name in REGISTRY:
        return REGISTRY[name]
    if is_plugin_name(name):
        entry = _load_plugin(name)
        REGISTRY[name] = entry
        return entry
    raise ValueError(f"unknown controller {short_repr(name)}; valid: {', '.join(BUILTIN)}, or "
                     "package.module:ClassName for your own law")


def make_law(name: str, **params: Any) -> Law:
    """Build a law by registry name with its defaults, overridden by ``params``.

    Raises:
        ValueError: unknown controller or a bad or unknown parameter.
    """
    return get_controller(name).make(**params)


def _fallback_colour(name: str) -> str:
    """One of :data:`EXTRA_COLOURS`, picked by a hash of ``name`` (stable across runs)."""
    return EXTRA_COLOURS[sum(map(ord, name)) % len(EXTRA_COLOURS)]


def label(name: Any) -> str:
    """Display label of ``name``: its entry's if the registry holds it (a user law is there
    once it has been loaded), else the name itself. Never imports anything, so a name read
    from a results file cannot run code."""
    entry = REGISTRY.get(str(name))
    return entry.label if entry is not None else str(name)


def colour(name: Any) -> str:
    """Plot colour of ``name``: its entry's, else a stable pick from :data:`EXTRA_COLOURS`
    (the colour a user law gets when it declares none). Never imports anything."""
    entry = REGISTRY.get(str(name))
    return entry.colour if entry is not None else _fallback_colour(str(name))


def nesting_map(law: str, nested: str, params: Mapping[str, Any]) -> dict[str, Any] | None:
    """``law``'s parameters that make it ``nested`` with ``params`` (through a chain of
    declared :class:`Nesting`, composed: adaptive_ctc ⊃ pbc_ctc ⊃ pd), or ``None`` when
    ``law`` does not contain ``nested``."""
    if law == nested:
        return dict(params)
    entry = get_controller(law)
    for n in entry.nests:
        inner = nesting_map(n.nested, nested, params)
        if inner is not None:
            return n.map(entry.default_params(), inner,
                         get_controller(n.nested).default_params())
    return None


def nesting_pairs(names: Any) -> list[tuple[str, str]]:
    """Every ``(law, nested)`` of ``names`` in which ``law`` contains ``nested`` (directly or
    through laws not in ``names``), in the order of ``names``."""
    names = list(names)
    out = []
    for a in names:
        for b in names:
            if a != b and _contains(a, b):
                out.append((a, b))
    return out


def _contains(law: str, nested: str) -> bool:
    entry = REGISTRY.get(law)
    if entry is None:
        return False
    return any(n.nested == nested or _contains(n.nested, nested) for n in entry.nests)
