"""Argument checks shared by the public API: each error names the argument and the value."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


def short_repr(value: Any) -> str:
    """``repr(value)``, cut to 120 characters, for error messages."""
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


def one_line(text: Any, limit: int | None = None) -> str:
    """``str(text)`` (a message, an exception) on one line: runs of whitespace, newlines
    included, become one space; cut to ``limit`` characters (ending in ``...``) if given."""
    out = " ".join(str(text).split())
    return out if limit is None or len(out) <= limit else out[:limit - 3] + "..."


def has_non_number(value: Any) -> bool:
    """True if ``value`` is, or (as a list or array) holds, a boolean or a string."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "bUSO" and (value.dtype.kind != "O" or any(
            has_non_number(v) for v in value.ravel().tolist()))
    if isinstance(value, (list, tuple)):
        return any(has_non_number(v) for v in value)
    return False


def finite_float(name: str, value: Any, *, positive: bool = False,
                 nonnegative: bool = False) -> float:
    """Return ``value`` as a float, or raise ``ValueError`` naming ``name``.

    A real number only: strings (``"5"``) and booleans are refused, not converted.
    """
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise ValueError(f"{name} must be a real number, got {short_repr(value)}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {short_repr(value)}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x}")
    if positive and x <= 0.0:
        raise ValueError(f"{name} must be > 0, got {x}")
    if nonnegative and x < 0.0:
        raise ValueError(f"{name} must be >= 0, got {x}")
    return x


def vector(name: str, value: ArrayLike, n: int = 6, *, positive: bool = False,
           nonnegative: bool = False, scalar_ok: bool = True) -> NDArray[np.float64]:
    """Return ``value`` as a finite float array of shape ``(n,)``.

    A scalar is broadcast to all ``n`` entries when ``scalar_ok``. Raises ``ValueError``
    that names ``name``, shows the offending value and says what was expected. Real numbers
    only: booleans and strings (``true``, ``"100"``) are refused, not converted.
    """
    if has_non_number(value):
        raise ValueError(
            f"{name} must be a number or a sequence of {n} numbers (not booleans or strings), "
            f"got {short_repr(value)}")
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a number or a sequence of {n} numbers, got {short_repr(value)}"
        ) from None
    if arr.ndim == 0 and scalar_ok:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(
            f"{name} must be {'a scalar or ' if scalar_ok else ''}of shape ({n},), "
            f"got shape {arr.shape}: "
            f"{short_repr(value)}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    if positive and np.any(arr <= 0.0):
        raise ValueError(f"{name} must be > 0 on every joint, got {arr.tolist()}")
    if nonnegative and np.any(arr < 0.0):
        raise ValueError(f"{name} must be >= 0 on every joint, got {arr.tolist()}")
    return arr


# --------------------------------------------------------------------------- display strings
# A plugin's colour and label reach matplotlib, Markdown tables, HTML, SVG and the replay's
# JavaScript. A colour is checked to be a colour (then it is inert in every one of them); a
# label is text, escaped where it lands, but refused here when it carries what a page check
# or a Markdown link would read as active content.

CSS_COLOUR_NAMES: frozenset[str] = frozenset("""
aliceblue antiquewhite aqua aquamarine azure beige bisque black blanchedalmond blue
blueviolet brown burlywood cadetblue chartreuse chocolate coral cornflowerblue cornsilk
crimson cyan darkblue darkcyan darkgoldenrod darkgray darkgreen darkgrey darkkhaki
darkmagenta darkolivegreen darkorange darkorchid darkred darksalmon darkseagreen
darkslateblue darkslategray darkslategrey darkturquoise darkviolet deeppink deepskyblue
dimgray dimgrey dodgerblue firebrick floralwhite forestgreen fuchsia gainsboro ghostwhite
gold goldenrod gray green greenyellow grey honeydew hotpink indianred indigo ivory khaki
lavender lavenderblush lawngreen lemonchiffon lightblue lightcoral lightcyan
lightgoldenrodyellow lightgray lightgreen lightgrey lightpink lightsalmon lightseagreen
lightskyblue lightslategray lightslategrey lightsteelblue lightyellow lime limegreen linen
magenta maroon mediumaquamarine mediumblue mediumorchid mediumpurple mediumseagreen
mediumslateblue mediumspringgreen mediumturquoise mediumvioletred midnightblue mintcream
mistyrose moccasin navajowhite navy oldlace olive olivedrab orange orangered orchid
palegoldenrod palegreen paleturquoise palevioletred papayawhip peachpuff peru pink plum
powderblue purple rebeccapurple red rosybrown royalblue saddlebrown salmon sandybrown
seagreen seashell sienna silver skyblue slateblue slategray slategrey snow springgreen
steelblue tan teal thistle tomato turquoise violet wheat white whitesmoke yellow
yellowgreen
""".split())
"""The CSS Color Module 4 named colours (the 148 that CSS, SVG, matplotlib's ``CSS4_COLORS``
and Three.js's ``Color`` all know)."""

_HEX_COLOUR = re.compile(r"#[0-9A-Fa-f]{6}")
LABEL_MAX_CHARS: int = 60
"""Longest display label [characters] (tables, legends, video overlays)."""
_ACTIVE_IN_LABEL = re.compile(
    r"url\s*\(|@import|expression\s*\(|\]\s*\(|\b(?:java|vb)script\s*:|\bdata\s*:|<|>|`",
    re.IGNORECASE)


def css_colour(what: str, value: Any) -> str:
    """``value`` if it is a colour: ``#rrggbb`` or a CSS named colour (lowercased).

    Raises:
        ValueError: naming ``what`` and the value, saying what was expected.
    """
    if isinstance(value, str):
        if _HEX_COLOUR.fullmatch(value):
            return value
        if value.lower() in CSS_COLOUR_NAMES:
            return value.lower()
    raise ValueError(f"{what} must be a colour: '#rrggbb' (6 hex digits) or a CSS named "
                     f"colour like 'teal', got {short_repr(value)}")


def display_label(what: str, value: Any) -> str:
    """``value`` on one line (runs of whitespace become one space) if it is a label: a
    non-empty string of at most :data:`LABEL_MAX_CHARS` printable characters without
    ``<``, ``>``, backquotes, Markdown links, ``url(``, ``@import`` or a ``javascript:``
    scheme.

    Raises:
        ValueError: naming ``what`` and the value, saying what was expected.
    """
    if not isinstance(value, str):
        raise ValueError(f"{what} must be a string, got {short_repr(value)}")
    text = one_line(value)
    if not text or len(text) > LABEL_MAX_CHARS or not text.isprintable():
        raise ValueError(f"{what} must be 1 to {LABEL_MAX_CHARS} printable characters, got "
                         f"{short_repr(value)}")
    bad = _ACTIVE_IN_LABEL.search(text)
    if bad:
        raise ValueError(f"{what} must be plain text (no '<', '>', backquotes, Markdown links, "
                         f"url(, @import or script: links), got {short_repr(value)} (at "
                         f"{bad.group(0)!r})")
    return text
