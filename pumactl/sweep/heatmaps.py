"""Heat maps of a metric over two spec axes, one per controller, from a results table."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pumactl.controllers.registry import REGISTRY, file_stem
from pumactl.controllers.registry import label as controller_label
from pumactl.metrics import METRIC_KEYS
from pumactl.sweep.spec import COLUMNS, SAMPLE_FIELDS, SPEC_FIELDS, STR_FIELDS
from pumactl.sweep.store import read_results

# --------------------------------------------------------------------------------------------
# heat maps

_NUMERIC_SPEC = tuple(f for f in SPEC_FIELDS if f not in STR_FIELDS)
_METRIC_COLUMNS = tuple(c for c in COLUMNS if c not in SPEC_FIELDS
                        and c not in ("key", "status", "message"))


def _rows(table: str | Path | Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    if isinstance(table, (str, Path)):
        return read_results(table)
    return list(table)


def heatmap(table: str | Path | Sequence[Mapping[str, Any]], controller: str, *,
            x: str = "payload_kg", y: str = "disturbance_scale",
            metric: str = "rms_error_rad", diverged: str = "nan",
            ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Pivot a results table over two spec axes for one controller.

    Args:
        table: a results CSV path or rows (as from :func:`read_results`).
        controller: whose rows to use.
        x, y: spec fields for the axes (e.g. ``payload_kg``, ``disturbance_scale``).
        metric: a metric column (e.g. ``rms_error_rad`` or ``rms_error_rad_j5``) or
            ``wall_s``.
        diverged: ``"nan"``: a cell with any diverged run is NaN (a robustness map shows
            the failure); ``"ignore"``: average the runs that finished.

    Returns:
        ``(xs, ys, z)``: the sorted distinct values of ``x`` (nx,) and ``y`` (ny,) and
        ``z`` (ny, nx), ``z[i, j]`` the mean of ``metric`` over the runs with
        ``y = ys[i]``, ``x = xs[j]`` (mean over every other axis); NaN where no run is.

    Raises:
        ValueError: unknown axis, metric, ``diverged`` mode, no rows for ``controller``,
            or rows that differ in a run setting (:data:`RUN_SETTINGS`: ``duration_s``,
            ``hardware``...) other than ``x`` and ``y``.
    """
    for name, value in (("x", x), ("y", y)):
        if value not in _NUMERIC_SPEC:
            raise ValueError(f"{name} must be a spec field, one of {', '.join(_NUMERIC_SPEC)}; "
                             f"got {value!r}")
    if x == y:
        raise ValueError(f"x and y must differ, both are {x!r}")
    if metric not in _METRIC_COLUMNS:
        raise ValueError(f"unknown metric {metric!r}; valid: {', '.join(METRIC_KEYS)}, "
                         "wall_s, or <metric>_j1..j6")
    if diverged not in ("nan", "ignore"):
        raise ValueError(f"diverged must be 'nan' or 'ignore', got {diverged!r}")
    rows = [r for r in _rows(table) if r["controller"] == controller]
    if not rows:
        raise ValueError(f"no rows for controller {controller!r}")
    _check_one_setting(rows, controller, x, y)
    xs = np.array(sorted({float(r[x]) for r in rows}))
    ys = np.array(sorted({float(r[y]) for r in rows}))
    total = np.zeros((len(ys), len(xs)))
    count = np.zeros((len(ys), len(xs)))
    failed = np.zeros((len(ys), len(xs)), dtype=bool)
    ix = {v: i for i, v in enumerate(xs.tolist())}
    iy = {v: i for i, v in enumerate(ys.tolist())}
    for r in rows:
        i, j = iy[float(r[y])], ix[float(r[x])]
        value = float(r[metric])
        if r["status"] != "ok" or not math.isfinite(value):
            failed[i, j] = True
            continue
        total[i, j] += value
        count[i, j] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    if diverged == "nan":
        z[failed] = np.nan
    return xs, ys, z


RUN_SETTINGS: tuple[str, ...] = tuple(
    f for f in SPEC_FIELDS if f not in ("controller", "seed", *SAMPLE_FIELDS))
"""Spec fields that set how a run is made (its length, hardware, parameters...): a cell
averages runs over the sample axes and seeds, never over two values of one of these."""


def _check_one_setting(rows: Sequence[Mapping[str, Any]], controller: str, x: str,
                       y: str) -> None:
    """Refuse rows of ``controller`` that differ in a run setting that is not an axis."""
    for f in RUN_SETTINGS:
        if f in (x, y):
            continue
        values = sorted({str(r.get(f)) for r in rows})
        if len(values) > 1:
            shown = ", ".join(values[:4]) + (", ..." if len(values) > 4 else "")
            raise ValueError(
                f"the rows of controller {controller!r} mix runs of different {f} ({shown}): "
                f"a heat map cell would average them; draw the rows of one set of run "
                f"settings (filter the table), or make {f} an axis")


_LABELS = {
    "payload_kg": "payload [kg]",
    "disturbance_scale": "disturbance [fraction of peak torque]",
    "mass_error": "nominal mass error [-]",
    "gain_scale": "gain scale [-]",
    "noise_scale": "noise RMS [fraction of peak torque]",
    "seed": "seed",
    "duration_s": "move duration [s]",
    "hold_s": "hold [s]",
}


_PRETTY = {
    "rms_error_rad": "RMS error, all joints", "max_abs_error_rad": "max |e|, all joints",
    "iae_rad_s": "IAE, sum over joints", "steady_state_error_rad": "max |steady-state e|",
    "final_error_rad": "max |final e|", "rms_torque_nm": "RMS torque, all joints",
    "peak_torque_nm": "peak torque",
}


def metric_display(metric: str) -> tuple[float, str]:
    """(factor, label) to show ``metric``: radians are drawn in degrees."""
    name = _PRETTY.get(metric, metric)
    if metric.endswith("_rad") or "_rad_j" in metric:
        return 180.0 / np.pi, f"{name} [deg]"
    if metric.endswith("_rad_s") or "_rad_s_j" in metric:
        return 180.0 / np.pi, f"{name} [deg·s]"
    return 1.0, _metric_label(metric)


def _metric_label(metric: str) -> str:
    for unit in ("rad_s", "rad", "nm", "s"):
        if metric.endswith(f"_{unit}") or f"_{unit}_j" in metric:
            pretty = {"rad_s": "rad·s", "rad": "rad", "nm": "N·m", "s": "s"}[unit]
            return f"{metric} [{pretty}]"
    return metric


def _controllers(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str] | None
                 ) -> list[str]:
    seen = list(dict.fromkeys(r["controller"] for r in rows))
    if controllers is not None:
        seen = [c for c in dict.fromkeys(controllers) if c in seen]
    return [c for c in seen if c in REGISTRY]


def _shared_limits(values: Sequence[NDArray[np.float64]]) -> tuple[float, float] | None:
    """One colour scale for maps drawn side by side: the finite range over all of them."""
    finite = [v[np.isfinite(v)] for v in values]
    finite = [f for f in finite if f.size]
    if not finite:
        return None
    both = np.concatenate(finite)
    return float(both.min()), float(both.max())


def write_heatmaps(table: str | Path | Sequence[Mapping[str, Any]], out_dir: str | Path,
                   x: str = "payload_kg", y: str = "disturbance_scale",
                   metric: str = "rms_error_rad", *, diverged: str = "nan",
                   overwrite: bool = False, controllers: Sequence[str] | None = None,
                   shared_scale: bool = True, **plot_kwargs: Any) -> list[Path]:
    """One heat map image per controller of ``metric`` over ``x`` × ``y`` (see :func:`heatmap`).

    Uses :func:`pumactl.plots.plot_heatmap` (``plot_kwargs`` go to it, e.g. ``log=True``).
    Files are ``out_dir/heatmap_<metric>_<x>_<y>_<controller>.png``. A controller whose map
    has no finite cell (every cell diverged) is skipped with a warning.

    Args:
        table: a results CSV path, or the rows to draw (a sweep draws the rows of its own
            runs, as :func:`~pumactl.sweep.run_sweep` returns them, not every row of the
            file).
        controllers: draw these, in this order (default: every controller of ``table``).
        shared_scale: one colour scale for all the maps (default), so that the same colour
            is the same value in every controller's map.

    Returns:
        The paths written, in the order of ``controllers`` (default: the order the
        controllers first appear in the table).

    Raises:
        FileExistsError: an image exists and ``overwrite`` is false.
    """
    from pumactl.plots import plot_heatmap

    rows = _rows(table)  # only valid rows: controller names from the registry
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    factor, label = metric_display(metric)
    maps = []
    for ctrl in _controllers(rows, controllers):
        xs, ys, z = heatmap(rows, ctrl, x=x, y=y, metric=metric, diverged=diverged)
        if not np.isfinite(z).any():
            warnings.warn(f"no finite {metric} for controller {ctrl!r} (every cell diverged "
                          "or is missing); no heat map written", RuntimeWarning, stacklevel=2)
            continue
        maps.append((ctrl, xs, ys, z * factor))
    limits = _shared_limits([m[3] for m in maps]) if shared_scale else None
    if limits is not None and plot_kwargs.get("log") and limits[0] <= 0:
        limits = None  # plot_heatmap says what is wrong with a log scale of values <= 0
    shared = " (shared scale)" if limits is not None \
        and len(maps) > 1 else ""
    paths = []
    for ctrl, xs, ys, zz in maps:
        path = heatmap_path(out, ctrl, x=x, y=y, metric=metric)
        mine = [r for r in rows if r["controller"] == ctrl]
        others = [f for f in SAMPLE_FIELDS if f not in (x, y)
                  and len({r[f] for r in mine}) > 1]
        note = " (mean over other axes)" if others else ""
        plot_heatmap(xs, ys, zz, path, xlabel=_LABELS[x], ylabel=_LABELS[y],
                     title=f"{controller_label(ctrl)}: {label.split(' [')[0]}{note}",
                     cbar_label=label + shared, overwrite=overwrite, limits=limits,
                     **plot_kwargs)
        paths.append(path)
    return paths


def scatter_path(out_dir: str | Path, controller: str, *, x: str = "payload_kg",
                 y: str = "disturbance_scale", metric: str = "rms_error_rad") -> Path:
    """``out_dir/scatter_<metric>_<x>_<y>_<controller>.png`` (known names only, as
    :func:`heatmap_path`)."""
    p = heatmap_path(out_dir, controller, x=x, y=y, metric=metric)
    return p.with_name("scatter_" + p.name[len("heatmap_"):])


def write_scatters(table: str | Path | Sequence[Mapping[str, Any]], out_dir: str | Path,
                   x: str = "payload_kg", y: str = "disturbance_scale",
                   metric: str = "rms_error_rad", *, overwrite: bool = False,
                   controllers: Sequence[str] | None = None,
                   shared_scale: bool = True) -> list[Path]:
    """One scatter plot per controller of ``metric`` over ``x`` × ``y``: for random samples,
    whose points form no grid (a heat map would be one cell per point). Each run is a dot
    coloured by the metric; diverged runs are crosses. ``table``, ``controllers`` and
    ``shared_scale`` as in :func:`write_heatmaps`.

    Returns:
        The paths written, in the order of ``controllers`` (default: the order the
        controllers first appear in the table).
    """
    from pumactl.plots import plot_scatter

    rows = _rows(table)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    factor, label = metric_display(metric)
    plots = []
    for ctrl in _controllers(rows, controllers):
        mine = [r for r in rows if r["controller"] == ctrl]
        xs = np.array([float(r[x]) for r in mine])
        ys = np.array([float(r[y]) for r in mine])
        zs = np.array([float(r[metric]) if r["status"] == "ok" else np.nan for r in mine])
        if not np.isfinite(zs).any():
            warnings.warn(f"no finite {metric} for controller {ctrl!r}; no scatter plot "
                          "written", RuntimeWarning, stacklevel=2)
            continue
        plots.append((ctrl, len(mine), xs, ys, zs * factor))
    limits = _shared_limits([p[4] for p in plots]) if shared_scale else None
    shared = " (shared scale)" if limits is not None \
        and len(plots) > 1 else ""
    paths = []
    for ctrl, n, xs, ys, zs in plots:
        path = scatter_path(out, ctrl, x=x, y=y, metric=metric)
        plot_scatter(xs, ys, zs, path, xlabel=_LABELS[x], ylabel=_LABELS[y],
                     title=f"{controller_label(ctrl)}: {label.split(' [')[0]} "
                           f"({n} random runs)", cbar_label=label + shared,
                     overwrite=overwrite, limits=limits)
        paths.append(path)
    return paths


def heatmap_path(out_dir: str | Path, controller: str, *, x: str = "payload_kg",
                 y: str = "disturbance_scale", metric: str = "rms_error_rad") -> Path:
    """``out_dir/heatmap_<metric>_<x>_<y>_<controller>.png``, built from known names only;
    a plugin's ``package.module:ClassName`` is written ``package.module-ClassName``
    (:func:`~pumactl.controllers.registry.file_stem`: no colon, which Windows refuses).

    Raises:
        ValueError: ``controller`` is not a registered controller, ``x``/``y`` not spec
            fields or ``metric`` not a metric column (a file name is never made from data).
    """
    names = {"controller": (controller, tuple(REGISTRY)), "x": (x, _NUMERIC_SPEC),
             "y": (y, _NUMERIC_SPEC), "metric": (metric, _METRIC_COLUMNS)}
    parts = []
    for arg, (value, valid) in names.items():
        known = [v for v in valid if v == value]
        if not known:
            raise ValueError(f"{arg} must be one of {', '.join(valid[:8])}"
                             f"{', ...' if len(valid) > 8 else ''}; got {value!r}")
        parts.append(known[0])  # the registry's string, not the caller's
    ctrl, x_, y_, m = parts
    return Path(out_dir) / f"heatmap_{m}_{x_}_{y_}_{file_stem(ctrl)}.png"
