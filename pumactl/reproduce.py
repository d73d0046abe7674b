"""Regenerate everything the paper shows, into one directory with an ``index.md``.

What is produced (file names are stable; ``index.md`` links them all):

* Figs 11–13: joint-5 tracking of PD-CTC, PID-CTC and FLC without disturbance;
* Figs 15–17: the same with the constant disturbance ``tau_d``;
* Figs 18–20: the same with the 6 kg payload;
* Figs 21–23: the errors of all joints under the disturbance;
* Figs 7, 8, 10: the membership functions of ``e``, ``Δe`` and ``u``;
* Table 1: the rule table (PNG and Markdown); the FLC control surface;
* Fig. 14: the disturbance-vector computation beside the paper's numbers;
* the metrics table (CSV, JSON, Markdown) and a bar chart; comparison figures per scenario;
* a one-paragraph verdict on the paper's claim, computed from the metrics;
* one side-by-side comparison video of the three controllers (optional).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pumactl import params, replay
from pumactl.config import DEFAULT_DURATION_S, DEFAULT_HOLD_S
from pumactl.controllers import fuzzy
from pumactl.controllers.registry import PAPER_CONTROLLERS, get_controller
from pumactl.controllers.registry import label as _label
from pumactl.dynamics import paper_disturbance_computation
from pumactl.hardware import get_hardware
from pumactl.io import atomic_write_text, prepare_output_dir
from pumactl.matrix import MATRIX_FILES, rows_to_markdown, write_matrix
from pumactl.report_html import (
    Section,
    figure,
    figure_grid,
    file_links,
    markdown_document,
    markdown_table,
    paragraph,
    provenance,
    write_report,
)
from pumactl.report_html import video as video_block
from pumactl.scenarios import PAPER_SCENARIOS
from pumactl.sim.serial import simulate

DEG = 180.0 / math.pi
CONTROLLERS = PAPER_CONTROLLERS
FIGURES = {  # (scenario, kind) -> paper figure numbers, one per controller
    ("nominal", "q5"): (11, 12, 13),
    ("disturbance", "q5"): (15, 16, 17),
    ("payload", "q5"): (18, 19, 20),
    ("disturbance", "errors"): (21, 22, 23),
}
VIDEO_SCENARIO = "disturbance+payload"


def output_names(video: bool = True) -> list[str]:
    """Every file :func:`reproduce` writes (checked before anything is written)."""
    names = ["index.md", "index.html", "verdict.md", "fig14_disturbance.md", "table1_rules.md",
             "table1_rules.png", "fig07_mf_error.png", "fig08_mf_change_of_error.png",
             "fig10_mf_output.png", "flc_surface.png", "flc_surface_slices.png",
             *MATRIX_FILES]
    for (scen, kind), numbers in FIGURES.items():
        for c, n in zip(CONTROLLERS, numbers, strict=True):
            names.append(f"fig{n}_{kind}_{c}_{scen}.png")
    names += [f"compare_q5_{s}.png" for s in PAPER_SCENARIOS]
    if video:
        names.append(f"compare_{VIDEO_SCENARIO}.mp4")
    names += replay.OUTPUT_NAMES
    return names


def reproduce(
    out_dir: str | Path,
    *,
    duration_s: float = DEFAULT_DURATION_S,
    hold_s: float = DEFAULT_HOLD_S,
    hardware: Any = None,
    controller_params: Mapping[str, Mapping[str, Any]] | None = None,
    extra: Sequence[str] = (),
    video: bool = True,
    video_size: tuple[int, int] = (480, 640),
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
    command: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Run the paper's 3 controllers × 4 scenarios and write every figure, table and video.

    Args:
        out_dir: output directory (created; existing files are refused unless
            ``overwrite``).
        duration_s, hold_s: the move and hold [s] (the paper: 5 s move).
        hardware: the hardware profile of every run (default ``ideal``, the paper's).
        extra: further controllers (registry names or ``package.module:ClassName``) run in
            the same scenarios and drawn in the comparison figures and the results table
            beside the paper's three (the paper's figures and the verdict stay the paper's).
        controller_params: per controller (``pd``, ``pid``, ``flc``), parameters replacing the
            defaults (e.g. from ``pumactl tune``); default none.
        video: also render the side-by-side comparison video (the slowest part).
        video_size: (width, height) of each video panel [px], even numbers. Default 480 ×
            640, portrait: the arm's motion is taller than wide, so in a 640 × 480 panel it
            filled the height and a third of the width; the same pixels in portrait draw it
            about a third larger.
        overwrite: replace existing output files.
        progress: called with a short message before each stage.
        command: the command line for the provenance of ``index.html`` (default
            ``sys.argv``).

    Returns:
        ``{"out": Path, "rows": [...], "verdict": str, "files": [...]}``.
    """
    from pumactl import plots  # matplotlib: imported when figures are drawn (~0.4 s)

    say = progress or (lambda msg: None)
    out = prepare_output_dir(out_dir, output_names(video), overwrite=overwrite)

    extra = [get_controller(c).name for c in extra if get_controller(c).name not in CONTROLLERS]
    everyone = [*CONTROLLERS, *dict.fromkeys(extra)]
    results: dict[tuple[str, str], Any] = {}
    job = None
    # the video's scenario first, so that its worker processes render while the other runs
    # are simulated and the figures drawn
    for s in sorted(PAPER_SCENARIOS, key=lambda name: name != VIDEO_SCENARIO):
        for c in everyone:
            say(f"simulating {_label(c)} in {s}")
            results[(c, s)] = simulate(c, s, duration_s=duration_s, hold_s=hold_s,
                                       hardware=hardware, gains=(controller_params or {}).get(c))
        if video and s == VIDEO_SCENARIO:
            say("rendering the comparison video in the background (the slowest step)")
            from pumactl.render import VideoOptions, start_comparison_video  # needs OpenGL

            job = start_comparison_video(
                out / f"compare_{VIDEO_SCENARIO}.mp4",
                [results[(c, VIDEO_SCENARIO)] for c in CONTROLLERS],
                VideoOptions(width=video_size[0], height=video_size[1],
                             # half the software-GL cost: reproduce near 25 s on 2 cores
                             antialias=False,
                             # joint 5's sag (the FLC's large error) shows in the close-up
                             inset="wrist"),
                overwrite=True, progress=True,
            )  # a failure before job.wait() cancels it at exit (workers stopped, files gone)

    say("writing figures")
    for (scen, kind), numbers in FIGURES.items():
        for c, n in zip(CONTROLLERS, numbers, strict=True):
            path = out / f"fig{n}_{kind}_{c}_{scen}.png"
            if kind == "q5":
                plots.plot_joint_tracking(results[(c, scen)], path, joint=4, overwrite=True)
            else:
                plots.plot_errors(results[(c, scen)], path, overwrite=True)
    for s in PAPER_SCENARIOS:
        plots.plot_comparison([results[(c, s)] for c in everyone],
                              out / f"compare_q5_{s}.png", joint=4, overwrite=True)

    universe, mfs = fuzzy.membership_functions()
    flc_run = results[("flc", "nominal")]
    flc_params = {**flc_run.params, **flc_run.extra.get("law_info", {})}
    for name, title, xlabel, key, unit in (
        ("fig07_mf_error.png", "Membership functions of the error e (Fig. 7)",
         "normalised error e / S_e", "e_scale", "deg"),
        ("fig08_mf_change_of_error.png",
         "Membership functions of the change of error Δe (Fig. 8)",
         "normalised change of error Δe / S_Δe", "de_scale", "deg/s"),
        ("fig10_mf_output.png", "Membership functions of the output u (Fig. 10)",
         "normalised output u / S_u", "u_scale", "deg/s²"),
    ):
        scale = float(flc_params[key][0]) * DEG
        plots.plot_membership_functions(universe, mfs, out / name, title, xlabel,
                                        scale=scale, unit=unit, overwrite=True,
                                        top_label=f"physical value, every joint [{unit}]")
    plots.plot_rule_table(fuzzy.PAPER_RULE_TABLE, out / "table1_rules.png", overwrite=True)
    grid = np.linspace(-1.0, 1.0, 81)
    plots.plot_control_surface(grid, grid, fuzzy.control_surface(grid, grid),
                               out / "flc_surface.png",
                               "FLC control surface, paper rule base (normalised)",
                               units=("", "", ""), overwrite=True)
    plot_flc_slices(out / "flc_surface_slices.png")
    atomic_write_text(out / "table1_rules.md",
                      "# Table 1: rule base\n\nRows: error e; columns: change of error Δe. "
                      "Blank cells of the published table are filled with the row's "
                      "label.\n\n" + plots.rule_table_markdown(fuzzy.PAPER_RULE_TABLE))

    say("computing the disturbance vector (Fig. 14)")
    atomic_write_text(out / "fig14_disturbance.md", disturbance_markdown())

    say("recording the 3D replay")
    replay.write_replay(out, [results[(c, s)] for s in PAPER_SCENARIOS for c in everyone],
                        scenario=VIDEO_SCENARIO)
    rows = [results[(c, s)].report() for s in PAPER_SCENARIOS for c in everyone]
    write_matrix(rows, out, overwrite=True)
    note = _settings_note(hardware, controller_params)
    text = verdict(rows, note=note)
    atomic_write_text(out / "verdict.md", "# Verdict on the paper's claim\n\n" + text + "\n")

    if job is not None:
        say("finishing the comparison video")
        job.wait()
    atomic_write_text(out / "index.md", index_markdown(rows, text, duration_s, hold_s, video,
                                                       flc_params))
    reproduce_report(out, rows, text, duration_s=duration_s, hold_s=hold_s,
                     video_file=f"compare_{VIDEO_SCENARIO}.mp4" if video else None,
                     flc_params=flc_params, command=command)
    return {"out": out, "rows": rows, "verdict": text, "files": output_names(video)}


def surface_slices(n: int = 201, rule_table: Any = None,
                   ) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """The FLC surface ``f`` (default: the paper's rule table) along four slices against the
    linear law ``f_x·x + f_y·y`` with its slopes at the origin (normalised units).

    Returns:
        ``(s, {name: (f, linear)})`` with ``s`` in [0, 1]: along e (Δe = 0), along Δe
        (e = 0), along the diagonal ``e = Δe`` (same sign) and along ``e = −Δe``.
    """
    table = fuzzy.PAPER_RULE_TABLE if rule_table is None else rule_table
    s = np.linspace(0.0, 1.0, n)
    engine = fuzzy.FuzzyEngine(table, fuzzy.N_POINTS, n_joints=n)
    fx, fy = fuzzy.surface_slopes(fuzzy.FuzzyEngine(table))
    out = {}
    for name, (ax, ay) in (("along e: (e, Δe) = (s, 0)", (1.0, 0.0)),
                           ("along Δe: (e, Δe) = (0, s)", (0.0, 1.0)),
                           ("diagonal: (e, Δe) = (s, s)", (1.0, 1.0)),
                           ("anti-diagonal: (e, Δe) = (s, −s)", (1.0, -1.0))):
        x, y = ax * s, ay * s
        out[name] = (engine.evaluate(x, y).copy(), fx * x + fy * y)
    return s, out


def plot_flc_slices(path: Path, rule_table: Any = None, rules_name: str = "paper") -> Path:
    """Figure: :func:`surface_slices` (the paper's FLC is PD-like only along the axes)."""
    from pumactl import plots  # matplotlib: imported when figures are drawn (~0.4 s)

    s, slices = surface_slices(rule_table=rule_table)
    return plots.plot_surface_slices(
        s, slices, path, f"FLC surface ({rules_name} rule table) along slices, against PD "
        "with the same slopes at zero error", overwrite=True)


def disturbance_markdown() -> str:
    """Fig. 14 recomputed: 10 % of the signed peak torque per joint over jtraj(0, qf, 11)."""
    comp = paper_disturbance_computation()
    lines = [
        "# Fig. 14: the disturbance vector",
        "",
        "`[q, qd, qdd] = jtraj(zeros(6), qf, 11)` in normalised time (the paper's "
        "`length(t)` = 11 samples), `Q = p560m.rne(q, qd, qdd)` (rigid body plus reflected "
        "motor inertia, no friction, no payload), computed by `pumactl.dynamics` and checked "
        "against MuJoCo's `mj_inverse` in the tests. `tau_d` is 10 % of the signed "
        "largest-magnitude torque of each joint.",
        "",
        "| joint | peak torque [N·m] | at sample | 10 % [N·m] | paper [N·m] | difference [N·m] |",
        "|---|---|---|---|---|---|",
    ]
    for j in range(6):
        ours = comp.disturbance_nm[j]
        paper = params.PAPER_DISTURBANCE_NM[j]
        lines.append(f"| j{j + 1} | {comp.peak_nm[j]:.4f} | {int(comp.peak_index[j])} | "
                     f"{ours:.4f} | {paper:g} | {ours - paper:+.4f} |")
    lines += ["", "All six agree within 0.01 N·m (the paper appears to truncate rather "
              "than round: 10 % of joint 2's peak is −9.8796)."]
    return "\n".join(lines) + "\n"


def _settings_note(hardware: Any, controller_params: Mapping[str, Any] | None) -> str:
    """What differs from the paper's default run, for the verdict's first sentence."""
    bits = []
    hw = get_hardware(hardware)
    if not hw.is_ideal:
        bits.append(f"on the {hw.name} hardware profile")
    given = {c: p for c, p in (controller_params or {}).items() if p}
    if given:
        bits.append("with the parameters given for " + ", ".join(sorted(given))
                    + " (not the defaults below)")
    return " ".join(bits)


TIE_RELATIVE: float = 0.005
"""RMS errors within this fraction of each other are a tie in :func:`verdict` (a very short
move leaves every controller at round-off, where "1× the better CTC" meant nothing)."""


def verdict(rows: list[dict[str, Any]], note: str = "") -> str:
    """One paragraph: does the FLC beat both CTCs under disturbance and under load?

    Args:
        rows: the matrix rows (``controller``, ``scenario``, ``overall``, ``metrics``).
        note: what differs from the default run (hardware, parameters), said up front.
    """
    by = {(r["controller"], r["scenario"]): r for r in rows}

    def rms(c: str, s: str, joint: int | None = None) -> float:
        r = by[(c, s)]
        v = r["overall"]["rms_error_rad"] if joint is None else r["metrics"]["rms_error_rad"][joint]
        return float(v) * DEG

    parts = []
    wins = []
    ties = []
    for s, what in (("disturbance", "the constant disturbance"), ("payload", "the 6 kg load"),
                    ("disturbance+payload", "both together")):
        f, pd, pid = rms("flc", s), rms("pd", s), rms("pid", s)
        best = min(pd, pid)
        tie = abs(f - best) <= TIE_RELATIVE * max(f, best)
        win = f < best and not tie
        wins.append(win)
        ties.append(tie)
        outcome = ("better than both" if win else
                   f"within {TIE_RELATIVE:.1%} of the better CTC (a tie)" if tie else
                   f"{f / best:.2g}× the better CTC")
        parts.append(
            f"under {what} the FLC's RMS error over all joints is {f:.3g}° against "
            f"{pd:.3g}° (PD-CTC) and {pid:.3g}° (PID-CTC) — " + outcome
        )
    pd5, pid5, f5 = (rms(c, "payload", 4) for c in CONTROLLERS)
    softening = _large_error_gain_ratio()
    claim = ("holds" if all(wins[:2]) else "holds only in part" if any(wins) else
             "cannot be judged: the three controllers tie" if all(ties) else "does not hold")
    lead = f"Run {note}. " if note else ""
    return lead + (
        f"With the default gains (PD/PID: Kp = 100 s⁻², Kv = 20 s⁻¹, Ki = 200 s⁻³; FLC scaled "
        f"so that its slopes at zero error equal Kp and Kv), the paper's claim that the FLC "
        f"beats both computed-torque controllers under disturbance and load **{claim}** in "
        f"this reproduction: " + "; ".join(parts) + f". On joint 5, which the paper singles "
        f"out for the load case, the RMS errors are {f5:.3g}° (FLC), {pd5:.3g}° (PD-CTC) and "
        f"{pid5:.3g}° (PID-CTC). Why: with its slopes matched to Kp and Kv at zero error, the "
        f"paper's rule base makes the fuzzy law softer than the PD law at larger errors "
        f"(its secant gain u/e at a third of the error universe is {softening:.2f}× Kp), and "
        f"it has no integral action, so it rejects constant torques less well than PD-CTC "
        f"and much less well than PID-CTC. Without disturbance all three track within "
        f"{max(rms(c, 'nominal') for c in CONTROLLERS):.2g}° RMS. The paper gives no gains, "
        f"universes or error numbers, so these figures depend on our documented choices; "
        f"`pumactl sweep` shows how they move with gains, payload and disturbance."
    )


def _large_error_gain_ratio(x: float = 1.0 / 3.0) -> float:
    """``(f(x, 0)/x) / f_x``: the fuzzy surface's secant gain at ``x`` over its slope at 0."""
    engine = fuzzy.FuzzyEngine(fuzzy.PAPER_RULE_TABLE)
    fx, _ = fuzzy.surface_slopes(engine)
    value = engine.evaluate(np.full(6, x), np.zeros(6))[0]
    return float(value / x / fx)


def index_markdown(rows: list[dict[str, Any]], verdict_text: str, duration_s: float,
                   hold_s: float, video: bool, flc_params: dict[str, Any]) -> str:
    """The index page linking every output."""
    lines = [
        "# pumactl: reproduction of *Fuzzy logic controller design for PUMA 560 robot "
        "manipulator*",
        "",
        f"Move `q = 0 → qf = [90, −90, 90, 45, 66, 15]°` along `jtraj` in {duration_s:g} s, "
        f"then hold {hold_s:g} s; physics and control at 1 kHz; friction-free plant (`p560m`). "
        "Errors are `e = q_d − q`.",
        "",
        "The same as a page for a browser, with the video playing in it: "
        "[index.html](index.html).",
        "",
        "## Verdict",
        "",
        verdict_text,
        "",
        "## Metrics",
        "",
        rows_to_markdown(rows),
        "Files: [results.csv](results.csv), [results.json](results.json), "
        "[results.md](results.md).",
        "",
        "![RMS error bars](rms_error_bars.png)",
        "",
        "## Figures",
        "",
    ]
    titles = {("nominal", "q5"): "joint-5 tracking without disturbance",
              ("disturbance", "q5"): "joint-5 tracking with disturbance",
              ("payload", "q5"): "joint-5 tracking with the 6 kg payload",
              ("disturbance", "errors"): "errors of all joints with disturbance"}
    for (scen, kind), numbers in FIGURES.items():
        links = ", ".join(f"[Fig. {n} ({_label(c)})](fig{n}_{kind}_{c}_{scen}.png)"
                          for c, n in zip(CONTROLLERS, numbers, strict=True))
        lines.append(f"- {titles[(scen, kind)].capitalize()}: {links}")
    lines += [
        "- Membership functions: [Fig. 7 (e)](fig07_mf_error.png), "
        "[Fig. 8 (Δe)](fig08_mf_change_of_error.png), [Fig. 10 (u)](fig10_mf_output.png)",
        "- Rule base: [Table 1](table1_rules.md) ([picture](table1_rules.png)); "
        "[control surface](flc_surface.png); [surface slices against PD]"
        "(flc_surface_slices.png) (PD-like along the axes only: along e = Δe it gives about "
        "half a PD's push)",
        "- [Fig. 14: the disturbance vector](fig14_disturbance.md)",
        "- Three controllers on one figure: "
        + ", ".join(f"[{s}](compare_q5_{s}.png)" for s in PAPER_SCENARIOS),
    ]
    if video:
        lines.append(f"- Video: [PD-CTC, PID-CTC and FLC in {VIDEO_SCENARIO}]"
                     f"(compare_{VIDEO_SCENARIO}.mp4) (H.264 MP4; the translucent arm is the "
                     "reference pose; the close-up follows the wrist)")
    lines.append("- 3D replay of every run (turn, zoom, scrub in time): [index.html](index.html)")
    lines += ["", "## FLC scaling used", "",
              f"- S_e = {flc_params['e_scale'][0]:.4g} rad, "
              f"S_Δe = {flc_params['de_scale'][0]:.4g} rad/s, "
              f"S_u = {flc_params['u_scale'][0]:.4g} rad/s² (all joints)",
              f"- small-signal slopes: ∂u/∂e = {flc_params['Kp_equivalent_per_s2'][0]:.4g} "
              f"s⁻², ∂u/∂ė = {flc_params['Kv_equivalent_per_s'][0]:.4g} s⁻¹", ""]
    return "\n".join(lines)


STUDY_SUBFOLDER = "study"
"""A study run into this subfolder of reproduce's folder (``pumactl study --out OUT/study``)
is linked from reproduce's ``index.html`` (its leaderboard and its page) when the report is
written after it."""


def reproduce_report(out: Path, rows: list[dict[str, Any]], verdict_text: str, *,
                     duration_s: float, hold_s: float, video_file: str | None,
                     flc_params: dict[str, Any], info: dict[str, str] | None = None,
                     command: Sequence[str] | None = None) -> Path:
    """``index.html`` of :func:`reproduce` (same content as ``index.md``)."""
    titles = {("nominal", "q5"): "joint 5 without disturbance",
              ("disturbance", "q5"): "joint 5 with the disturbance",
              ("payload", "q5"): "joint 5 with the 6 kg payload",
              ("disturbance", "errors"): "errors of all joints with the disturbance"}
    sections = [
        Section("Verdict", paragraph(verdict_text, "verdict")),
        Section("Metrics", markdown_table(rows_to_markdown(rows))
                + paragraph("Errors are `e = q_d − q`, in degrees in this table; the CSV and "
                            "JSON files carry radians.")
                + file_links(["results.csv", "results.json", "results.md"])
                + figure("rms_error_bars.png", "RMS error per controller and scenario",
                         wide=True)),
    ]
    sections.append(Section("Replay in 3D", replay.replay_html(
        "Every run of this report, one scenario at a time: drag to turn the view, scroll to "
        "zoom, play or move the time slider. The solid arm is the plant, the translucent "
        "cyan arm the reference pose, the gold box the payload; the table gives "
        "e = q_d − q per joint at the slider's time.")))
    if video_file:
        sections.append(Section("Video", video_block(
            video_file, f"PD-CTC, PID-CTC and FLC side by side in {VIDEO_SCENARIO}: the "
            "solid arm is the plant, the translucent cyan arm the reference pose, the gold "
            "box the payload; the close-up at the top right follows the wrist, where "
            "joint 5's error shows")))
    sections.append(Section("Three controllers on one figure", figure_grid(
        [(f"compare_q5_{s}.png", f"joint 5, {s}") for s in PAPER_SCENARIOS])))
    figs = []
    for (scen, kind), numbers in FIGURES.items():
        for c, n in zip(CONTROLLERS, numbers, strict=True):
            figs.append((f"fig{n}_{kind}_{c}_{scen}.png",
                         f"Fig. {n}: {_label(c)}, {titles[(scen, kind)]}"))
    sections.append(Section("The paper's figures", figure_grid(figs)))
    sections.append(Section("The fuzzy controller", figure_grid([
        ("fig07_mf_error.png", "Fig. 7: membership functions of e"),
        ("fig08_mf_change_of_error.png", "Fig. 8: membership functions of Δe"),
        ("fig10_mf_output.png", "Fig. 10: membership functions of u"),
        ("table1_rules.png", "Table 1: the rule base"),
        ("flc_surface.png", "the control surface (normalised)"),
        ("flc_surface_slices.png", "the surface along slices, against PD with the same "
                                   "slopes at zero error"),
    ]) + markdown_document((out / "table1_rules.md").read_text())
        + paragraph(
            f"Scaling used: S_e = {flc_params['e_scale'][0]:.4g} rad, "
            f"S_Δe = {flc_params['de_scale'][0]:.4g} rad/s, "
            f"S_u = {flc_params['u_scale'][0]:.4g} rad/s² (all joints); "
            f"small-signal slopes ∂u/∂e = {flc_params['Kp_equivalent_per_s2'][0]:.4g} s⁻², "
            f"∂u/∂ė = {flc_params['Kv_equivalent_per_s'][0]:.4g} s⁻¹.")))
    sections.append(Section("Fig. 14: the disturbance vector",
                            markdown_document((out / "fig14_disturbance.md").read_text())))
    from pumactl.leaderboard import LEADERBOARD_FILE

    if (out / STUDY_SUBFOLDER / LEADERBOARD_FILE).is_file():
        sections.append(Section("The study's leaderboard", paragraph(
            f"Every law tuned alike and ranked on held-out scenarios: [the leaderboard]"
            f"({STUDY_SUBFOLDER}/{LEADERBOARD_FILE}) of the study in "
            f"[{STUDY_SUBFOLDER}/]({STUDY_SUBFOLDER}/index.html).")))
    lead = (f"Move `q = 0 → qf = [90, −90, 90, 45, 66, 15]°` along `jtraj` in {duration_s:g} "
            f"s, then hold {hold_s:g} s; physics and control at 1 kHz; friction-free plant "
            "(`p560m`). The same content as [index.md](index.md).")
    return write_report(out, "pumactl: reproduction of “Fuzzy logic controller design for "
                        "PUMA 560 robot manipulator”", sections, lead=lead,
                        info=provenance(command) if info is None else info)
