"""What a sweep folder holds besides ``sweep.csv``: the figures of the sweep that ran last,
``sweep.json`` (the settings that drew them) and ``index.html`` (the page for a browser).

The figures are outputs of one sweep, drawn from that sweep's own rows only (``sweep.csv``
may hold rows of earlier sweeps with other settings: they are kept and resumed, never drawn
into this sweep's maps). ``sweep.json`` names the sweep by its settings (the runs' keys, the
axes, the metric) and records the SHA-256 of each figure it drew. Rerunning the same sweep
(after a kill, also one while drawing) resumes it and redraws its figures without
``--overwrite``, unless a figure was changed since it was drawn; a sweep with other settings
refuses to replace figures that exist unless ``--overwrite`` (``index.html`` is the page of
the sweep that ran last in a folder with ``sweep.json``; in a folder without one it is not
replaced either).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pumactl.controllers.registry import file_stem, label
from pumactl.io import OutputExistsError, atomic_write_text, json_text, read_json_file
from pumactl.report_html import (
    Section,
    figure_grid,
    file_links,
    markdown_table,
    paragraph,
    provenance,
    write_report,
)
from pumactl.sweep.heatmaps import metric_display

__all__ = ["MANIFEST", "PAGE", "check_outputs", "record_drawn", "settings_of", "sweep_report"]

MANIFEST = "sweep.json"
"""The settings of the sweep whose figures the folder holds."""
PAGE = "index.html"
"""The sweep's page."""


def settings_of(keys: Sequence[str], *, x: str, y: str, metric: str, figure: str,
                figures: Sequence[str]) -> dict[str, Any]:
    """What names one sweep's outputs: a digest of its runs' keys, the axes, the metric, the
    kind of figure and the figures' file names."""
    digest = hashlib.sha256("\n".join(sorted(set(keys))).encode()).hexdigest()
    return {"runs": len(set(keys)), "runs_sha256": digest, "x": x, "y": y, "metric": metric,
            "figure": figure, "figures": list(figures)}


def _read_manifest(out: Path) -> Any:
    try:
        return read_json_file(out / MANIFEST, "sweep manifest")
    except ValueError:
        return None


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_outputs(out: str | Path, settings: Mapping[str, Any], *, overwrite: bool) -> None:
    """Refuse to replace another sweep's figures, or a figure changed since it was drawn;
    record ``settings``.

    A figure is replaced without ``overwrite`` only if ``sweep.json`` holds these settings
    and the figure is as this sweep drew it (its SHA-256 recorded by :func:`record_drawn`)
    or not yet recorded (the sweep was stopped while drawing).

    Raises:
        OutputExistsError: a figure would be replaced that is not this sweep's, and not
            ``overwrite`` (names it and what to do).
    """
    folder = Path(out)
    old = _read_manifest(folder)
    same = isinstance(old, dict) and {k: v for k, v in old.items() if k != "drawn"} \
        == dict(settings)
    drawn = old.get("drawn", {}) if same and isinstance(old.get("drawn"), dict) else {}
    # the page of a sweep folder (one with a manifest) is the last sweep's: replaced; one
    # in a folder without a manifest may be anybody's
    names = [*settings["figures"], *([] if isinstance(old, dict) else [PAGE])]
    clash = []
    for n in names:
        p = folder / n
        if not (p.exists() or p.is_symlink()):
            continue
        if not same or (n in drawn and (p.is_symlink() or not p.is_file()
                                        or _sha256(p) != drawn[n])):
            clash.append(n)
    if clash and not overwrite:
        why = ("changed since this sweep drew it" if same else
               f"drawn by a sweep with other settings ({MANIFEST} says what drew them)")
        raise OutputExistsError(
            f"{folder / clash[0]} already exists, {why}; {len(clash)} file(s) would be "
            "replaced; rerun the original sweep's command to resume it, pass --overwrite or "
            "choose another --out directory")
    folder.mkdir(parents=True, exist_ok=True)
    keep = {n: h for n, h in drawn.items() if n not in clash}
    atomic_write_text(folder / MANIFEST, json_text({**settings, "drawn": keep}, indent=1))


def record_drawn(out: str | Path, settings: Mapping[str, Any], paths: Sequence[Path]) -> None:
    """Record in ``sweep.json`` the SHA-256 of each figure just drawn (so a later rerun can
    tell this sweep's figures from a file put in their place)."""
    folder = Path(out)
    drawn = {Path(p).name: _sha256(Path(p)) for p in paths}
    atomic_write_text(folder / MANIFEST, json_text({**settings, "drawn": drawn}, indent=1))


def _summary_table(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str],
                   metric: str) -> str:
    """A Markdown table: per controller, runs, diverged, median and max of ``metric``."""
    factor, name = metric_display(metric)
    lines = [f"| controller | runs | diverged | median {name} | max {name} |",
             "|---|---:|---:|---:|---:|"]
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c]
        ok = np.array([float(r[metric]) for r in mine if r["status"] == "ok"
                       and math.isfinite(float(r[metric]))]) * factor
        med = f"{np.median(ok):.4g}" if ok.size else "—"
        top = f"{ok.max():.4g}" if ok.size else "—"
        text = " ".join(label(c).split()).replace("|", "/")
        lines.append(f"| {text} | {len(mine)} | {len(mine) - ok.size} | {med} | {top} |")
    return "\n".join(lines) + "\n"


def sweep_report(out: str | Path, rows: Sequence[Mapping[str, Any]], figures: Sequence[Path],
                 *, controllers: Sequence[str], metric: str, kind: str,
                 command: Sequence[str] | None = None) -> Path:
    """``index.html`` of a sweep: a summary per controller, its figures (one colour scale)
    and the files, from the page parts of :mod:`pumactl.report_html`."""
    folder = Path(out)
    by_name = {Path(p).name: c for p, c in zip(figures, _drawn(figures, controllers),
                                                 strict=True)}
    sections = [
        Section("Summary", markdown_table(_summary_table(rows, controllers, metric))
                + paragraph("Errors are `e = q_d − q`; degrees in this table and the "
                            "figures, radians in sweep.csv. A diverged run counts in "
                            "*diverged*, not in the median.")),
        Section(f"{kind.capitalize()}s", figure_grid(
            [(n, f"{label(c)}") for n, c in by_name.items()])
            + paragraph("Every figure has the same colour scale: the same colour is the "
                        "same value for every controller.") if figures else
            paragraph(f"No {kind} was drawn (no run finished with a finite metric).")),
        Section("Files", file_links(["sweep.csv", MANIFEST])),
    ]
    lead = (f"{len(rows)} runs of {len(controllers)} controller(s), metric `{metric}`; rows "
            "of earlier sweeps in the same sweep.csv are not drawn here.")
    return write_report(folder, "pumactl sweep", sections, lead=lead,
                        info=provenance(command))


def _drawn(figures: Sequence[Path], controllers: Sequence[str]) -> list[str]:
    """The controller of each figure (its file name ends in ``_<file_stem(controller)>.png``)."""
    out = []
    for p in figures:
        name = Path(p).name
        match = [c for c in controllers if name.endswith(f"_{file_stem(c)}.png")]
        out.append(max(match, key=len) if match else name)
    return out
