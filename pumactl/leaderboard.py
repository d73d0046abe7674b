"""The study's leaderboard: every law ranked by its held-out median RMS error.

:func:`leaderboard_rows` reads a study's data (``study.json``, see :mod:`pumactl.study`) and
ranks the tuned laws of one gain structure by their held-out median RMS error (ties: the
90th percentile, then the name); :func:`write_leaderboard` writes ``leaderboard.html`` into
the study's folder from :mod:`pumactl.report_html`'s page parts, one table per structure.
The page shows numbers only from ``study.json`` (nothing is recomputed): median with its
95 % distribution-free interval, p90, gross failures (> 1°) and diverged runs, the share of
test runs breaking the chatter and saturation bounds, the damping bound (a property of the
parameter set, one numeric rule for every law: :func:`pumactl.damping.closed_loop_damping`),
the test runs' chatter (worst joint, share of its torque limit), the compute time per control step
(:func:`pumactl.study.step_cost`) and the FLC's win rate against the law with its Holm
interval (the constrained table: a run that breaks a training constraint loses) and the
decision, the held-out median's spread over the law's tunes, and the law's textbook
source (its registry entry's ``source``). A study run with ``--tasks`` adds a table per
tool-space task
(:func:`task_rows`: the laws ranked by the tuned parameters' RMS position error at the
tool, with their default parameters' beside them).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pumactl.report_html import Section, markdown_table, paragraph, write_report

__all__ = ["LEADERBOARD_FILE", "leaderboard_markdown", "leaderboard_rows", "task_markdown",
           "task_rows", "write_leaderboard"]

LEADERBOARD_FILE = "leaderboard.html"

COLUMNS = ("rank", "law", "median [deg]", "95 % interval [deg]", "p90 [deg]",
           "gross / diverged", "runs breaking chatter / saturation / speed", "ζ bound",
           "chatter, median (max) [% of limit]", "compute [µs/step]", "FLC wins [Holm interval]",
           "median over the tunes, min–max [deg]", "source")


def _deg(x: float | None) -> str:
    if x is None:
        return "—"
    return f"{math.degrees(x):.4g}" if math.isfinite(x) else "∞"


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.0f} %"


def leaderboard_rows(data: Mapping[str, Any], gains: str) -> list[dict[str, Any]]:
    """The tuned laws of structure ``gains``, best first: one dict per law with ``rank``,
    ``controller``, ``label`` and the study's numbers (radians, shares)."""
    st = data["structures"][gains]
    rows = []
    for name, c in st["controllers"].items():
        v = c["test_violations"]["tuned"]
        flc = None
        if name != "flc" and "flc" in st["controllers"]:
            pw = st.get("pairwise_constrained", st["pairwise"])["tuned"]
            w = pw.get(f"flc_vs_{name}")
            if w is not None:
                flc = {"win_rate": w["win_rate"], "ci_holm": list(w["ci_holm"]),
                       "decision": w["decision"]}
            else:
                w = pw[f"{name}_vs_flc"]
                flc = {"win_rate": 1.0 - w["win_rate"],
                       "ci_holm": [1.0 - w["ci_holm"][1], 1.0 - w["ci_holm"][0]],
                       "decision": w["decision"]}
        rows.append({
            "controller": name, "label": c["label"],
            "median_rms_error_rad": c["test"]["median_rms_error_rad"],
            "median_ci_rad": c.get("test_median_ci_rad"),
            "p90_rms_error_rad": c["test"]["p90_rms_error_rad"],
            "gross_failures": c["test"]["gross_failures"], "diverged": c["test"]["diverged"],
            "chatter_violations": v["chatter"], "saturation_violations": v["saturation"],
            "speed_violations": v.get("speed"),
            "damping_violation": v["damping"], "zeta": c.get("damping"),
            "chatter_share": c.get("test_chatter_share") or {"median": None, "max": None},
            "compute_us_per_step": c.get("compute_us_per_step"),
            "flc_win": flc, "source": c.get("source") or "—", "spread": c.get("spread"),
        })
    rows.sort(key=lambda r: (r["median_rms_error_rad"], r["p90_rms_error_rad"],
                             r["controller"]))
    for i, r in enumerate(rows, 1):
        r["rank"] = i
    return rows


def _spread(row: Mapping[str, Any]) -> str:
    """The held-out median's spread over the law's tunes, ``lo–hi (n tunes)``."""
    sp = row.get("spread")
    if not sp:
        return "—"
    lo, hi = sp["test_median_rms_error_rad"]
    return f"{_deg(lo)}–{_deg(hi)} ({sp['n']} tune{'s' if sp['n'] != 1 else ''})"


def _flc_decision(row: Mapping[str, Any]) -> str:
    """The FLC-against-the-law decision for the table: who wins, equivalent, or none."""
    d = row["flc_win"].get("decision")
    if d is None:
        return ""
    if d == "flc":
        return ", FLC better"
    if d == row["controller"]:
        return f", {row['label']} better"
    return ", equivalent" if d == "equivalent" else ", no significant difference"


def leaderboard_markdown(data: Mapping[str, Any], gains: str) -> str:
    """The leaderboard of one structure as a Markdown pipe table (degrees, percent)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in leaderboard_rows(data, gains):
        ci = r["median_ci_rad"]
        zeta = f"ζ {r['zeta']:.2f}: " + ("broken" if r["damping_violation"] else "met")
        ch = r["chatter_share"]
        chatter = "—" if ch["median"] is None else \
            f"{100 * ch['median']:.3g} ({100 * ch['max']:.3g})"
        cost = r["compute_us_per_step"]
        flc = "—" if r["flc_win"] is None else (
            f"{_pct(r['flc_win']['win_rate'])} [{_pct(r['flc_win']['ci_holm'][0])}, "
            f"{_pct(r['flc_win']['ci_holm'][1])}]" + _flc_decision(r))
        lines.append("| " + " | ".join([
            str(r["rank"]), r["label"], _deg(r["median_rms_error_rad"]),
            "—" if ci is None else f"{_deg(ci[0])}–{_deg(ci[1])}",
            _deg(r["p90_rms_error_rad"]), f"{r['gross_failures']} / {r['diverged']}",
            f"{_pct(r['chatter_violations'])} / {_pct(r['saturation_violations'])} / "
            f"{_pct(r['speed_violations'])}", zeta,
            chatter, "—" if cost is None else f"{cost:.0f}", flc, _spread(r),
            " ".join(str(r["source"]).replace("|", "/").split())]) + " |")
    return "\n".join(lines)


TASK_COLUMNS = ("rank", "law", "position RMS / max [mm]", "orientation RMS / max [deg]",
                "default: position RMS / max [mm]", "default: orientation RMS / max [deg]")


def _rms_key(row: Mapping[str, Any] | None) -> float:
    x = None if row is None else row.get("rms_position_error_mm")
    return math.inf if x is None else float(x)


def task_rows(data: Mapping[str, Any], task: str, gains: str) -> list[dict[str, Any]]:
    """The laws on tool-space ``task`` (``data["tasks"]``, :mod:`pumactl.tasks`) with the
    ``gains`` structure's tuned parameters, best first (RMS position error at the tool; a
    diverged run last; ties by name): ``rank``, ``controller``, ``label``, ``tuned`` and
    ``default`` (the task's rows: mm, deg)."""
    from pumactl.controllers.registry import label

    laws = data["tasks"]["results"][task][gains]
    rows = [{"controller": c, "label": label(c), "tuned": r.get("tuned"),
             "default": r.get("default")} for c, r in laws.items()]
    rows.sort(key=lambda r: (_rms_key(r["tuned"]), _rms_key(r["default"]), r["controller"]))
    for i, r in enumerate(rows, 1):
        r["rank"] = i
    return rows


def _pair(row: Mapping[str, Any] | None, what: str, unit: str) -> str:
    if row is None:
        return "—"
    rms, mx = row.get(f"rms_{what}_error_{unit}"), row.get(f"max_{what}_error_{unit}")
    if rms is None or mx is None:
        return "diverged"
    return f"{rms:.3g} / {mx:.3g}"


def task_markdown(data: Mapping[str, Any], task: str, gains: str) -> str:
    """:func:`task_rows` as a Markdown pipe table."""
    lines = ["| " + " | ".join(TASK_COLUMNS) + " |", "|" + "---|" * len(TASK_COLUMNS)]
    for r in task_rows(data, task, gains):
        lines.append("| " + " | ".join([
            str(r["rank"]), r["label"], _pair(r["tuned"], "position", "mm"),
            _pair(r["tuned"], "orientation", "deg"), _pair(r["default"], "position", "mm"),
            _pair(r["default"], "orientation", "deg")]) + " |")
    return "\n".join(lines)


def _task_sections(data: Mapping[str, Any]) -> list[Section]:
    """One section per tool-space task and gain structure of a study run with tasks."""
    tasks = data.get("tasks")
    if not tasks:
        return []
    s = tasks["settings"]
    pay = s["payload"]
    out = []
    for task, by_g in tasks["results"].items():
        note = (f"The tool (flange) on {task}, {s['hardware']} hardware"
                + (f"; a {pay['mass_kg']:g} kg payload held {pay['held']}, unknown to the "
                   "laws" if task == pay["task"] else "") + ".")
        for g in by_g:
            out.append(Section(f"{task}, {g} gains", paragraph(note)
                               + markdown_table(task_markdown(data, task, g)),
                               anchor=f"task-{task}-{g}"))
    return out


def write_leaderboard(out_dir: str | Path, data: Mapping[str, Any],
                      info: dict[str, str] | None = None) -> Path:
    """Write ``out_dir/leaderboard.html`` (one ranked table per gain structure) and return
    its path."""
    s = data["settings"]
    quick = bool(s.get("quick"))
    title = ("pumactl leaderboard (smoke run, --quick): not a result" if quick else
             "pumactl leaderboard: tuned laws on held-out scenarios")
    lead = (f"{s['test_size']} held-out scenarios, {s['hardware']} hardware, training set "
            f"{s['train']}, budget {s['budget_rule']}; laws ranked by their held-out median "
            "RMS error of the tuned parameters. Numbers from [study.json](study.json); the "
            "whole study: [index.md](index.md) and index.html beside it.")
    if quick:
        lead = ("**Smoke run** (`pumactl study --quick`): far too small a budget for these "
                "numbers to mean anything. " + lead)
    sections = []
    for g in s["gains"]:
        fc = data["structures"][g].get("flc_beats_all_in")
        body = markdown_table(leaderboard_markdown(data, g))
        if fc is not None:
            body += paragraph(
                "Held-out classes in which the tuned FLC beats every other law (sign test per "
                f"class and law, Holm over {fc['family_size']} pairs, α = {fc['alpha']:g}): "
                + (", ".join(fc["classes"]) if fc["classes"] else "none") + ".")
        sections.append(Section(f"{g} gains", body, anchor=f"gains-{g}"))
    sections += _task_sections(data)
    sections.append(Section("Columns", paragraph(
        "Median and p90 of the per-scenario RMS error (all joints) [deg]; the median's 95 % "
        "interval is distribution-free (order statistics, SciPy's `quantile_test`); gross: RMS"
        " > 1°, diverged runs count as ∞. Chatter / saturation / speed: share of the test runs"
        " breaking the training bounds (speed: joint speeds above the puma profile's limits in"
        " more than 1 % of the samples). ζ bound: damping ratio of the closed loop on the "
        "nominal plant, linearised numerically at three points of the move (the law's own "
        "states included), a property of the parameter set, the same rule for every law. "
        "Chatter: each run's worst joint's torque chatter as a share of that joint's torque "
        "limit, median (max) over the test runs. Compute: steady-state wall time per control "
        "step of a serial 1.5 s nominal run on puma hardware (plant step, hardware model, the "
        "law's step, logging), measured on the machine the study ran on. FLC wins: share of "
        "test scenarios in which the FLC's error is smaller by more than the tie margin "
        "(within it: a tie, one half), a run that breaks a training constraint losing, with "
        "the Holm-adjusted interval of the study's pairwise family and the decision "
        "(equivalent: two one-sided tests within the margin, Holm). Median over the tunes: the"
        " held-out median's range over the law's tunes from different seeds.")))
    return write_report(out_dir, title, sections, lead=lead, info=info,
                        filename=LEADERBOARD_FILE)
