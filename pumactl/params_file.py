"""Controller parameter files: ``--params FILE.json``.

Two shapes are accepted:

* a tuner's ``best_params.json`` (``pumactl tune``): ``{"controller": "pid", "params":
  {"kp": ..., "kv": ..., "ki": ...}, ...}``; the parameters apply to that controller, and the
  file is refused by a command that does not run it;
* a plain object ``{"param": value, ...}``; it applies to the one controller of the command
  (refused when the command runs several: then name the controller as above).

Values are numbers or lists of 6 numbers (per joint), by the controller's registry names
(``kp``, ``kv``, ``ki``, ``e_scale``, ``de_scale``, ``u_scale``...) or, for a law with natural
coordinates (:mod:`pumactl.controllers.coordinates`: pd, pid, flc, fpid, dob, osc), by those
(``wn``, ``zeta``, ``wi`` and the raw tunables the law keeps, e.g. ``{"wn": 30, "zeta": 0.7}``
for pd), turned into the law's keywords first; not both for one law. Every key is checked
against the controller's parameters; the values are then checked by the law as the gain flags
are (one rule for ``--ki 0`` and ``{"ki": 0}``: the law's own, e.g. gains >= 0). A start point
of a search (``tune --start-from``) is also checked against the declared tunable ranges.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pumactl._validate import has_non_number, short_repr
from pumactl.controllers import coordinates
from pumactl.controllers.registry import get_controller
from pumactl.io import read_json_file

__all__ = ["check_params", "from_natural", "load_params", "read_params_json"]


def read_params_json(path: str | Path) -> Any:
    """The parsed JSON of ``path``, or ``ValueError`` (see :func:`pumactl.io.read_json_file`:
    a regular file only, NaN/Infinity refused)."""
    return read_json_file(path, "parameter file")


def check_params(controller: str, params: Mapping[str, Any], *, source: str = "params",
                 bounds: bool = True) -> dict[str, Any]:
    """Check keys (and, with ``bounds``, the tunable ranges) of ``params`` for ``controller``.

    Raises:
        ValueError: an unknown key, or a tunable value outside its declared range.
    """
    entry = get_controller(controller)
    out = entry.check_params(params, source=source)
    numeric = {t.name for t in entry.tunable} | set(entry.gain_params)
    for key, value in out.items():
        if key in numeric and has_non_number(value):
            raise ValueError(f"{source}: {key} = {short_repr(value)} must be a number or a list "
                             "of 6 numbers (not a boolean or a string)")
    if bounds:
        tunable = entry.tunable_by_name()
        for key, value in out.items():
            t = tunable.get(key)
            if t is None:
                continue
            try:
                ok = t.contains(value)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"{source}: {key} = {value!r} is outside its declared range "
                                 f"[{t.low:g}, {t.high:g}] for controller {entry.name!r}")
    return out


def from_natural(controller: str, params: Mapping[str, Any], *, source: str = "params"
                 ) -> dict[str, Any]:
    """``params`` with natural coordinates (``wn``, ``zeta``, ``wi`` and the kept raw tunables)
    replaced by the law's keywords (:func:`~pumactl.controllers.coordinates.to_law`); other
    keys as they are; unchanged when it names no natural coordinate.

    Raises:
        ValueError: natural and raw gains for the same law, a missing or non-numeric
            coordinate (names the file and the key).
    """
    if not coordinates.is_natural(controller, params):
        return dict(params)
    co = coordinates.coordinates_of(controller)
    entry = get_controller(controller)
    kept = set(co.kept)
    raw = sorted(t.name for t in entry.tunable if t.name in params and t.name not in kept)
    if raw:
        raise ValueError(f"{source}: give either natural coordinates ({', '.join(co.names)}) "
                         f"or the raw gains ({', '.join(raw)}) for controller {entry.name!r}, "
                         "not both")
    for key in co.names:
        if key in params and has_non_number(params[key]):
            raise ValueError(f"{source}: {key} = {short_repr(params[key])} must be a number or "
                             "a list of 6 numbers (not a boolean or a string)")
    try:
        law = coordinates.to_law(entry.name, params)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source}: natural coordinates of {entry.name!r}: {exc}") from None
    rest = {k: v for k, v in params.items() if k not in co.names}
    return {**rest, **law}


def load_params(path: str | Path, controllers: Sequence[str], *, bounds: bool = False
                ) -> tuple[str, dict[str, Any]]:
    """Read a parameter file for a command that runs ``controllers``; with ``bounds``, every
    tunable value must lie in its declared range (a search's start point).

    Returns:
        ``(controller, params)``.

    Raises:
        ValueError: unreadable, not an object, made for a controller the command does not run,
            a plain object with several controllers, an unknown key, a value that is no
            number, or (``bounds``) a value out of range.
    """
    data = read_params_json(path)
    src = str(path)
    if not isinstance(data, Mapping):
        raise ValueError(f"{src}: expected a JSON object, got {type(data).__name__}")
    names = [get_controller(c).name for c in controllers]
    if "controller" in data and "params" in data:
        target = data["controller"]
        values = data["params"]
        # compared as a string with the names the command runs: a name read from a data
        # file is never looked up in the registry (a plugin path there would import it)
        if not isinstance(target, str) or target not in names:
            raise ValueError(f"{src} was made for controller {short_repr(target)}, but this "
                             f"command runs {', '.join(names)}")
        if not isinstance(values, Mapping):
            raise ValueError(f"{src}: 'params' must be an object, got "
                             f"{type(values).__name__}")
    else:
        if len(names) != 1:
            raise ValueError(f"{src} is a plain parameter object, but this command runs "
                             f"{len(names)} controllers ({', '.join(names)}); write "
                             '{"controller": NAME, "params": {...}} instead')
        target, values = names[0], data
    return target, check_params(target, from_natural(target, values, source=src), source=src,
                                bounds=bounds)
