"""Heat maps of a metric over two spec axes, one per controller, from a results table."""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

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
        ValueError: unknown axis, metric, ``diverged`` mode, or no rows for ``controller``.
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


def _display(metric: str) -> tuple[float, str]:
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


def write_heatmaps(csv_path: str | Path, out_dir: str | Path, x: str = "payload_kg",
                   y: str = "disturbance_scale", metric: str = "rms_error_rad",
                   *, diverged: str = "nan", overwrite: bool = False,
                   **plot_kwargs: Any) -> list[Path]:
    """One heat map image per controller of ``metric`` over ``x`` × ``y`` (see :func:`heatmap`).

    Uses :func:`pumactl.plots.plot_heatmap` (``plot_kwargs`` go to it, e.g. ``log=True``).
    Files are ``out_dir/heatmap_<metric>_<x>_<y>_<controller>.png``. A controller whose map
    has no finite cell (every cell diverged) is skipped with a warning.

    Returns:
        The paths written, in the order the controllers first appear in the table.

    Raises:
        FileExistsError: an image exists and ``overwrite`` is false.
    """
    from pumactl.controllers.registry import REGISTRY
    from pumactl.controllers.registry import label as controller_label
    from pumactl.plots import plot_heatmap

    rows = read_results(csv_path)  # only valid rows: controller names from the registry
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for ctrl in [c for c in dict.fromkeys(r["controller"] for r in rows) if c in REGISTRY]:
        xs, ys, z = heatmap(rows, ctrl, x=x, y=y, metric=metric, diverged=diverged)
        if not np.isfinite(z).any():
            warnings.warn(f"no finite {metric} for controller {ctrl!r} (every cell diverged "
                          "or is missing); no heat map written", RuntimeWarning, stacklevel=2)
            continue
        path = heatmap_path(out, ctrl, x=x, y=y, metric=metric)
        factor, label = _display(metric)
        mine = [r for r in rows if r["controller"] == ctrl]
        others = [f for f in SAMPLE_FIELDS if f not in (x, y)
                  and len({r[f] for r in mine}) > 1]
        note = " (mean over other axes)" if others else ""
        plot_heatmap(xs, ys, z * factor, path, xlabel=_LABELS[x], ylabel=_LABELS[y],
                     title=f"{controller_label(ctrl)}: {label.split(' [')[0]}{note}",
                     cbar_label=label, overwrite=overwrite, **plot_kwargs)
        paths.append(path)
    return paths


def scatter_path(out_dir: str | Path, controller: str, *, x: str = "payload_kg",
                 y: str = "disturbance_scale", metric: str = "rms_error_rad") -> Path:
    """``out_dir/scatter_<metric>_<x>_<y>_<controller>.png`` (known names only, as
    :func:`heatmap_path`)."""
    p = heatmap_path(out_dir, controller, x=x, y=y, metric=metric)
    return p.with_name("scatter_" + p.name[len("heatmap_"):])


def write_scatters(csv_path: str | Path, out_dir: str | Path, x: str = "payload_kg",
                   y: str = "disturbance_scale", metric: str = "rms_error_rad", *,
                   overwrite: bool = False) -> list[Path]:
    """One scatter plot per controller of ``metric`` over ``x`` × ``y``: for random samples,
    whose points form no grid (a heat map would be one cell per point). Each run is a dot
    coloured by the metric; diverged runs are crosses.

    Returns:
        The paths written, in the order the controllers first appear in the table.
    """
    from pumactl.controllers.registry import REGISTRY
    from pumactl.controllers.registry import label as controller_label
    from pumactl.plots import plot_scatter

    rows = read_results(csv_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    factor, label = _display(metric)
    for ctrl in [c for c in dict.fromkeys(r["controller"] for r in rows) if c in REGISTRY]:
        mine = [r for r in rows if r["controller"] == ctrl]
        xs = np.array([float(r[x]) for r in mine])
        ys = np.array([float(r[y]) for r in mine])
        zs = np.array([float(r[metric]) if r["status"] == "ok" else np.nan for r in mine])
        if not np.isfinite(zs).any():
            warnings.warn(f"no finite {metric} for controller {ctrl!r}; no scatter plot "
                          "written", RuntimeWarning, stacklevel=2)
            continue
        path = scatter_path(out, ctrl, x=x, y=y, metric=metric)
        plot_scatter(xs, ys, zs * factor, path, xlabel=_LABELS[x], ylabel=_LABELS[y],
                     title=f"{controller_label(ctrl)}: {label.split(' [')[0]} "
                           f"({len(mine)} random runs)", cbar_label=label,
                     overwrite=overwrite)
        paths.append(path)
    return paths


def heatmap_path(out_dir: str | Path, controller: str, *, x: str = "payload_kg",
                 y: str = "disturbance_scale", metric: str = "rms_error_rad") -> Path:
    """``out_dir/heatmap_<metric>_<x>_<y>_<controller>.png``, built from known names only.

    Raises:
        ValueError: ``controller`` is not a registered controller, ``x``/``y`` not spec
            fields or ``metric`` not a metric column (a file name is never made from data).
    """
    from pumactl.controllers.registry import REGISTRY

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
    return Path(out_dir) / f"heatmap_{m}_{x_}_{y_}_{ctrl}.png"
