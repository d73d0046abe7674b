"""Argument checks shared by the public API: each error names the argument and the value."""

from __future__ import annotations

import math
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
