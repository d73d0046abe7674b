"""Paper figures: tracking, errors, controller comparisons, the fuzzy controller, sweeps.

Every function draws on its own :class:`matplotlib.figure.Figure` with an Agg canvas (no
pyplot state, so thousands of figures leak nothing), writes it atomically with
:func:`pumactl.io.atomic_path` and returns the written :class:`~pathlib.Path`. The format
follows the suffix of ``path`` (``.png``, ``.pdf`` or ``.svg``; PNG at 170 dpi by default).
An existing file is never replaced unless ``overwrite=True``
(:class:`pumactl.io.OutputExistsError`, a :class:`FileExistsError`, otherwise).

Conventions:

* angles are radians in every argument and **degrees on every axis**; a tiny error is drawn
  in a scaled unit such as ``10⁻³ deg`` (said in the axis label) rather than with an offset;
* joints are indexed ``0..5`` in arguments and named ``q1..q6`` on the figures, as the
  paper does (its Figs 11–20 show ``q5``, index 4);
* one colour per controller in every figure (Okabe–Ito, colour-blind safe): PD-CTC blue,
  PID-CTC vermilion, FLC bluish green; the reference is dashed black;
* figures use constrained layout and fonts of at least 10 pt at the saved size;
* the title is the figure's (its suptitle, above the axes and any legend beside them);
  one too long for a line, such as a tune title naming a ``package.module:ClassName``
  plugin, is broken into lines that fit the figure's width, never clipped.
"""

from __future__ import annotations

import math
import os
import re
import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


@contextmanager
def _quiet_matplotlib_import() -> Iterator[None]:
    """matplotlib's own warnings while it imports, off: with an unwritable ``MPLCONFIGDIR``
    (or home) it logs two lines to stderr and uses a temporary folder, which is what it should
    do here, silently (the figures need no config or cache that outlives the command)."""
    import logging

    log = logging.getLogger("matplotlib")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


with _quiet_matplotlib_import():
    import matplotlib as mpl


def _select_headless_backend() -> None:
    """Use Agg for pyplot when there is no display, unless the user chose a backend.

    The figures below never go through pyplot, so this only spares a later
    ``import matplotlib.pyplot`` on a headless machine from probing for a GUI backend.
    """
    if os.environ.get("MPLBACKEND") or "matplotlib.pyplot" in sys.modules:
        return
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return
    if sys.platform in ("darwin", "win32"):
        return
    chosen = getattr(mpl.rcParams, "_get_backend_or_none", None)
    if chosen is not None and chosen() is None:
        mpl.use("Agg")


with _quiet_matplotlib_import():
    _select_headless_backend()
    from matplotlib import colors as mcolors
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

from pumactl.controllers.registry import EXTRA_COLOURS as _EXTRA_COLORS  # noqa: E402
from pumactl.io import OutputExistsError, atomic_path  # noqa: E402

DEFAULT_DPI = 170
"""Resolution of saved raster figures [dots per inch]."""

N_JOINTS = 6
FUZZY_LABELS: tuple[str, ...] = ("NB", "NM", "NS", "ZE", "PS", "PM", "PB")
"""The seven linguistic labels, negative big to positive big."""

JOINT_COLORS: tuple[str, ...] = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#D55E00",
                                 "#56B4E9")
"""One Okabe–Ito colour per joint (no yellow: too pale on white)."""

REFERENCE_STYLE: dict[str, Any] = {"color": "black", "linestyle": (0, (5, 3)),
                                   "linewidth": 1.3}
"""Line style of the reference trajectory ``q_d``."""

# Diverging, colour-blind-safe colours for NB..PB (ColorBrewer RdBu, grey centre): lighter
# ones for rule-table cells, darker ones for membership-function lines on white.
_FUZZY_COLORS = ("#2166AC", "#4393C3", "#92C5DE", "#555555", "#F4A582", "#D6604D", "#B2182B")
_FUZZY_LINE_COLORS = ("#053061", "#2166AC", "#4393C3", "#404040", "#D6604D", "#B2182B",
                      "#67001F")

_STYLE: dict[str, Any] = {
    "font.size": 11,
    "axes.titlesize": 11.5,
    "axes.labelsize": 11,
    "xtick.labelsize": 10,
    "ytick.labelsize": 10,
    "legend.fontsize": 10,
    "legend.title_fontsize": 10,
    "figure.titlesize": 12.5,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.axisbelow": True,
    "lines.linewidth": 1.6,
    "legend.framealpha": 0.92,
    "legend.edgecolor": "0.8",
    "figure.facecolor": "white",
    "savefig.facecolor": "white",
    "axes.formatter.use_mathtext": True,
    "axes.formatter.useoffset": False,
    "svg.fonttype": "none",
    "pdf.fonttype": 42,
}

_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
_SAVE_FORMATS = ("png", "pdf", "svg")


# --------------------------------------------------------------------------- helpers

def controller_label(name: str) -> str:
    """Display name of a controller as the paper writes it (``"pd"`` → ``"PD-CTC"``):
    :func:`pumactl.controllers.registry.label`. Unknown names are returned unchanged."""
    from pumactl.controllers.registry import label

    return label(name)


def controller_color(name: str) -> str:
    """The controller's colour (hex), the same in every figure:
    :func:`pumactl.controllers.registry.colour` (built-ins have fixed Okabe–Ito colours —
    PD-CTC blue, PID-CTC vermilion, FLC bluish green, fuzzy PID purple; any other name a
    stable pick of further colour-blind-safe colours)."""
    from pumactl.controllers.registry import colour

    return colour(name)


def _target(path: str | Path, overwrite: bool) -> tuple[Path, str]:
    """Check ``path`` before any drawing; return it and the save format."""
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"path must be a str or os.PathLike, got {path!r}")
    target = Path(path)
    fmt = target.suffix.lower().lstrip(".")
    if fmt not in _SAVE_FORMATS:
        raise ValueError(
            f"path {str(target)!r} must end in one of "
            f"{', '.join('.' + f for f in _SAVE_FORMATS)}"
        )
    if target.is_dir():
        raise ValueError(f"path {str(target)!r} is a directory")
    if target.exists() and not overwrite:
        raise OutputExistsError(f"{target} already exists; pass overwrite=True to replace it")
    return target, fmt


@contextmanager
def _figure(path: str | Path, overwrite: bool, figsize: tuple[float, float],
            dpi: int = DEFAULT_DPI, **subplot_kw: Any) -> Iterator[tuple[Figure, Path]]:
    """Yield a styled constrained-layout figure; save it to ``path`` when the body ends."""
    target, fmt = _target(path, overwrite)
    if isinstance(dpi, bool) or not isinstance(dpi, (int, np.integer)) or not 50 <= dpi <= 600:
        raise ValueError(f"dpi must be an integer between 50 and 600, got {dpi!r}")
    dpi = int(dpi)
    with mpl.rc_context(_STYLE):
        fig = Figure(figsize=figsize, dpi=dpi, layout="constrained", **subplot_kw)
        FigureCanvasAgg(fig)
        yield fig, target
        if target.exists() and not overwrite:  # appeared while we were drawing
            raise OutputExistsError(
                f"{target} already exists; pass overwrite=True to replace it")
        with atomic_path(target) as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi)


_TITLE_MARGIN_IN = 0.1
"""Space kept free of the title at each side of the figure [in]."""

# A title's words: runs of non-blank characters, a mathtext span ``$...$`` (spaces and all)
# kept whole.
_TITLE_WORD = re.compile(r"(?:\$[^$]*\$|[^\s$]+|\$)+")
# Where a word too long for a line may be broken: after one of these.
_TITLE_BREAK = re.compile(r"[^.:/_\-]+[.:/_\-]*|[.:/_\-]+")


def _set_title(fig: Figure, text: str, *, fontsize: float | None = None) -> Any:
    """Set ``text`` as ``fig``'s title (its suptitle), in lines that fit the figure's width.

    A title that fits the width (less :data:`_TITLE_MARGIN_IN` each side) stays one line,
    unchanged. A longer one is broken at spaces into the fewest lines that fit, made as
    even in width as those allow; a word too long for a line on its own, such as a long
    ``package.module:ClassName``, is broken after a ``.``, ``:``, ``/``, ``_`` or ``-``,
    else anywhere. If a line is still too wide (one huge mathtext span), the font is made
    smaller until it fits. Widths are measured with the figure's renderer, so this holds for
    any title, font and figure size; constrained layout then makes room for the lines.

    Returns:
        The title's :class:`matplotlib.text.Text`.
    """
    title = fig.suptitle(text, **({} if fontsize is None else {"fontsize": fontsize}))
    renderer = fig.canvas.get_renderer()
    avail = fig.bbox.width - 2 * _TITLE_MARGIN_IN * fig.dpi

    widths: dict[str, float] = {}

    def width(s: str) -> float:
        if s not in widths:
            title.set_text(s)
            widths[s] = float(title.get_window_extent(renderer).width)
        return widths[s]

    if width(text) <= avail:
        title.set_text(text)
        return title

    def pieces(word: str) -> list[str]:
        """``word`` in parts no wider than ``avail`` (one part if it fits or is math)."""
        if "$" in word or width(word) <= avail:
            return [word]
        out: list[str] = []
        for part in _TITLE_BREAK.findall(word):
            while part:  # a part too wide by itself is broken anywhere
                lo, hi = 1, len(part)  # the longest head that fits (at least 1 character)
                while lo < hi:
                    mid = (lo + hi + 1) // 2
                    lo, hi = (mid, hi) if width(part[:mid]) <= avail else (lo, mid - 1)
                head, part = part[:lo], part[lo:]
                if out and width(out[-1] + head) <= avail:
                    out[-1] += head
                else:
                    out.append(head)
        return out

    def wrap(tokens: list[tuple[str, str]], w: float) -> list[str] | None:
        """Greedy lines no wider than ``w``; ``None`` if a piece alone is wider, unless ``w``
        is the whole width (then that piece gets a line of its own)."""
        lines: list[str] = []
        for piece, sep in tokens:
            joined = lines[-1] + sep + piece if lines else piece
            if lines and width(joined) <= w:
                lines[-1] = joined
            elif w >= avail or width(piece) <= w:
                lines.append(piece)
            else:
                return None
        return lines

    out: list[str] = []
    for line in text.split("\n"):  # the caller's line breaks stay
        # (piece, separator before it): words broken into pieces join with no space.
        tokens = [(p, "" if k else " ") for word in _TITLE_WORD.findall(line)
                  for k, p in enumerate(pieces(word))]
        fewest = wrap(tokens, avail) or [""]
        lo, hi = 0.0, avail  # the narrowest width that needs no more lines: even lines
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            trial = wrap(tokens, mid)
            if trial is not None and len(trial) <= len(fewest):
                hi = mid
            else:
                lo = mid
        out.extend(wrap(tokens, hi) or fewest)
    wrapped = "\n".join(out)
    widest = width(wrapped)
    size = title.get_fontsize()
    while widest > avail and size > 1.0:  # only a line that cannot be broken is left
        size *= max(0.5, 0.98 * avail / widest)
        title.set_fontsize(size)
        title.set_text(wrapped)
        widest = float(title.get_window_extent(renderer).width)
    title.set_text(wrapped)
    return title


def _joint_index(joint: Any) -> int:
    if isinstance(joint, bool) or not isinstance(joint, (int, np.integer)) \
            or not 0 <= int(joint) < N_JOINTS:
        raise ValueError(f"joint must be an integer index 0..5 (q1..q6), got {joint!r}")
    return int(joint)


def _check_result(result: Any, name: str = "result") -> None:
    """Raise ``ValueError`` naming ``name`` if ``result`` is not a usable SimResult."""
    try:
        t = np.asarray(result.time_s, dtype=float)
        q = np.asarray(result.q, dtype=float)
        q_d = np.asarray(result.q_d, dtype=float)
    except AttributeError as exc:
        raise ValueError(f"{name} must be a SimResult (time_s, q, q_d), {exc}") from None
    n = t.shape[0] if t.ndim == 1 else -1
    if n < 2 or q.shape != (n, N_JOINTS) or q_d.shape != (n, N_JOINTS):
        raise ValueError(
            f"{name} must have time_s (n,) with n >= 2 and q, q_d (n, 6); got shapes "
            f"{t.shape}, {q.shape}, {q_d.shape}"
        )


def _scenario_name(result: Any) -> str:
    scen = getattr(result, "scenario", None)
    if isinstance(scen, Mapping):
        return str(scen.get("name", "?"))
    return str(scen) if scen is not None else "?"


def _heading(result: Any) -> str:
    return f"{controller_label(result.controller)}, scenario “{_scenario_name(result)}”"


def _error_unit(max_abs_deg: float) -> tuple[float, str]:
    """Factor and unit for an error axis in degrees: ``deg`` or ``10⁻ᵏ deg`` if tiny."""
    if not math.isfinite(max_abs_deg) or max_abs_deg <= 0 or max_abs_deg >= 0.1:
        return 1.0, "deg"
    exp = 3 * math.floor(math.log10(max_abs_deg) / 3)
    return 10.0 ** (-exp), f"10{str(exp).translate(_SUPERSCRIPT)} deg"


def _held_s(result: Any) -> tuple[float, float] | None:
    """``(t_grasp, t_release)`` [s] of a run that held its payload for part of the run (its
    report's ``payload_held``), else ``None``."""
    held = (getattr(result, "extra", None) or {}).get("payload_held")
    if not isinstance(held, Mapping):
        return None
    return float(held["from_s"]), float(held["to_s"])


GRASP_STYLE = {"color": "#b8860b", "linewidth": 1.3}
"""The grasp and release lines (the payload's gold, darker): solid at the grasp, dashed at
the release."""


def _mark_events(ax: Any, result: Any, label: bool) -> list[Any]:
    """Thin vertical lines at the end of the move, at a step disturbance and at the grasp
    and the release of a held payload, if any.

    Returns the lines drawn (labelled if ``label``).
    """
    lines = []
    held = _held_s(result)
    if held is not None:
        for name, ts, style in (("grasp", held[0], "-"), ("release", held[1], "--")):
            lines.append(ax.axvline(ts, linestyle=style, **GRASP_STYLE,
                                    label=f"{name} (t = {ts:.3g} s)" if label else None))
    duration = getattr(result, "duration_s", None)
    t_end = float(np.asarray(result.time_s)[-1])
    if duration is not None and 0 < float(duration) < t_end - 1e-9:
        lines.append(ax.axvline(
            float(duration), color="0.45", linestyle=":", linewidth=1.1,
            label=f"end of move (t = {float(duration):g} s)" if label else None))
    scen = getattr(result, "scenario", None)
    dist = scen.get("disturbance") if isinstance(scen, Mapping) else None
    if isinstance(dist, Mapping) and dist.get("t_step_s") is not None:
        ts = float(dist["t_step_s"])
        if 0 < ts < t_end:
            lines.append(ax.axvline(
                ts, color="0.25", linestyle="-.", linewidth=1.1,
                label=f"disturbance step (t = {ts:g} s)" if label else None))
    return lines


def _finite_1d(name: str, value: ArrayLike, *, increasing: bool = False,
               min_len: int = 2) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 1-D array of numbers") from None
    if arr.ndim != 1 or arr.size < min_len:
        raise ValueError(f"{name} must be 1-D with at least {min_len} values, got shape "
                         f"{arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    if increasing and np.any(np.diff(arr) <= 0):
        raise ValueError(f"{name} must be strictly increasing")
    return arr


# --------------------------------------------------------------------------- runs

def _sym(letter: str, j: int | None = None, ref: bool = False) -> str:
    """Mathtext symbol such as ``q_5``, ``q_{d,5}``, ``e`` or ``q_d``."""
    sub = ",".join(([r"\mathrm{d}"] if ref else []) + ([str(j + 1)] if j is not None else []))
    return f"${letter}_{{{sub}}}$" if sub else f"${letter}$"


def _legend_above(ax: Any, margin_in: float = 1.3, handles: list[Any] | None = None) -> None:
    """A legend between the axes and the figure title, with as many columns as fit.

    Entries (``handles``, default all labelled artists of ``ax``) read row by row. It becomes
    the axes' main legend, which constrained layout makes room for (a legend added with
    ``add_artist`` gets none). ``margin_in`` is the part of the figure width not available to
    the axes (tick labels, axis label) [in]. A one-row legend of 5 or more entries spans the
    axes.
    """
    fig = ax.get_figure()
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    else:
        labels = [h.get_label() for h in handles]
    n = len(labels)
    if n == 0:
        return
    renderer = fig.canvas.get_renderer()
    avail = (fig.get_figwidth() - margin_in) * fig.dpi
    common = {"borderaxespad": 0.0, "handlelength": 2.0, "columnspacing": 1.0}
    ncol = n
    while True:
        # Matplotlib fills columns first; reorder so that the entries read row by row.
        nrows = -(-n // ncol)
        order = [r * ncol + c for c in range(ncol) for r in range(nrows) if r * ncol + c < n]
        leg = ax.legend([handles[i] for i in order], [labels[i] for i in order],
                        loc="lower center", bbox_to_anchor=(0.5, 1.02), ncol=ncol, **common)
        if ncol == 1 or leg.get_window_extent(renderer).width <= avail:
            break
        ncol -= 1
    if ncol == n >= 5:
        ax.legend(handles, labels, loc="lower left", bbox_to_anchor=(0.0, 1.02, 1.0, 0.1),
                  mode="expand", ncol=n, **common)


def plot_joint_tracking(result: Any, path: str | Path, joint: int = 4, *,
                        overwrite: bool = False, dpi: int = DEFAULT_DPI) -> Path:
    """One joint's position and reference vs time, with its tracking error below.

    The paper's Figs 11–13 and 15–20 (joint ``q5``, ``joint=4``). Top panel: ``q_j`` in the
    controller's colour and ``q_d,j`` dashed black [deg]. Bottom panel: ``e_j = q_d,j − q_j``
    [deg, or a scaled unit when tiny] with its RMS and largest magnitude in the legend.
    Dotted lines mark the end of the move (and a step disturbance, if any).

    Args:
        result: a :class:`~pumactl.simulate.SimResult`.
        path: output file (``.png``, ``.pdf`` or ``.svg``).
        joint: joint index 0..5 (``q1..q6``).
        overwrite: replace an existing file.
        dpi: resolution [dots per inch].

    Returns:
        The written path.

    Raises:
        ValueError: bad ``joint``, ``result`` or ``path``.
        FileExistsError: ``path`` exists and ``overwrite`` is false.
    """
    j = _joint_index(joint)
    _check_result(result)
    t = np.asarray(result.time_s, dtype=float)
    q = np.degrees(np.asarray(result.q, dtype=float)[:, j])
    q_d = np.degrees(np.asarray(result.q_d, dtype=float)[:, j])
    e = q_d - q
    color = controller_color(result.controller)
    with _figure(path, overwrite, (7.0, 5.2), dpi) as (fig, target):
        ax_q, ax_e = fig.subplots(2, 1, sharex=True, height_ratios=[1.7, 1.0])
        ax_q.plot(t, q, color=color, linewidth=2.4,
                  label=f"{_sym('q', j)} ({controller_label(result.controller)})")
        ax_q.plot(t, q_d, label=f"reference {_sym('q', j, ref=True)}", zorder=3,
                  **REFERENCE_STYLE)
        _mark_events(ax_q, result, label=False)
        ax_q.set_ylabel(f"joint angle {_sym('q', j)} [deg]")
        _legend_above(ax_q)
        factor, unit = _error_unit(float(np.max(np.abs(e))))
        rms = float(np.sqrt(np.mean(e**2)))
        peak = float(np.max(np.abs(e)))
        ax_e.axhline(0.0, color="0.6", linewidth=0.8)
        ax_e.plot(t, e * factor, color=color,
                  label=f"{_sym('e', j)}: RMS {rms:.3g}°, max |{_sym('e', j)}| {peak:.3g}°")
        _mark_events(ax_e, result, label=True)
        ax_e.set_ylabel(f"error {_sym('e', j)} [{unit}]")
        ax_e.set_xlabel("time t [s]")
        ax_e.legend(loc="best")
        ax_e.set_xlim(t[0], t[-1])
        _set_title(fig, f"Joint q{j + 1} tracking — {_heading(result)}")
    return target


def plot_errors(result: Any, path: str | Path, *, overwrite: bool = False,
                dpi: int = DEFAULT_DPI) -> Path:
    """Tracking error of all six joints vs time, one line per joint (paper Figs 21–23).

    Args:
        result: a :class:`~pumactl.simulate.SimResult`.
        path: output file.
        overwrite: replace an existing file.
        dpi: resolution [dots per inch].

    Returns:
        The written path.

    Raises:
        ValueError: bad ``result`` or ``path``.
        FileExistsError: ``path`` exists and ``overwrite`` is false.
    """
    _check_result(result)
    t = np.asarray(result.time_s, dtype=float)
    e = np.degrees(np.asarray(result.q_d, dtype=float) - np.asarray(result.q, dtype=float))
    factor, unit = _error_unit(float(np.max(np.abs(e))))
    with _figure(path, overwrite, (7.0, 4.6), dpi) as (fig, target):
        ax = fig.subplots()
        ax.axhline(0.0, color="0.6", linewidth=0.8)
        for j in range(N_JOINTS):
            ax.plot(t, e[:, j] * factor, color=JOINT_COLORS[j], label=_sym("e", j))
        joints = ax.get_legend_handles_labels()[0]
        events = _mark_events(ax, result, label=True)
        if events:
            ax.add_artist(ax.legend(handles=events, loc="best"))
        _legend_above(ax, handles=joints)
        ax.set_xlim(t[0], t[-1])
        ax.set_xlabel("time t [s]")
        ax.set_ylabel(f"tracking error {_sym('e')} = {_sym('q', ref=True)} − {_sym('q')} "
                      f"[{unit}]")
        _set_title(fig, f"Tracking errors of all joints — {_heading(result)}")
    return target


def plot_signals(result: Any, path: str | Path, *, overwrite: bool = False,
                 dpi: int = DEFAULT_DPI) -> Path:
    """A torque law's internal signals (``result.signals``: a parameter estimate, a sliding
    variable...) vs time, one panel per signal, one line per component.

    Raises:
        ValueError: bad ``result`` (or one without signals) or ``path``.
        FileExistsError: ``path`` exists and ``overwrite`` is false.
    """
    _check_result(result)
    signals = dict(getattr(result, "signals", {}) or {})
    if not signals:
        raise ValueError("result has no signals: its law's signals() reported none")
    t = np.asarray(result.time_s, dtype=float)
    with _figure(path, overwrite, (7.0, 1.0 + 1.8 * len(signals)), dpi) as (fig, target):
        axes = np.atleast_1d(fig.subplots(len(signals), 1, sharex=True))
        for ax, (name, log) in zip(axes, signals.items(), strict=True):
            log = np.asarray(log, dtype=float).reshape(len(t), -1)
            for i in range(log.shape[1]):
                ax.plot(t, log[:, i], linewidth=1.0,
                        label=name if log.shape[1] == 1 else f"{name}[{i}]")
            ax.set_ylabel(name)
            if log.shape[1] <= 8:
                ax.legend(loc="best", fontsize="small")
        axes[-1].set_xlim(t[0], t[-1])
        axes[-1].set_xlabel("time t [s]")
        _set_title(fig, f"Signals of the law — {_heading(result)}")
    return target


def plot_tracking_and_error_overview(result: Any, path: str | Path, *,
                                     overwrite: bool = False, dpi: int = DEFAULT_DPI) -> Path:
    """A compact summary of a run: all joints' ``q`` vs ``q_d`` (top) and all errors (bottom).

    The figure ``pumactl simulate --out`` writes. Joint colours are shared by both panels
    (one legend above); the references are dashed black; the end of the move (and a step
    disturbance, and a held payload's grasp and release) are marked and named in the error
    panel.

    Args:
        result: a :class:`~pumactl.simulate.SimResult`.
        path: output file.
        overwrite: replace an existing file.
        dpi: resolution [dots per inch].

    Returns:
        The written path.

    Raises:
        ValueError: bad ``result`` or ``path``.
        FileExistsError: ``path`` exists and ``overwrite`` is false.
    """
    _check_result(result)
    t = np.asarray(result.time_s, dtype=float)
    q = np.degrees(np.asarray(result.q, dtype=float))
    q_d = np.degrees(np.asarray(result.q_d, dtype=float))
    e = q_d - q
    factor, unit = _error_unit(float(np.max(np.abs(e))))
    with _figure(path, overwrite, (7.5, 6.4), dpi) as (fig, target):
        ax_q, ax_e = fig.subplots(2, 1, sharex=True)
        for j in range(N_JOINTS):
            ax_q.plot(t, q[:, j], color=JOINT_COLORS[j], linewidth=2.4, label=_sym("q", j))
        for j in range(N_JOINTS):
            ax_q.plot(t, q_d[:, j], zorder=3,
                      label=f"reference {_sym('q', ref=True)}" if j == 0 else None,
                      **REFERENCE_STYLE)
        _mark_events(ax_q, result, label=False)
        ax_q.set_ylabel(f"joint angle {_sym('q')} [deg]")
        ax_e.axhline(0.0, color="0.6", linewidth=0.8)
        for j in range(N_JOINTS):
            ax_e.plot(t, e[:, j] * factor, color=JOINT_COLORS[j])
        _mark_events(ax_e, result, label=True)
        if ax_e.get_legend_handles_labels()[1]:
            ax_e.legend(loc="best")
        ax_e.set_ylabel(f"error {_sym('e')} = {_sym('q', ref=True)} − {_sym('q')} [{unit}]")
        ax_e.set_xlabel("time t [s]")
        ax_e.set_xlim(t[0], t[-1])
        _legend_above(ax_q)
        _set_title(fig, f"Tracking and error, all joints — {_heading(result)}")
    return target


def plot_tool_path(result: Any, path: str | Path, *, tool_m: ArrayLike | None = None,
                   overwrite: bool = False, dpi: int = DEFAULT_DPI) -> Path:
    """The tool's path and its error: the reference and the arm's tool point in 3-D (left),
    their projection on the plane the path spans most (top right) and the position [mm] and
    orientation [deg] errors at the tool along time (bottom right).

    The figure ``pumactl simulate --out`` writes as ``tool_path.png`` (every run: the flange
    moves in tool space whatever the reference). A run that held its payload for part of the
    run (pick-and-place) has the grasp and the release marked: lines in the error panel,
    points on the reference path.

    Args:
        result: a :class:`~pumactl.simulate.SimResult`.
        path: output file.
        tool_m: the tool point in the flange frame [m]; default the run's
            (``result.tool_m``: a ``--tool``, or the Cartesian reference's).
        overwrite: replace an existing file.
        dpi: resolution [dots per inch].

    Returns:
        The written path.

    Raises:
        ValueError: bad ``result`` or ``path``.
        FileExistsError: ``path`` exists and ``overwrite`` is false.
    """
    from pumactl.kinematics import fkine, tool_errors

    _check_result(result)
    tool = getattr(result, "tool_m", None) if tool_m is None else tool_m
    t = np.asarray(result.time_s, dtype=float)
    tip = fkine(result.q, tool)[:, :3, 3] * 1e3
    ref = fkine(result.q_d, tool)[:, :3, 3] * 1e3
    pos_mm, ori_deg = tool_errors(result.q, result.q_d, tool)
    spread = np.ptp(ref, axis=0)
    drop = int(np.argmin(spread))  # project along the axis the path spans least
    a, b = (i for i in range(3) if i != drop)
    names = "xyz"
    with _figure(path, overwrite, (10.0, 5.6), dpi) as (fig, target):
        grid = fig.add_gridspec(2, 2, width_ratios=(1.1, 1.0))
        ax3 = fig.add_subplot(grid[:, 0], projection="3d")
        ax3.plot(*ref.T, **REFERENCE_STYLE, label="reference")
        ax3.plot(*tip.T, color=JOINT_COLORS[0], linewidth=1.6, label="tool")
        ax3.scatter(*ref[0], color="0.2", s=18, label="start")
        held = _held_s(result)
        marks = [] if held is None else [
            (name, int(np.argmin(np.abs(t - ts))), m)
            for name, ts, m in (("grasp", held[0], "o"), ("release", held[1], "s"))]
        for name, k, m in marks:
            ax3.scatter(*ref[k], color=GRASP_STYLE["color"], marker=m, s=30,
                        label=f"{name} (t = {t[k]:.3g} s)")
        both = np.vstack([ref, tip])
        mid = (both.max(axis=0) + both.min(axis=0)) / 2
        half = max(float(np.max(np.ptp(both, axis=0))) / 2, 1.0)
        ax3.set_xlim(mid[0] - half, mid[0] + half)  # equal scales: the true shape
        ax3.set_ylim(mid[1] - half, mid[1] + half)
        ax3.set_zlim(mid[2] - half, mid[2] + half)
        ax3.set_box_aspect((1.0, 1.0, 1.0))
        ax3.set_xlabel("x [mm]")
        ax3.set_ylabel("y [mm]")
        ax3.set_zlabel("z [mm]")
        ax3.legend(loc="upper left")
        ax_p = fig.add_subplot(grid[0, 1])
        ax_p.plot(ref[:, a], ref[:, b], **REFERENCE_STYLE)
        ax_p.plot(tip[:, a], tip[:, b], color=JOINT_COLORS[0], linewidth=1.6)
        for _, k, m in marks:
            ax_p.scatter(ref[k, a], ref[k, b], color=GRASP_STYLE["color"], marker=m, s=30,
                         zorder=4)
        ax_p.set_xlabel(f"{names[a]} [mm]")
        ax_p.set_ylabel(f"{names[b]} [mm]")
        ax_p.set_aspect("equal", adjustable="datalim")
        ax_p.set_title(f"projection on the {names[a]}{names[b]} plane")
        ax_e = fig.add_subplot(grid[1, 1])
        ax_e.plot(t, pos_mm, color=JOINT_COLORS[0],
                  label=f"position (RMS {np.sqrt(np.mean(pos_mm**2)):.3g} mm)")
        ax_e.set_ylabel("position error [mm]")
        ax_e.set_xlabel("time t [s]")
        ax_e.set_xlim(t[0], t[-1])
        ax_o = ax_e.twinx()
        ax_o.plot(t, ori_deg, color=JOINT_COLORS[3],
                  label=f"orientation (RMS {np.sqrt(np.mean(ori_deg**2)):.3g}°)")
        ax_o.set_ylabel("orientation error [deg]")
        if held is not None:
            _mark_events(ax_e, result, label=True)
        lines = ax_e.get_legend_handles_labels()
        more = ax_o.get_legend_handles_labels()
        ax_e.legend(lines[0] + more[0], lines[1] + more[1], loc="best")
        where = "flange" if tool is None or not np.any(tool) else (
            "tool point " + ",".join(f"{x * 1e3:g}" for x in np.asarray(tool)) + " mm")
        _set_title(fig, f"Path and error at the {where} — {_heading(result)}")
    return target


def plot_comparison(results: Sequence[Any], path: str | Path, joint: int = 4, *,
                    error_scale: str = "linear", overwrite: bool = False,
                    dpi: int = DEFAULT_DPI) -> Path:
    """Several runs on one figure: ``q_j`` tracking (top) and error ``e_j`` (bottom).

    Typically the three controllers in one scenario; each run is drawn in its controller's
    colour (a repeated controller gets another line style; with several scenarios the
    scenario is in the label). The error legend gives each run's RMS error.

    Args:
        results: one or more :class:`~pumactl.simulate.SimResult`.
        path: output file.
        joint: joint index 0..5 (``q1..q6``).
        error_scale: ``"linear"`` (signed ``e_j``) or ``"log"`` (``|e_j|`` on a log axis,
            for errors that differ by orders of magnitude).
        overwrite: replace an existing file.
        dpi: resolution [dots per inch].

    Returns:
        The written path.

    Raises:
        ValueError: empty ``results``, a bad result, bad ``joint`` or ``error_scale``.
        FileExistsError: ``path`` exists and ``overwrite`` is false.
    """
    j = _joint_index(joint)
    if isinstance(results, (str, bytes)) or not hasattr(results, "__iter__"):
        raise ValueError(f"results must be a list of SimResult, got {type(results).__name__}")
    results = list(results)
    if len(results) == 0:
        raise ValueError("results must contain at least one SimResult, got an empty list")
    for i, r in enumerate(results):
        _check_result(r, f"results[{i}]")
    if error_scale not in ("linear", "log"):
        raise ValueError(f"error_scale must be 'linear' or 'log', got {error_scale!r}")
    scenarios = list(dict.fromkeys(_scenario_name(r) for r in results))
    controllers = list(dict.fromkeys(str(r.controller) for r in results))
    mixed = len(scenarios) > 1
    errors = [np.degrees(np.asarray(r.q_d, float)[:, j] - np.asarray(r.q, float)[:, j])
              for r in results]
    peak = max(float(np.max(np.abs(e))) for e in errors)
    factor, unit = (1.0, "deg") if error_scale == "log" else _error_unit(peak)
    styles = ["-", (0, (1.2, 1.2)), "-.", (0, (3, 1, 1, 1, 1, 1))]
    seen: dict[str, int] = {}
    with _figure(path, overwrite, (7.0, 5.8), dpi) as (fig, target):
        ax_q, ax_e = fig.subplots(2, 1, sharex=True, height_ratios=[1.5, 1.0])
        refs: list[tuple[NDArray, NDArray]] = []
        for r, e in zip(results, errors, strict=True):
            c = str(r.controller)
            k = seen.get(c, 0)
            seen[c] = k + 1
            label = controller_label(c) + (f" ({_scenario_name(r)})" if mixed else "")
            t = np.asarray(r.time_s, dtype=float)
            style = {"color": controller_color(c), "linestyle": styles[k % len(styles)]}
            ax_q.plot(t, np.degrees(np.asarray(r.q, float)[:, j]), label=label,
                      linewidth=2.4, **style)
            rms = float(np.sqrt(np.mean(e**2)))
            shown = np.maximum(np.abs(e), 1e-12) if error_scale == "log" else e * factor
            ax_e.plot(t, shown, label=f"{label}: RMS {rms:.3g}°", **style)
            ref = (t, np.degrees(np.asarray(r.q_d, float)[:, j]))
            if not any(len(a) == len(ref[0]) and np.allclose(a, ref[0])
                       and np.allclose(b, ref[1]) for a, b in refs):
                refs.append(ref)
        for i, (t, qd) in enumerate(refs):
            ax_q.plot(t, qd, zorder=3,
                      label=f"reference {_sym('q', j, ref=True)}" if i == 0 else None,
                      **REFERENCE_STYLE)
        _mark_events(ax_q, results[0], label=False)
        _mark_events(ax_e, results[0], label=True)
        ax_q.set_ylabel(f"joint angle {_sym('q', j)} [deg]")
        _legend_above(ax_q)
        if error_scale == "log":
            ax_e.set_yscale("log")
            floor = []
            for r, e in zip(results, errors, strict=True):
                moving = np.abs(e)[np.asarray(r.time_s, float) > 0]
                moving = moving[moving > 0]
                if moving.size:
                    floor.append(float(np.percentile(moving, 2)))
            bottom = max(min(floor) if floor else peak * 1e-6, peak * 1e-6)
            ax_e.set_ylim(bottom / 2, peak * 3 if peak > 0 else 1.0)
            ax_e.set_ylabel(f"|error {_sym('e', j)}| [deg]")
        else:
            ax_e.axhline(0.0, color="0.6", linewidth=0.8)
            ax_e.set_ylabel(f"error {_sym('e', j)} [{unit}]")
        ax_e.set_xlabel("time t [s]")
        ax_e.legend(loc="best")
        t_all = np.concatenate([np.asarray(r.time_s, float) for r in results])
        ax_e.set_xlim(float(t_all.min()), float(t_all.max()))
        who = ", ".join(controller_label(c) for c in controllers)
        where = f"scenario “{scenarios[0]}”" if not mixed else \
            "scenarios " + ", ".join(f"“{s}”" for s in scenarios)
        _set_title(fig, f"Joint q{j + 1}: {who} — {where}")
    return target


# --------------------------------------------------------------------------- fuzzy

def plot_membership_functions(universe: ArrayLike, mfs: Mapping[str, ArrayLike],
                              path: str | Path, title: str, xlabel: str, *,
                              scale: float | None = None, unit: str | None = None,
                              top_label: str | None = None, overwrite: bool = False,
                              dpi: int = DEFAULT_DPI) -> Path:
    """Membership functions of one fuzzy variable (paper Figs 7, 8 and 10).

    Args:
        universe: (m,) strictly increasing values of the variable's universe of discourse.
        mfs: label → (m,) membership degrees in [0, 1]; labels NB..PB are drawn in that
            order with diverging colours (blue negative, grey ZE, red positive), others after.
            Each curve is labelled at its peak (direct labels instead of a legend box).
        path: output file.
        title: the figure's title (say which variable, e.g. "Input e(t)").
        xlabel: label of the universe axis, with its unit.
        scale: physical value per universe unit; if given, a top axis shows
            ``universe · scale`` (e.g. degrees for a normalised error).
        unit: unit of the top axis (e.g. ``"deg"``); needs ``scale``.
        top_label: label of the top axis; default ``"physical value [unit]"``.
        overwrite: replace an existing file.
        dpi: resolution [dots per inch].

    Returns:
        The written path.

    Raises:
        ValueError: bad ``universe``, ``mfs`` (empty, wrong shape, outside [0, 1]) or
            ``scale``.
        FileExistsError: ``path`` exists and ``overwrite`` is false.
    """
    x = _finite_1d("universe", universe, increasing=True)
    if not isinstance(mfs, Mapping) or len(mfs) == 0:
        raise ValueError("mfs must be a non-empty mapping label -> membership array")
    curves: dict[str, NDArray[np.float64]] = {}
    for label, values in mfs.items():
        try:
            mu = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"mfs[{label!r}] must be an array of numbers") from None
        if mu.shape != x.shape:
            raise ValueError(f"mfs[{label!r}] must have the shape of universe {x.shape}, "
                             f"got {mu.shape}")
        if not np.all(np.isfinite(mu)) or mu.min() < -1e-9 or mu.max() > 1 + 1e-9:
            raise ValueError(f"mfs[{label!r}] must be membership degrees in [0, 1]")
        curves[str(label)] = mu
    if scale is not None:
        scale = float(scale)
        if not math.isfinite(scale) or scale == 0:
            raise ValueError(f"scale must be finite and non-zero, got {scale}")
    elif unit is not None or top_label is not None:
        raise ValueError("unit and top_label need scale (physical value per universe unit)")
    order = [k for k in FUZZY_LABELS if k in curves] + \
        [k for k in curves if k not in FUZZY_LABELS]
    with _figure(path, overwrite, (7.0, 4.0), dpi) as (fig, target):
        ax = fig.subplots()
        for i, label in enumerate(order):
            if label in FUZZY_LABELS:
                color = _FUZZY_LINE_COLORS[FUZZY_LABELS.index(label)]
            else:
                color = _EXTRA_COLORS[i % len(_EXTRA_COLORS)]
            mu = curves[label]
            # Leave out the zero stretches away from the support, so that the curves do not
            # paint over each other along μ = 0.
            off = mu <= 0
            off[1:-1] &= off[:-2] & off[2:]
            ax.plot(x, np.where(off, np.nan, mu), color=color, linewidth=2.0, label=label)
            k = int(np.argmax(mu))
            peak = x[mu >= mu[k] - 1e-9]
            xc = float(0.5 * (peak[0] + peak[-1]))
            ax.annotate(label, (xc, float(mu[k])), xytext=(0, 4), textcoords="offset points",
                        ha="center", va="bottom", color=color, fontsize=10,
                        fontweight="bold")
        ax.set_xlim(x[0], x[-1])
        ax.set_ylim(0.0, 1.15)
        ax.set_yticks([0, 0.25, 0.5, 0.75, 1.0])
        ax.set_xlabel(xlabel)
        ax.set_ylabel("degree of membership μ")
        if scale is not None:
            s = scale
            top = ax.secondary_xaxis("top", functions=(lambda v: v * s, lambda v: v / s))
            top.set_xlabel(top_label or f"physical value [{unit or 'physical unit'}]")
            ax.spines["top"].set_visible(True)
        _set_title(fig, title)
    return target


def _luminance(color: Any) -> float:
    """Relative luminance (0 black .. 1 white) of a matplotlib colour."""
    r, g, b = mcolors.to_rgb(color)
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def _check_rule_table(table: Any) -> list[list[str]]:
    rows = list(table) if isinstance(table, Sequence) and not isinstance(table, str) else None
    if rows is None or len(rows) != 7:
        raise ValueError("table must have 7 rows (error NB..PB), got "
                         f"{len(rows) if rows is not None else repr(table)}")
    out: list[list[str]] = []
    for i, row in enumerate(rows):
        if isinstance(row, str) or not isinstance(row, Sequence) or len(row) != 7:
            raise ValueError(f"table row {i} ({FUZZY_LABELS[i]}) must have 7 labels "
                             "(change of error NB..PB)")
        cells: list[str] = []
        for k, cell in enumerate(row):
            text = "" if cell is None else str(cell).strip()
            if text and text not in FUZZY_LABELS:
                raise ValueError(
                    f"table[{i}][{k}] = {cell!r} is not one of {', '.join(FUZZY_LABELS)} "
                    "(or None / '' for an empty cell)"
                )
            cells.append(text)
        out.append(cells)
    return out


def rule_table_markdown(table: Sequence[Sequence[str | None]]) -> str:
    """The 7×7 rule base as a Markdown table (rows: error e, columns: change of error Δe).

    Args:
        table: 7 rows (error NB..PB) of 7 output labels (Δe NB..PB); ``None`` or ``""`` is
            an empty cell (drawn as ``—``).

    Returns:
        A header line, the separator and 7 rows, ending in a newline.

    Raises:
        ValueError: not 7×7, or a label outside NB..PB.
    """
    cells = _check_rule_table(table)
    lines = ["| e \\ Δe | " + " | ".join(FUZZY_LABELS) + " |",
             "|---|" + "|".join(":-:" for _ in FUZZY_LABELS) + "|"]
    for label, row in zip(FUZZY_LABELS, cells, strict=True):
        lines.append(f"| **{label}** | " + " | ".join(c or "—" for c in row) + " |")
    return "\n".join(lines) + "\n"


def plot_rule_table(table: Sequence[Sequence[str | None]], path: str | Path, *,
                    title: str = "FLC rule base (paper Table 1)", overwrite: bool = False,
                    dpi: int = DEFAULT_DPI) -> Path:
    """The 7×7 rule base as a coloured grid with the output label in each cell.

    Rows are the error label (NB at the top), columns the change-of-error label; cells are
    coloured by the output label with the membership-function colours (blue negative, grey
    ZE, red positive); empty cells are light grey with ``—``.

    Args:
        table: 7 rows (error NB..PB) of 7 output labels (Δe NB..PB), ``None``/``""`` empty.
        path: output file.
        title: the figure's title.
        overwrite: replace an existing file.
        dpi: resolution [dots per inch].

    Returns:
        The written path.

    Raises:
        ValueError: not 7×7, or a label outside NB..PB.
        FileExistsError: ``path`` exists and ``overwrite`` is false.
    """
    cells = _check_rule_table(table)
    index = np.array([[FUZZY_LABELS.index(c) if c else 7 for c in row] for row in cells])
    cell_colors = list(_FUZZY_COLORS) + ["#F2F2F2"]
    cmap = mcolors.ListedColormap(cell_colors)
    dark = {i for i, c in enumerate(cell_colors) if _luminance(c) < 0.45}
    with _figure(path, overwrite, (5.6, 5.4), dpi) as (fig, target):
        ax = fig.subplots()
        ax.imshow(index, cmap=cmap, vmin=-0.5, vmax=7.5, aspect="equal")
        for i, row in enumerate(cells):
            for k, c in enumerate(row):
                ax.text(k, i, c or "—", ha="center", va="center", fontsize=12,
                        fontweight="bold" if c else "normal",
                        color="white" if index[i, k] in dark else ("0.5" if not c else "black"))
        ax.set_xticks(range(7), FUZZY_LABELS)
        ax.set_yticks(range(7), FUZZY_LABELS)
        ax.xaxis.tick_top()
        ax.xaxis.set_label_position("top")
        ax.set_xlabel("change of error Δe")
        ax.set_ylabel("error e")
        ax.tick_params(length=0)
        ax.grid(False)
        ax.set_xticks(np.arange(-0.5, 7, 1), minor=True)
        ax.set_yticks(np.arange(-0.5, 7, 1), minor=True)
        ax.grid(which="minor", color="white", linewidth=2.0)
        ax.tick_params(which="minor", length=0)
        for side in ("top", "right", "bottom", "left"):
            ax.spines[side].set_visible(False)
        _set_title(fig, title)
    return target


def plot_control_surface(e_grid: ArrayLike, de_grid: ArrayLike, u_grid: ArrayLike,
                         path: str | Path, title: str, *,
                         units: tuple[str, str, str] = ("rad", "rad/s", "rad/s²"),
                         labels: tuple[str, str, str] = ("error e", "change of error Δe",
                                                         "output u"),
                         overwrite: bool = False, dpi: int = DEFAULT_DPI) -> Path:
    """The fuzzy controller's control surface ``u(e, Δe)``: a 3-D surface and a heat map.

    Args:
        e_grid: (m,) strictly increasing error values.
        de_grid: (k,) strictly increasing change-of-error values.
        u_grid: (m, k) output, ``u_grid[i, j] = u(e_grid[i], de_grid[j])`` (rows follow the
            error, like the rule table).
        path: output file.
        title: the figure's title (name the controller and what is plotted).
        units: units of e, Δe and u for the axis labels (e.g. ``("deg", "deg/s",
            "rad/s²")``, or ``("", "", "")`` for normalised universes).
        labels: names of e, Δe and u.
        overwrite: replace an existing file.
        dpi: resolution [dots per inch].

    Returns:
        The written path.

    Raises:
        ValueError: bad grids, or ``u_grid`` not of shape ``(len(e_grid), len(de_grid))``.
        FileExistsError: ``path`` exists and ``overwrite`` is false.
    """
    e = _finite_1d("e_grid", e_grid, increasing=True)
    de = _finite_1d("de_grid", de_grid, increasing=True)
    try:
        u = np.asarray(u_grid, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("u_grid must be a 2-D array of numbers") from None
    if u.shape != (e.size, de.size):
        raise ValueError(f"u_grid must have shape (len(e_grid), len(de_grid)) = "
                         f"({e.size}, {de.size}), got {u.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError("u_grid must be finite")
    if len(units) != 3 or len(labels) != 3:
        raise ValueError("units and labels must each have 3 entries (e, Δe, u)")

    def axis_label(k: int) -> str:
        return f"{labels[k]} [{units[k]}]" if units[k] else labels[k]

    lim = float(np.max(np.abs(u))) or 1.0
    norm = mcolors.Normalize(-lim, lim) if u.min() < 0 < u.max() else \
        mcolors.Normalize(float(u.min()), float(u.max()) if u.max() > u.min() else u.min() + 1)
    cmap = mpl.colormaps["RdBu_r"] if u.min() < 0 < u.max() else mpl.colormaps["viridis"]
    from matplotlib.ticker import MaxNLocator

    with _figure(path, overwrite, (11.0, 5.0), dpi) as (fig, target):
        grid = fig.add_gridspec(1, 2, width_ratios=[1.15, 1.0])
        ax3 = fig.add_subplot(grid[0, 0], projection="3d")
        ax2 = fig.add_subplot(grid[0, 1])
        E, DE = np.meshgrid(e, de, indexing="ij")
        ax3.plot_surface(E, DE, u, cmap=cmap, norm=norm, rcount=min(e.size, 80),
                         ccount=min(de.size, 80), linewidth=0.0, antialiased=True, shade=False)
        for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
            axis.set_major_locator(MaxNLocator(5))
        ax3.zaxis.set_rotate_label(False)
        ax3.set_xlabel(axis_label(0), labelpad=6)
        ax3.set_ylabel(axis_label(1), labelpad=6)
        ax3.set_zlabel(axis_label(2), labelpad=8, rotation=90)
        ax3.tick_params(pad=1)
        ax3.view_init(elev=28, azim=-125)
        ax3.set_box_aspect(None, zoom=0.88)
        ax3.set_title("surface", loc="left")
        shading = "nearest" if max(e.size, de.size) <= 25 else "gouraud"
        mesh = ax2.pcolormesh(e, de, u.T, cmap=cmap, norm=norm, shading=shading,
                              rasterized=True)
        if u.max() > u.min():
            levels = MaxNLocator(10).tick_values(float(u.min()), float(u.max()))
            levels = levels[(levels > u.min()) & (levels < u.max())]
            if levels.size:
                cs = ax2.contour(e, de, u.T, levels=levels, colors="black", linewidths=0.7,
                                 alpha=0.7)
                ax2.clabel(cs, fontsize=10, fmt="%g")
        ax2.axhline(0, color="0.3", linewidth=0.6)
        ax2.axvline(0, color="0.3", linewidth=0.6)
        ax2.grid(False)
        ax2.set_xlabel(axis_label(0))
        ax2.set_ylabel(axis_label(1))
        ax2.set_title("heat map with contours", loc="left")
        fig.colorbar(mesh, ax=ax2, label=axis_label(2))
        _set_title(fig, title)
    return target


def plot_surface_slices(s: ArrayLike, slices: Mapping[str, tuple[ArrayLike, ArrayLike]],
                        path: str | Path, title: str, *, overwrite: bool = False,
                        dpi: int = DEFAULT_DPI) -> Path:
    """Slices of a control surface against the linear law with the same slopes at 0.

    Args:
        s: (m,) strictly increasing distance along each slice (normalised units).
        slices: ``{slice name: (fuzzy values (m,), linear values (m,))}``, one panel each
            (e.g. along e with Δe = 0, along Δe with e = 0, along the diagonal e = Δe).
        path: output file.
        title: the figure's title.
        overwrite: replace an existing file.
        dpi: resolution [dots per inch].

    Returns:
        The written path.

    Raises:
        ValueError: bad ``s`` or a slice whose arrays do not match ``s``.
    """
    x = _finite_1d("s", s, increasing=True)
    if not isinstance(slices, Mapping) or not slices:
        raise ValueError("slices must be a non-empty mapping of name to (fuzzy, linear)")
    data = {}
    for name, pair in slices.items():
        try:
            f, lin = (np.asarray(v, dtype=np.float64) for v in pair)
        except (TypeError, ValueError):
            raise ValueError(f"slice {name!r} must be a pair of arrays") from None
        if f.shape != x.shape or lin.shape != x.shape or not (
                np.all(np.isfinite(f)) and np.all(np.isfinite(lin))):
            raise ValueError(f"slice {name!r}: both arrays must be finite and of shape "
                             f"{x.shape}")
        data[str(name)] = (f, lin)
    n = len(data)
    with _figure(path, overwrite, (4.2 * n, 4.4), dpi) as (fig, target):
        axes = fig.subplots(1, n, sharey=True, squeeze=False)[0]
        for ax, (name, (f, lin)) in zip(axes, data.items(), strict=True):
            ax.plot(x, lin, color="0.35", linestyle="--", linewidth=2.0,
                    label="linear (PD) with the same slopes at 0")
            ax.plot(x, f, color=controller_color("flc"), linewidth=2.4, label="FLC surface")
            ax.set_title(name, loc="left")
            ax.set_xlabel("s (normalised: e / S_e, Δe / S_Δe)")
            ax.set_xlim(float(x[0]), float(x[-1]))
        axes[0].set_ylabel("output u / S_u (normalised)")
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=2)
        _set_title(fig, title)
    return target


def plot_convergence(trials: Sequence[int], objective: Sequence[float],
                     feasible: Sequence[bool], path: str | Path, *, title: str,
                     overwrite: bool = False, dpi: int = DEFAULT_DPI) -> Path:
    """A tuner's convergence: each trial's objective and the best feasible one so far.

    Args:
        trials: trial indices (0 = the default parameters).
        objective: each trial's objective [rad] (infeasible ones are drawn as crosses at the
            top of the axis).
        feasible: whether each trial met the constraints.
        path: output file.
        title: the figure's title.

    Returns:
        The written path.

    Raises:
        ValueError: sequences of different lengths or empty.
    """
    t = np.asarray(trials, dtype=np.float64)
    f = np.asarray(objective, dtype=np.float64)
    ok = np.asarray(feasible, dtype=bool)
    if not (t.shape == f.shape == ok.shape) or t.ndim != 1 or t.size == 0:
        raise ValueError("trials, objective and feasible must be non-empty and of one length")
    order = np.argsort(t, kind="stable")
    t, f, ok = t[order], f[order], ok[order]
    best = np.minimum.accumulate(np.where(ok, f, np.inf))
    with _figure(path, overwrite, (8.0, 4.6), dpi) as (fig, target):
        ax = fig.subplots()
        if np.any(ok):
            ax.scatter(t[ok], np.degrees(f[ok]), s=14, color="0.55", label="trial (feasible)")
            finite = np.isfinite(best)
            ax.step(t[finite], np.degrees(best[finite]), where="post", linewidth=2.4,
                    color=controller_color("pid"), label="best so far")
            ax.set_yscale("log")
            top = float(np.degrees(np.max(f[ok])))
        else:
            top = 1.0
        if np.any(~ok):
            ax.scatter(t[~ok], np.full(int(np.sum(~ok)), top), marker="x", s=22,
                       color="#B2182B", label="infeasible (drawn at the top)")
        ax.scatter(t[:1], np.degrees(f[:1]) if ok[0] else [top], s=60, facecolors="none",
                   edgecolors="black", linewidths=1.5, label="trial 0: the defaults", zorder=5)
        ax.set_xlabel("trial")
        ax.set_ylabel("objective: mean RMS error [deg]")
        # Beside the axes (hides no trial), below the title: a figure legend "outside right
        # upper" would share the top margin with the title and be drawn over a long one.
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=9)
        _set_title(fig, title, fontsize=11)
    return target


def plot_pareto(points: Mapping[str, tuple[ArrayLike, ArrayLike]], path: str | Path, *,
                title: str, bounds: Sequence[float] = (), overwrite: bool = False,
                dpi: int = DEFAULT_DPI,
                xlabel: str = "torque chatter, worst training run [N·m]",
                bound_label: str = "chatter bound {:g} N·m") -> Path:
    """RMS error against torque chatter per controller, with each one's Pareto front.

    Args:
        points: ``{controller: (chatter (n,), error [rad] (n,))}`` (feasible trials), the
            chatter in the unit of ``xlabel``.
        path: output file.
        title: the figure's title.
        bounds: chatter bounds to mark (same unit).
        xlabel: the x axis's label; bound_label: each bound's label (``{}``: its value).

    Returns:
        The written path.
    """
    with _figure(path, overwrite, (8.0, 5.2), dpi) as (fig, target):
        ax = fig.subplots()
        for name, (x, y) in points.items():
            x = np.asarray(x, dtype=np.float64)
            y = np.degrees(np.asarray(y, dtype=np.float64))
            keep = np.isfinite(x) & np.isfinite(y)
            x, y = x[keep], y[keep]
            if not x.size:
                continue
            colour = controller_color(name)
            ax.scatter(x, y, s=10, alpha=0.35, color=colour)
            order = np.argsort(x)
            front_x, front_y, best = [], [], np.inf
            for i in order:
                if y[i] < best:
                    best = y[i]
                    front_x.append(x[i])
                    front_y.append(y[i])
            ax.step(front_x, front_y, where="post", color=colour, linewidth=2.2,
                    label=controller_label(name))
        for i, b in enumerate(bounds):  # named in the legend, not written over the points
            ax.axvline(b, color="0.3", linestyle=(":", "--", "-.")[i % 3], linewidth=1.2,
                       label=bound_label.format(b))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("objective: mean RMS error [deg]")
        if any(not lab.startswith("chatter bound") for lab in ax.get_legend_handles_labels()[1]):
            ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
                      fontsize=9)  # beside the axes, below the title (see plot_convergence)
        else:
            ax.text(0.5, 0.5, "no trial within the saturation bound", ha="center",
                    transform=ax.transAxes)
        _set_title(fig, title, fontsize=11)
    return target


def plot_metric_distribution(tuned: Mapping[str, ArrayLike], default: Mapping[str, ArrayLike],
                             path: str | Path, *, title: str, overwrite: bool = False,
                             dpi: int = DEFAULT_DPI) -> Path:
    """Per controller, the distribution of a per-scenario RMS error [rad → deg]: box plots of
    the tuned and the default parameters side by side (log scale; diverged runs left out and
    counted in the label).

    Returns:
        The written path.
    """
    names = list(tuned)
    with _figure(path, overwrite, (max(6.0, 2.0 * len(names) + 2.0), 4.8), dpi) as (fig,
                                                                                     target):
        ax = fig.subplots()
        pos, data, colours, ticks, tick_labels = [], [], [], [], []
        for i, name in enumerate(names):
            for j, (kind, src) in enumerate((("default", default), ("tuned", tuned))):
                v = np.degrees(np.asarray(src[name], dtype=np.float64))
                ok = v[np.isfinite(v)]
                pos.append(3 * i + j)
                data.append(ok if ok.size else np.array([np.nan]))
                colours.append((controller_color(name), 0.35 if kind == "default" else 0.9))
            ticks.append(3 * i + 0.5)
            tick_labels.append(controller_label(name))
        bp = ax.boxplot(data, positions=pos, widths=0.8, patch_artist=True, showfliers=True,
                        whis=(10, 90))
        for patch, (colour, alpha) in zip(bp["boxes"], colours, strict=True):
            patch.set_facecolor(colour)
            patch.set_alpha(alpha)
        for median in bp["medians"]:
            median.set_color("black")
        ax.set_xticks(ticks, tick_labels)
        ax.set_yscale("log")
        ax.set_ylabel("RMS error per test scenario [deg]")
        from matplotlib.patches import Patch

        fig.legend(handles=[Patch(color="0.5", alpha=0.35, label="default parameters"),
                            Patch(color="0.5", alpha=0.9, label="tuned")],
                   loc="outside lower center", ncols=2)
        _set_title(fig, title + " (whiskers: 10th–90th percentile)", fontsize=11)
    return target


# --------------------------------------------------------------------------- summaries

DEFAULT_JOINT_GROUPS: dict[str, tuple[int, ...]] = {
    "arm (j1–j3)": (0, 1, 2), "wrist (j4–j6)": (3, 4, 5),
}
"""Joint groups of :func:`plot_metric_bars` (joint indices)."""


def _metric_unit(metric: str) -> tuple[float, str]:
    """Factor from the metric's stored unit to the plotted one, and the plotted unit."""
    if metric.endswith("_rad_s"):
        return math.degrees(1.0), "deg·s"
    if metric.endswith("_rad"):
        return math.degrees(1.0), "deg"
    if metric.endswith("_nm"):
        return 1.0, "N·m"
    return 1.0, ""


def _metric_title(metric: str) -> str:
    names = {
        "rms_error_rad": "RMS tracking error", "max_abs_error_rad": "largest |error|",
        "iae_rad_s": "integral of |error| (IAE)",
        "steady_state_error_rad": "|steady-state error|", "final_error_rad": "|final error|",
        "rms_torque_nm": "RMS torque", "peak_torque_nm": "peak |torque|",
    }
    return names.get(metric, metric)


def _aggregate(metric: str, values: NDArray[np.float64]) -> float:
    """Combine a metric over a group of joints: RMS for RMS and signed metrics (of the
    magnitudes), max for max/peak metrics, sum for integrals."""
    a = np.abs(values)
    if metric.startswith(("max_", "peak_")):
        return float(np.max(a))
    if metric.startswith("iae"):
        return float(np.sum(a))
    return float(np.sqrt(np.mean(a**2)))


def plot_metric_bars(rows: Sequence[Mapping[str, Any]], path: str | Path,
                     metric: str = "rms_error_rad", *,
                     groups: Mapping[str, Sequence[int]] | None = None,
                     log: bool | None = None, overwrite: bool = False,
                     dpi: int = DEFAULT_DPI) -> Path:
    """Grouped bars of a metric per joint group, one bar per controller, one panel per
    scenario.

    Args:
        rows: dicts ``{"controller": "pd", "scenario": "disturbance", "metrics": {key: [6
            floats]}, ...}`` as :meth:`SimResult.metrics` gives plus the two names
            (``scenario`` may also be the scenario's description dict). One row per
            (controller, scenario).
        path: output file.
        metric: a key of ``metrics`` (see :data:`pumactl.metrics.METRIC_KEYS`); ``*_rad``
            metrics are drawn in degrees, ``*_rad_s`` in deg·s.
        groups: group name → joint indices; default arm (j1–j3) and wrist (j4–j6). A group's
            value is the RMS over its joints (max for ``max_*``/``peak_*``, sum for ``iae``;
            magnitudes for the signed steady-state and final errors).
        log: log value axis; default: when the positive values span more than 2 decades.
        overwrite: replace an existing file.
        dpi: resolution [dots per inch].

    Returns:
        The written path.

    Raises:
        ValueError: empty ``rows``, a malformed or repeated row, unknown ``metric``, bad
            ``groups``.
        FileExistsError: ``path`` exists and ``overwrite`` is false.
    """
    from pumactl.metrics import METRIC_KEYS

    if isinstance(rows, Mapping) or not isinstance(rows, Sequence) or len(rows) == 0:
        raise ValueError("rows must be a non-empty list of metric rows")
    if not isinstance(metric, str) or metric not in METRIC_KEYS:
        raise ValueError(f"unknown metric {metric!r}; valid: {', '.join(METRIC_KEYS)}")
    groups = dict(DEFAULT_JOINT_GROUPS if groups is None else groups)
    if not groups:
        raise ValueError("groups must name at least one joint group")
    for g, idx in groups.items():
        if len(idx) == 0 or any(isinstance(i, bool) or not isinstance(i, (int, np.integer))
                                or not 0 <= i < N_JOINTS for i in idx):
            raise ValueError(f"groups[{g!r}] must be a non-empty list of joint indices 0..5")
    factor, unit = _metric_unit(metric)
    data: dict[tuple[str, str], list[float]] = {}
    for i, row in enumerate(rows):
        try:
            c = str(row["controller"])
            scen = row["scenario"]
            per = row["metrics"][metric]
        except (KeyError, TypeError):
            raise ValueError(f"rows[{i}] must have 'controller', 'scenario' and "
                             f"'metrics'[{metric!r}]") from None
        s = str(scen.get("name", "?")) if isinstance(scen, Mapping) else str(scen)
        vals = np.asarray(per, dtype=np.float64)
        if vals.shape != (N_JOINTS,) or not np.all(np.isfinite(vals)):
            raise ValueError(f"rows[{i}]['metrics'][{metric!r}] must be 6 finite numbers")
        if (c, s) in data:
            raise ValueError(f"rows has two entries for controller {c!r} in scenario {s!r}")
        data[(c, s)] = [_aggregate(metric, vals[list(idx)]) * factor
                        for idx in groups.values()]
    scenarios = list(dict.fromkeys(s for _, s in data))
    seen = list(dict.fromkeys(c for c, _ in data))
    from pumactl.controllers.registry import REGISTRY

    controllers = [c for c in REGISTRY if c in seen] + [c for c in seen if c not in REGISTRY]
    values = np.array([v for v in data.values()]).ravel()
    positive = values[values > 0]
    if log is None:
        log = positive.size > 0 and float(positive.max() / positive.min()) > 100.0
    n_panels = len(scenarios)
    ncols = min(n_panels, 2 if n_panels <= 4 else 3)
    nrows = math.ceil(n_panels / ncols)
    group_names = list(groups)
    n_c = len(controllers)
    bar_w = 0.8 / n_c
    width = 1.0 + ncols * max(3.0, 0.45 * n_c * len(group_names) + 0.6)
    height = 1.4 + 2.9 * nrows
    panel_w = (width - 1.0) / ncols
    labels_w = max(len(_short_number(v)) for v in values) * 0.085 + 0.05
    rotate = panel_w / len(group_names) * bar_w < labels_w
    with _figure(path, overwrite, (width, height), dpi) as (fig, target):
        axes = np.atleast_1d(fig.subplots(nrows, ncols, sharey=True, squeeze=False)).ravel()
        for ax in axes[n_panels:]:
            ax.set_visible(False)
        for p, s in enumerate(scenarios):
            ax = axes[p]
            for k, c in enumerate(controllers):
                if (c, s) not in data:
                    continue
                x = np.arange(len(group_names)) + (k - (n_c - 1) / 2) * bar_w
                v = np.asarray(data[(c, s)])
                shown = np.where(v > 0, v, np.nan) if log else v
                bars = ax.bar(x, shown, width=bar_w * 0.92, color=controller_color(c),
                              label=controller_label(c), edgecolor="white", linewidth=0.5)
                ax.bar_label(bars, labels=[_short_number(x) for x in v], fontsize=10,
                             padding=2, rotation=90 if rotate else 0)
            ax.set_xticks(range(len(group_names)), group_names)
            ax.set_title(f"scenario “{s}”")
            ax.grid(axis="x", visible=False)
            ax.tick_params(axis="x", length=0)
            if p % ncols == 0:
                ax.set_ylabel(f"{_metric_title(metric)} [{unit}]" if unit
                              else _metric_title(metric))
        if log:
            axes[0].set_yscale("log")
            lo = float(positive.min()) if positive.size else 1e-3
            hi = float(positive.max()) if positive.size else 1.0
            decades = math.log10(hi / lo) + 1.0
            # Head room for the value labels: ~0.6 in if rotated, ~0.25 in otherwise.
            room = (0.6 if rotate else 0.25) / max(2.9 - 0.9, 1.0)
            axes[0].set_ylim(lo / 2.0, hi * 10 ** (decades * room / (1 - room)))
        else:
            hi = float(np.nanmax(values)) if values.size else 1.0
            lo = min(0.0, float(np.nanmin(values)))
            axes[0].set_ylim(lo, hi * (1.35 if rotate else 1.15) if hi > 0 else 1.0)
        handles: dict[str, Any] = {}
        for ax in axes[:n_panels]:
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                handles.setdefault(lab, h)
        if handles:
            fig.legend(list(handles.values()), list(handles), loc="outside lower center",
                       ncol=len(handles), title="controller")
        who = ", ".join(controller_label(c) for c in controllers)
        _set_title(fig, f"{_metric_title(metric)} by joint group — {who}")
    return target


def _short_number(x: float) -> str:
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    if 1e-2 <= abs(x) < 1e4:
        return f"{x:.3g}"
    return f"{x:.1e}".replace("e-0", "e-").replace("e+0", "e")


def _colour_limits(finite: NDArray[np.float64], limits: tuple[float, float] | None, *,
                   log: bool) -> tuple[float, float]:
    """``(low, high)`` of a colour scale: ``limits`` if given (checked), else the range of
    ``finite``; widened when it is one value."""
    if limits is None:
        lo, hi = float(finite.min()), float(finite.max())
    else:
        lo, hi = (float(v) for v in limits)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi) or (log and lo <= 0):
            raise ValueError(f"limits must be finite (low, high) with low <= high"
                             f"{' and low > 0 for log=True' if log else ''}, got {limits!r}")
    if hi == lo:
        lo, hi = (lo / 2, lo * 2) if log else (lo - 0.5, hi + 0.5)
    return lo, hi


def plot_scatter(x: ArrayLike, y: ArrayLike, z: ArrayLike, path: str | Path, xlabel: str,
                 ylabel: str, title: str, cbar_label: str, *, overwrite: bool = False,
                 dpi: int = DEFAULT_DPI, limits: tuple[float, float] | None = None) -> Path:
    """A random sweep: each run a dot at ``(x, y)`` coloured by ``z`` (viridis); runs with a
    non-finite ``z`` (diverged) are red crosses. ``limits``: the colour scale's ``(low,
    high)`` (default the finite range of ``z``; give the same to plots drawn side by side).

    Raises:
        ValueError: arrays of different lengths, empty, or no finite ``z``.
    """
    xs = np.asarray(x, dtype=np.float64)
    ys = np.asarray(y, dtype=np.float64)
    zs = np.asarray(z, dtype=np.float64)
    if not (xs.shape == ys.shape == zs.shape) or xs.ndim != 1 or xs.size == 0:
        raise ValueError("x, y and z must be non-empty 1-D arrays of one length")
    ok = np.isfinite(zs)
    if not ok.any():
        raise ValueError("z has no finite value")
    with _figure(path, overwrite, (7.2, 5.4), dpi) as (fig, target):
        ax = fig.subplots()
        lo, hi = _colour_limits(zs[ok], limits, log=False)
        sc = ax.scatter(xs[ok], ys[ok], c=zs[ok], cmap="viridis", s=36, edgecolors="0.2",
                        linewidths=0.4, norm=mcolors.Normalize(lo, hi))
        if (~ok).any():
            ax.scatter(xs[~ok], ys[~ok], marker="x", color="#B2182B", s=40,
                       label=f"diverged ({int((~ok).sum())})")
            ax.legend(loc="upper right")
        fig.colorbar(sc, ax=ax, label=cbar_label)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        _set_title(fig, title, fontsize=11)
    return target


def plot_heatmap(x: ArrayLike, y: ArrayLike, z: ArrayLike, path: str | Path, xlabel: str,
                 ylabel: str, title: str, cbar_label: str, *, log: bool = False,
                 annotate: bool | None = None, fmt: str = ".3g", cmap: str = "viridis",
                 overwrite: bool = False, dpi: int = DEFAULT_DPI,
                 limits: tuple[float, float] | None = None) -> Path:
    """A heat map of a parameter sweep, e.g. RMS error over payload mass × disturbance scale.

    Cells are drawn evenly spaced and labelled with the swept values (so log-spaced or
    uneven sweeps stay readable) when each axis has at most 20 values; larger grids are
    drawn on numeric axes. ``NaN`` cells (e.g. a diverged run) are grey and marked ``—``.

    Args:
        x: (k,) swept values along the horizontal axis (strictly increasing).
        y: (m,) swept values along the vertical axis (strictly increasing).
        z: (m, k) values; ``z[i, j]`` belongs to ``(x[j], y[i])``. NaN allowed.
        path: output file.
        xlabel, ylabel: axis labels with units.
        title: the figure's title (name the scenario and controller).
        cbar_label: colour-bar label with unit.
        log: logarithmic colour scale (needs positive values).
        annotate: write each value in its cell; default when the grid is at most 10×10.
        fmt: format of the annotations (``format`` spec).
        cmap: a matplotlib colormap name (default viridis, perceptually uniform and
            colour-blind safe).
        overwrite: replace an existing file.
        dpi: resolution [dots per inch].
        limits: ``(low, high)`` of the colour scale (default the finite range of ``z``);
            maps drawn side by side share one scale so that equal colours are equal values.

    Returns:
        The written path.

    Raises:
        ValueError: bad grids, ``z`` not of shape ``(len(y), len(x))``, no finite value,
            ``log`` with a non-positive value, unknown ``cmap``.
        FileExistsError: ``path`` exists and ``overwrite`` is false.
    """
    xs = _finite_1d("x", x, increasing=True, min_len=1)
    ys = _finite_1d("y", y, increasing=True, min_len=1)
    try:
        zz = np.asarray(z, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("z must be a 2-D array of numbers") from None
    if zz.shape != (ys.size, xs.size):
        raise ValueError(f"z must have shape (len(y), len(x)) = ({ys.size}, {xs.size}), "
                         f"got {zz.shape}")
    if np.any(np.isinf(zz)):
        raise ValueError("z must not contain infinities (use NaN for a missing cell)")
    finite = zz[np.isfinite(zz)]
    if finite.size == 0:
        raise ValueError("z has no finite value")
    if log and np.any(finite <= 0):
        raise ValueError("z must be > 0 everywhere for log=True")
    try:
        colormap = mpl.colormaps[cmap].with_extremes(bad="0.85")
    except KeyError:
        raise ValueError(f"unknown cmap {cmap!r}") from None
    try:
        format(1.0, fmt)
    except (TypeError, ValueError):
        raise ValueError(f"fmt {fmt!r} is not a valid format spec") from None
    if annotate is None:
        annotate = xs.size <= 10 and ys.size <= 10
    lo, hi = _colour_limits(finite, limits, log=log)
    norm = mcolors.LogNorm(lo, hi) if log else mcolors.Normalize(lo, hi)
    categorical = xs.size <= 20 and ys.size <= 20
    cw = max(0.55, 0.75 if annotate else 0.3)
    width = min(12.0, max(5.5, 2.8 + cw * xs.size)) if categorical else 7.0
    height = min(10.0, max(4.0, 1.6 + 0.5 * ys.size)) if categorical else 5.5
    with _figure(path, overwrite, (width, height), dpi) as (fig, target):
        ax = fig.subplots()
        masked = np.ma.masked_invalid(zz)
        if categorical:
            cx, cy = np.arange(xs.size), np.arange(ys.size)
            mesh = ax.pcolormesh(cx, cy, masked, cmap=colormap, norm=norm, shading="nearest",
                                 edgecolors="white", linewidth=1.0)
            ax.set_xticks(cx, [f"{v:g}" for v in xs])
            ax.set_yticks(cy, [f"{v:g}" for v in ys])
            if xs.size > 8:
                ax.tick_params(axis="x", labelrotation=45)
        else:
            cx, cy = xs, ys
            mesh = ax.pcolormesh(xs, ys, masked, cmap=colormap, norm=norm, shading="nearest",
                                 rasterized=True)
        ax.grid(False)
        for side in ("top", "right"):
            ax.spines[side].set_visible(False)
        if annotate:
            for i in range(ys.size):
                for j in range(xs.size):
                    v = zz[i, j]
                    if math.isfinite(v):
                        lum = _luminance(colormap(norm(v)))
                        text, color = format(v, fmt), ("black" if lum > 0.45 else "white")
                    else:
                        text, color = "—", "0.3"
                    ax.text(cx[j], cy[i], text, ha="center", va="center", fontsize=10,
                            color=color)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        fig.colorbar(mesh, ax=ax, label=cbar_label)
        _set_title(fig, title)
    return target


__all__ = [
    "DEFAULT_DPI", "DEFAULT_JOINT_GROUPS", "FUZZY_LABELS",
    "JOINT_COLORS", "REFERENCE_STYLE", "controller_color", "controller_label",
    "plot_convergence", "plot_metric_distribution", "plot_pareto", "plot_scatter",
    "plot_surface_slices",
    "plot_comparison", "plot_control_surface", "plot_errors", "plot_heatmap",
    "plot_joint_tracking", "plot_membership_functions", "plot_metric_bars",
    "plot_rule_table", "plot_tracking_and_error_overview", "rule_table_markdown",
]
