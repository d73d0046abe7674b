"""Outer-loop laws (PD, PID, fuzzy) and the computed-torque wrapper.

``make_law("pd" | "pid" | "flc", **gains)`` builds a law with the documented defaults;
:class:`~pumactl.controllers.ctc.ComputedTorque` wraps it around a nominal model.
"""

from __future__ import annotations

from typing import Any

from pumactl.controllers.base import OuterLoopLaw
from pumactl.controllers.ctc import ComputedTorque
from pumactl.controllers.linear import DEFAULT_KI, DEFAULT_KP, DEFAULT_KV, PDLaw, PIDLaw

CONTROLLERS: dict[str, str] = {
    "pd": "PD-CTC: u = Kp·e + Kv·ė",
    "pid": "PID-CTC: u = Kp·e + Kv·ė + Ki·∫e dt",
    "flc": "FLC: u = fuzzy(e, ė), the paper's Mamdani controller (Table 1)",
}
"""Controller names and what they compute."""

LABELS: dict[str, str] = {"pd": "PD-CTC", "pid": "PID-CTC", "flc": "FLC"}
"""Display names as the paper writes them."""


def make_law(name: str, **gains: Any) -> OuterLoopLaw:
    """Build an outer-loop law by name with the default gains, overridden by ``gains``.

    Args:
        name: ``"pd"``, ``"pid"`` or ``"flc"``.
        **gains: constructor arguments of :class:`PDLaw`, :class:`PIDLaw` or
            :meth:`FuzzyLaw.matching_pd` (for ``flc``: ``kp``, ``kv`` set the slopes the
            fuzzy surface is scaled to match).

    Raises:
        ValueError: unknown name (lists the valid ones) or a bad gain.
    """
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)}")
    try:
        if name == "pd":
            return PDLaw(**gains)
        if name == "pid":
            return PIDLaw(**gains)
        from pumactl.controllers.fuzzy import FuzzyLaw

        return FuzzyLaw.matching_pd(**gains)
    except TypeError as exc:  # an unknown keyword
        raise ValueError(f"bad gains for controller {name!r}: {exc}") from None


__all__ = [
    "CONTROLLERS", "DEFAULT_KI", "DEFAULT_KP", "DEFAULT_KV", "LABELS", "ComputedTorque",
    "OuterLoopLaw", "PDLaw", "PIDLaw", "make_law",
]
