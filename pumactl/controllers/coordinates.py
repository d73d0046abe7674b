"""Natural coordinates of a law's small-signal loop: where the damping bound is a box bound.

With an exact model every joint of a computed-torque law closes ``ë + Kv·ė + Kp·e = 0`` (PD)
or ``e⃛ + Kv·ë + Kp·ė + Ki·e = 0`` (PID), ``Kp, Kv, Ki`` the law's small-signal gains
(:func:`pumactl.constraints.linearised_gains`). Searching the raw gains, the damping bound
``ζ ≥ ζ_min`` cuts a curved wedge out of the box; in the loop's natural coordinates it is the
lower edge of ζ's range:

=================  ============================================  ===========================
law                raw tunables                                  natural coordinates
=================  ============================================  ===========================
pd, dob, osc       ``kp = ωn²``, ``kv = 2ζωn`` (dob: + ``k_o``)   ``wn, zeta`` (+ ``k_o``)
pid                ``(s² + 2ζωn·s + ωn²)(s + ωi)`` =              ``wn, zeta, wi,
                   ``s³ + Kv·s² + Kp·s + Ki``                    integral_limit``
flc                ``S_u = Kp·S_e/f_x``, ``S_de = S_u·f_y/Kv``     ``wn, zeta, e_scale``
fpid               the PID's ``Kp, Kv, Ki`` placed as pid's,       ``wn, zeta, wi, e_scale,
                   the fuzzy scalings as flc's                   integral_limit``
=================  ============================================  ===========================

``ωn`` [rad/s] the natural frequency, ``ζ`` the damping ratio, ``ωi`` [rad/s] the integral's
corner (the real pole); the FLC's small-signal gains are ``S_u·f_x/S_e`` and ``S_u·f_y/S_de``
(``f_x, f_y`` the rule table's surface slopes at the origin, as
:meth:`~pumactl.controllers.fuzzy.FuzzyLaw.matching_pd` uses them), so its shape parameter
``S_e`` (where the law departs from the PD and saturates) stays as it is, and so do the
anti-windup clamp and the observer bandwidth. For osc the gains are the task-space ones
(``ẍ_e + Kv·ẋ_e + Kp·x_e = 0`` with an exact model). A law without an entry here (pdg, cpd:
their loops' frequencies depend on the inertia; smc, pbc, adaptive: real poles by structure;
plugins) is searched in its raw tunables.

:func:`to_law` maps natural values (scalars or 6 per joint) to the law's keywords,
:func:`from_law` maps back (exact for pd/flc; for pid a stable cubic's roots: a complex pair and
a real pole, or, all real, the slowest as ``ωi`` — every choice gives the same gains).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pumactl.controllers.registry import Tunable, get_controller

__all__ = ["COORDINATES", "NATURAL_NAMES", "ZETA_EDGE_MARGIN", "ZETA_FLOOR", "ZETA_MAX",
           "Coordinates",
           "coordinates_of", "from_law", "is_natural", "natural_tunables", "to_law"]

ZETA_MAX: float = 3.0
"""Upper edge of ζ's range (overdamped: the loop's damping counts 1 beyond ζ = 1)."""
ZETA_FLOOR: float = 0.05
"""Lower edge of ζ's range when no damping bound is set."""
ZETA_EDGE_MARGIN: float = 1e-5
"""ζ's lower edge is the damping bound times ``1 + ZETA_EDGE_MARGIN``: the damping check
probes the law's gains numerically (:func:`pumactl.constraints.linearised_gains`), and the
probed ζ falls short of the placed one by up to 1.8e-6 relative (the fuzzy PID at ωn = 1 rad/s;
pd 4e-16, pid 1.5e-13, flc 7.4e-7), which at the bare bound would rule a trial on the edge
out."""
WN_RANGE: tuple[float, float] = (1.0, 1000.0)
"""ωn's range [rad/s], log scale: √ of the joint laws' ``kp`` range [1, 1e6] s⁻²."""
WN_TASK_RANGE: tuple[float, float] = (1.0, 100.0)
"""ωn's range [rad/s] of the task-space law osc: √ of its ``kp`` range [1, 1e4] s⁻²."""
WI_RANGE: tuple[float, float] = (0.01, 1000.0)
"""ωi's range [rad/s], log scale."""
NATURAL_NAMES: tuple[str, ...] = ("wn", "zeta", "wi")
"""The names of the natural coordinates (the others a parametrisation keeps are raw)."""


@dataclass(frozen=True)
class Coordinates:
    """A law's natural parametrisation.

    Attributes:
        loop: ``"pd"`` (``wn, zeta``) or ``"pid"`` (``wn, zeta, wi``).
        fuzzy: the gains are the fuzzy scalings (flc, fpid), ``S_e`` kept.
        kept: raw tunables searched as they are (``k_o``, ``integral_limit``, ``e_scale``).
        task: a task-space loop (ωn's range :data:`WN_TASK_RANGE`).
    """

    loop: str
    fuzzy: bool = False
    kept: tuple[str, ...] = ()
    task: bool = False

    @property
    def natural(self) -> tuple[str, ...]:
        return ("wn", "zeta", "wi") if self.loop == "pid" else ("wn", "zeta")

    @property
    def names(self) -> tuple[str, ...]:
        """The search names, natural coordinates first."""
        return (*self.natural, *self.kept)


COORDINATES: dict[str, Coordinates] = {
    "pd": Coordinates("pd"),
    "pid": Coordinates("pid", kept=("integral_limit",)),
    "flc": Coordinates("pd", fuzzy=True, kept=("e_scale",)),
    "fpid": Coordinates("pid", fuzzy=True, kept=("e_scale", "integral_limit")),
    "dob": Coordinates("pd", kept=("k_o",)),
    "osc": Coordinates("pd", task=True),
}
"""The laws searched in natural coordinates, by registry name."""


def coordinates_of(controller: str) -> Coordinates | None:
    """The natural parametrisation of ``controller`` (a registry name), or ``None``."""
    return COORDINATES.get(get_controller(controller).name)


def is_natural(controller: str, params: Mapping[str, Any]) -> bool:
    """True when ``params`` name a natural coordinate (``wn``, ``zeta``, ``wi``) of a law
    that has them."""
    return coordinates_of(controller) is not None and any(k in params for k in NATURAL_NAMES)


def natural_tunables(controller: str, zeta_min: float | None) -> tuple[Tunable, ...]:
    """The search tunables of ``controller`` in natural coordinates: ``wn`` (log), ``zeta``
    on ``[zeta_min·(1 + ZETA_EDGE_MARGIN), ZETA_MAX]`` (linear; ``ZETA_FLOOR`` without a
    bound), ``wi`` (log) for a
    PID-type loop, then the kept raw tunables with their declared ranges.

    Raises:
        ValueError: no natural coordinates for the law, or ``zeta_min`` ≥ :data:`ZETA_MAX`.
    """
    entry = get_controller(controller)
    co = COORDINATES.get(entry.name)
    if co is None:
        raise ValueError(f"controller {entry.name!r} has no natural coordinates; laws that "
                         f"have them: {', '.join(COORDINATES)}")
    lo = ZETA_FLOOR if zeta_min is None else float(zeta_min) * (1.0 + ZETA_EDGE_MARGIN)
    if not lo < ZETA_MAX:
        raise ValueError(f"the damping bound {lo!r} must lie below zeta's upper edge "
                         f"{ZETA_MAX}")
    wn = WN_TASK_RANGE if co.task else WN_RANGE
    out = [Tunable("wn", *wn, unit="rad/s", description="natural frequency ωn"),
           Tunable("zeta", lo, ZETA_MAX, log=False, unit="1", description="damping ratio ζ")]
    if co.loop == "pid":
        out.append(Tunable("wi", *WI_RANGE, unit="rad/s",
                           description="integral corner frequency ωi"))
    declared = entry.tunable_by_name()
    out.extend(declared[k] for k in co.kept)
    return tuple(out)


@functools.cache
def _slopes(controller: str) -> tuple[float, float]:
    """``(f_x, f_y)`` of the law's default rule table (measured on its surface)."""
    fx, fy = get_controller(controller).make().surface_slopes
    return float(fx), float(fy)


def _out(x: np.ndarray, like: Any) -> Any:
    return float(x) if np.ndim(like) == 0 else [float(v) for v in np.broadcast_to(x, (6,))]


def _arr(params: Mapping[str, Any], name: str) -> np.ndarray:
    if name not in params:
        raise ValueError(f"missing parameter {name!r}")
    a = np.asarray(params[name], dtype=np.float64)
    if a.ndim not in (0, 1) or (a.ndim == 1 and a.size != 6) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite number or 6 finite numbers, got "
                         f"{params[name]!r}")
    return a


def to_law(controller: str, natural: Mapping[str, Any]) -> dict[str, Any]:
    """The law's keywords (its raw tunables) from natural values, a number or 6 each (the
    result has 6 per tunable if any input has).

    Raises:
        ValueError: a missing or non-finite value, ``wn``/``wi`` not positive.
    """
    entry = get_controller(controller)
    co = COORDINATES.get(entry.name)
    if co is None:
        raise ValueError(f"controller {entry.name!r} has no natural coordinates")
    vals = {k: _arr(natural, k) for k in co.names}
    like = next((v for v in vals.values() if v.ndim == 1), vals["wn"])
    for k in ("wn", "wi"):
        if k in vals and not np.all(vals[k] > 0):
            raise ValueError(f"{k} must be > 0 rad/s, got {natural[k]!r}")
    wn, zeta = vals["wn"], vals["zeta"]
    if co.loop == "pid":
        wi = vals["wi"]
        kp, kv, ki = wn * wn + 2 * zeta * wn * wi, 2 * zeta * wn + wi, wn * wn * wi
    else:
        kp, kv, ki = wn * wn, 2 * zeta * wn, None
    out: dict[str, Any] = {}
    if co.fuzzy:
        fx, fy = _slopes(entry.name)
        e = vals["e_scale"]
        u = kp * e / fx
        out.update(e_scale=_out(e, like), de_scale=_out(u * fy / kv, like),
                   u_scale=_out(u, like))
    else:
        out.update(kp=_out(kp, like), kv=_out(kv, like))
    if ki is not None:
        out["ki"] = _out(ki, like)
    for k in co.kept:
        out.setdefault(k, _out(vals[k], like))
    return {t.name: out[t.name] for t in entry.tunable}


def _pid_natural(kp: float, kv: float, ki: float) -> tuple[float, float, float]:
    roots = np.roots([1.0, kv, kp, ki])
    if not np.all(roots.real < 0):
        raise ValueError(f"kp={kp!r}, kv={kv!r}, ki={ki!r} is not a stable loop "
                         "(s³ + Kv·s² + Kp·s + Ki has a root with Re ≥ 0): no natural "
                         "coordinates")
    real = roots[np.abs(roots.imag) <= 1e-9 * np.abs(roots)]
    if real.size == 1:  # a complex pair and the integral's real pole
        pair = roots[np.abs(roots.imag) > 1e-9 * np.abs(roots)][0]
        wi = -float(real[0].real)
        wn = float(abs(pair))
        return wn, -float(pair.real) / wn, wi
    r = np.sort(-real.real)  # all real: the slowest is the integral's corner
    wi, a, b = float(r[0]), float(r[1]), float(r[2])
    wn = math.sqrt(a * b)
    return wn, (a + b) / (2 * wn), wi


def from_law(controller: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """The natural values (a number or 6 each, like the input) of the law's keywords.

    Raises:
        ValueError: a missing or non-finite tunable, a non-positive gain, an unstable PID
            loop.
    """
    entry = get_controller(controller)
    co = COORDINATES.get(entry.name)
    if co is None:
        raise ValueError(f"controller {entry.name!r} has no natural coordinates")
    vals = {t.name: _arr(params, t.name) for t in entry.tunable}
    like = next((v for v in vals.values() if v.ndim == 1), next(iter(vals.values())))
    if co.fuzzy:
        fx, fy = _slopes(entry.name)
        kp = vals["u_scale"] * fx / vals["e_scale"]
        kv = vals["u_scale"] * fy / vals["de_scale"]
    else:
        kp, kv = vals["kp"], vals["kv"]
    if not (np.all(kp > 0) and np.all(kv > 0)):
        raise ValueError(f"{entry.name}: the small-signal gains must be > 0 for natural "
                         f"coordinates, got Kp={kp.tolist()!r}, Kv={kv.tolist()!r}")
    kp6, kv6 = np.broadcast_to(kp, (6,)), np.broadcast_to(kv, (6,))
    out: dict[str, Any] = {}
    if co.loop == "pid":
        ki6 = np.broadcast_to(vals["ki"], (6,))
        nat = np.array([_pid_natural(float(kp6[j]), float(kv6[j]), float(ki6[j]))
                        for j in range(6)])
        for i, k in enumerate(("wn", "zeta", "wi")):
            out[k] = _out(nat[:, i] if like.ndim else nat[0, i], like)
    else:
        wn = np.sqrt(kp6)
        out.update(wn=_out(wn if like.ndim else wn[0], like),
                   zeta=_out((kv6 / (2 * wn)) if like.ndim else kv6[0] / (2 * wn[0]), like))
    for k in co.kept:
        out[k] = _out(vals[k], like)
    return {k: out[k] for k in co.names}
