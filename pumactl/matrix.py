"""The controller × scenario matrix: one run per pair, tidy rows, CSV / JSON / Markdown.

Each row is ``{"controller", "scenario", "duration_s", "hold_s", "dt_s", "params",
"joints", "metrics": {key: [6]}, "overall": {key: x}}`` — the same keys as
``pumactl simulate --json`` — plus ``"wall_s"``, the run's wall-clock time.
"""

from __future__ import annotations

import csv
import io
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from pumactl import replay
from pumactl.controllers.registry import PAPER_CONTROLLERS, get_controller, label
from pumactl.io import atomic_write_text, json_text, prepare_output_dir
from pumactl.metrics import METRIC_KEYS
from pumactl.report_html import (
    Section,
    figure,
    file_links,
    markdown_table,
    paragraph,
    provenance,
    write_report,
)
from pumactl.scenarios import PAPER_SCENARIOS, SCENARIOS, Scenario
from pumactl.sim.serial import simulate

MATRIX_FILES = ("results.csv", "results.json", "results.md", "rms_error_bars.png")
DEG = 180.0 / math.pi


def _names(kind: str, names: Sequence[str], valid: Sequence[str]) -> list[str]:
    names = list(names)
    if not names:
        raise ValueError(f"{kind} must name at least one of: {', '.join(valid)}")
    bad = [n for n in names if n not in valid]
    if bad:
        raise ValueError(f"unknown {kind[:-1]} {bad[0]!r} in {kind}; valid: {', '.join(valid)}")
    return names


def _controllers(names: Sequence[str]) -> list[str]:
    names = list(names)
    if not names:
        raise ValueError("controllers must name at least one controller")
    return [get_controller(n).name for n in names]


def run_matrix(
    controllers: Sequence[str] = PAPER_CONTROLLERS,
    scenarios: Sequence[str] = PAPER_SCENARIOS,
    config: Any = None,
    *,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    duration_s: float | None = None,
    hold_s: float | None = None,
    dt_s: float | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    on_result: Callable[[Any], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every (controller, scenario) pair and return one row per run.

    Args:
        controllers: registry names or ``package.module:ClassName`` paths (default: the
            paper's three).
        scenarios: scenario names or :class:`~pumactl.scenarios.Scenario` objects (default:
            the paper's four).
        config: the :class:`~pumactl.config.RunConfig` of every run (default the paper's);
            ``duration_s``, ``hold_s``, ``dt_s`` override its fields.
        params: per controller name, its parameters (default: the registry's defaults).
        progress: called as ``progress(done, total, label)`` after each run.
        on_result: called with each run's :class:`~pumactl.sim.result.SimResult` (e.g. to
            keep the logs for the 3D replay); by default they are dropped.

    Raises:
        ValueError: an unknown name (the valid ones are listed) or bad timing.
    """
    controllers = _controllers(controllers)

    scenarios = [s if isinstance(s, Scenario) else _names("scenarios", [s], list(SCENARIOS))[0]
                 for s in scenarios]
    if not scenarios:
        raise ValueError(f"scenarios must name at least one of: {', '.join(SCENARIOS)}")
    params = dict(params or {})
    pairs = [(c, s) for s in scenarios for c in controllers]
    rows = []
    for i, (c, s) in enumerate(pairs):
        t0 = time.perf_counter()
        result = simulate(c, s, config, duration_s=duration_s, hold_s=hold_s, dt_s=dt_s,
                          gains=params.get(c))
        row = result.report()
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
        if on_result is not None:
            on_result(result)
        if progress is not None:
            progress(i + 1, len(pairs), f"{c}/{getattr(s, 'name', s)}")
    return rows


def rows_to_csv(rows: Sequence[dict[str, Any]]) -> str:
    """One line per run: controller, scenario, timing, overall and per-joint metrics."""
    joints = rows[0]["joints"] if rows else []
    header = ["controller", "scenario", "duration_s", "hold_s", "dt_s"]
    header += [f"overall_{k}" for k in METRIC_KEYS]
    header += [f"{k}_{j}" for k in METRIC_KEYS for j in joints]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        line = [r["controller"], r["scenario"], r["duration_s"], r["hold_s"], r["dt_s"]]
        line += [repr(r["overall"][k]) for k in METRIC_KEYS]
        line += [repr(v) for k in METRIC_KEYS for v in r["metrics"][k]]
        w.writerow(line)
    return buf.getvalue()


def _cell(text: Any) -> str:
    """``text`` as one Markdown table cell: one line, ``|`` escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def rows_to_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """A Markdown table: RMS and max error [deg] overall and on joint 5, steady-state
    error [deg], peak torque [N·m], one line per (scenario, controller)."""
    head = ("| scenario | controller | RMS e [deg] | max abs e [deg] | RMS e5 [deg] | "
            "max abs e5 [deg] | steady-state abs e [deg] | peak torque [N·m] |")
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        o, m = r["overall"], r["metrics"]
        lines.append(
            f"| {_cell(r['scenario'])} | {_cell(label(r['controller']))} | "
            f"{o['rms_error_rad'] * DEG:.4g} | {o['max_abs_error_rad'] * DEG:.4g} | "
            f"{m['rms_error_rad'][4] * DEG:.4g} | {m['max_abs_error_rad'][4] * DEG:.4g} | "
            f"{o['steady_state_error_rad'] * DEG:.3g} | {o['peak_torque_nm']:.4g} |"
        )
    return "\n".join(lines) + "\n"


def tool_rows_to_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """A Markdown table of the errors at the tool (each row's report ``tool`` block):
    position [mm] and orientation [deg], RMS and largest, one line per (scenario, controller);
    a payload held from the grasp to the release (the report's ``payload_held``) is named.
    """
    lines = ["| scenario | controller | RMS position [mm] | max position [mm] | "
             "RMS orientation [deg] | max orientation [deg] |", "|" + "---|" * 6]
    for r in rows:
        t = r["tool"]
        held = r.get("payload_held")
        scen = r["scenario"] if held is None else (
            f"{r['scenario']}, {held['mass_kg']:g} kg held {held['from_s']:g}–{held['to_s']:g} s")
        lines.append(f"| {scen} | {label(r['controller'])} | "
                     f"{t['rms_position_error_mm']:.4g} | {t['max_position_error_mm']:.4g} | "
                     f"{t['rms_orientation_error_deg']:.4g} | "
                     f"{t['max_orientation_error_deg']:.4g} |")
    return "\n".join(lines) + "\n"


def write_matrix(rows: Sequence[dict[str, Any]], out_dir: str | Path, *,
                 overwrite: bool = False, bars: bool = True) -> dict[str, Path]:
    """Write ``results.csv``, ``results.json``, ``results.md`` and the RMS bar chart."""
    names = list(MATRIX_FILES if bars else MATRIX_FILES[:3])
    out = prepare_output_dir(out_dir, names, overwrite=overwrite)
    files = {
        "csv": atomic_write_text(out / "results.csv", rows_to_csv(rows)),
        "json": atomic_write_text(out / "results.json", json_text(list(rows), indent=1)),
        "md": atomic_write_text(out / "results.md", rows_to_markdown(rows)),
    }
    if bars:
        from pumactl.plots import plot_metric_bars

        files["bars"] = plot_metric_bars(rows, out / "rms_error_bars.png",
                                         "rms_error_rad", overwrite=True)
    return files


def bench_report(out: Path, rows: list[dict[str, Any]], *, runs: Sequence[Any] = (),
                 info: dict[str, str] | None = None,
                 command: Sequence[str] | None = None) -> Path:
    """``index.html`` of ``pumactl bench``: the metrics table, the bar chart and, given the
    ``runs`` (SimResults), their 3D replay (its files in ``out/replay/``)."""
    r0 = rows[0] if rows else {}
    lead = (f"{len(rows)} runs: every controller in every scenario, "
            f"{r0.get('duration_s', 0):g} s move + {r0.get('hold_s', 0):g} s hold at "
            f"dt = {r0.get('dt_s', 0):g} s. Errors are `e = q_d − q`.")
    sections = [Section("Metrics", markdown_table(rows_to_markdown(rows))
                        + paragraph("Degrees in this table; the CSV and JSON files carry "
                                    "radians.")
                        + file_links(["results.csv", "results.json", "results.md"])),
                Section("Errors at the tool", markdown_table(tool_rows_to_markdown(rows))
                        + paragraph("Position of the flange (or the run's tool point) against "
                                    "the reference arm's, and the angle between their "
                                    "orientations.")),
                Section("RMS error", figure("rms_error_bars.png",
                                            "RMS error per controller and scenario",
                                            wide=True))]
    if runs:
        replay.write_replay(out, runs)
        sections.insert(1, Section("Replay in 3D", replay.replay_html(
            "Every run, one scenario at a time: drag to turn the view, scroll to zoom, play "
            "or move the time slider; the translucent cyan arm is the reference pose.")))
    return write_report(out, "pumactl bench: controllers × scenarios", sections, lead=lead,
                        info=provenance(command) if info is None else info)
