"""The reproduction's verdict on constructed metric tables, and what its figures plot.

The figures are checked on the plotted data (the lines of the matplotlib axes as drawn when
each file is saved), not on pixels.
"""

from __future__ import annotations

import math
import re

import matplotlib.figure
import numpy as np
import pytest

from pumactl import reproduce as rp
from pumactl.scenarios import PAPER_SCENARIOS
from pumactl.simulate import simulate

DEG = 180.0 / math.pi


def _rows(table: dict[str, tuple[float, float, float]], q5: tuple[float, float, float]
          = (9.0, 8.0, 7.0)) -> list[dict]:
    """Metric rows from RMS errors in degrees: {scenario: (pd, pid, flc)}; joint 5 in payload
    gets ``q5``; the other joints carry the overall value."""
    rows = []
    for s, values in table.items():
        for c, v in zip(("pd", "pid", "flc"), values, strict=True):
            per = [v / DEG] * 6
            if s == "payload":
                per[4] = q5[("pd", "pid", "flc").index(c)] / DEG
            rows.append({"controller": c, "scenario": s,
                         "overall": {"rms_error_rad": v / DEG},
                         "metrics": {"rms_error_rad": per}})
    return rows


def _table(dist, load, both, nominal=(0.001, 0.0006, 0.002)):
    return {"nominal": nominal, "disturbance": dist, "payload": load,
            "disturbance+payload": both}


def _claim(text: str) -> str:
    return re.search(r"\*\*(.*?)\*\*", text).group(1)


def test_flc_better_than_both_ctcs_under_disturbance_and_load_holds():
    text = rp.verdict(_rows(_table((0.5, 0.3, 0.2), (5.0, 1.0, 0.5), (6.0, 2.0, 1.0))))
    assert _claim(text) == "holds"
    assert text.count("better than both") == 3
    assert ("under the constant disturbance the FLC's RMS error over all joints is 0.2° "
            "against 0.5° (PD-CTC) and 0.3° (PID-CTC) — better than both") in text
    assert "under the 6 kg load the FLC's RMS error over all joints is 0.5° against 5° " \
        "(PD-CTC) and 1° (PID-CTC)" in text
    assert "On joint 5, which the paper singles out for the load case, the RMS errors are " \
        "7° (FLC), 9° (PD-CTC) and 8° (PID-CTC)." in text
    assert "Without disturbance all three track within 0.002° RMS." in text


def test_the_claim_is_about_disturbance_and_load_the_combined_case_does_not_decide_it():
    text = rp.verdict(_rows(_table((0.5, 0.3, 0.2), (5.0, 1.0, 0.5), (6.0, 2.0, 4.0))))
    assert _claim(text) == "holds"
    assert "both together the FLC's RMS error over all joints is 4° against 6° (PD-CTC) " \
        "and 2° (PID-CTC) — 2× the better CTC" in text


def test_flc_worse_than_the_better_ctc_everywhere_does_not_hold():
    text = rp.verdict(_rows(_table((0.52, 0.11, 0.57), (5.8, 0.81, 9.4), (5.6, 0.8, 9.2))))
    assert _claim(text) == "does not hold"
    assert "better than both" not in text
    assert "0.57° against 0.52° (PD-CTC) and 0.11° (PID-CTC) — 5.2× the better CTC" in text
    assert "9.4° against 5.8° (PD-CTC) and 0.81° (PID-CTC) — 12× the better CTC" in text


def test_a_tie_with_the_better_ctc_is_not_a_win():
    # within 0.5 % of the better CTC is a tie (reproduce.TIE_RELATIVE)
    assert rp.TIE_RELATIVE == 0.005
    text = rp.verdict(_rows(_table((0.5, 0.3, 0.3), (5.0, 1.0, 1.004), (6.0, 2.0, 1.995))))
    assert _claim(text) == "cannot be judged: the three controllers tie"
    assert "better than both" not in text
    assert text.count("— within 0.5% of the better CTC (a tie)") == 3
    # 1 % better or worse is no longer a tie
    text = rp.verdict(_rows(_table((0.5, 0.3, 0.303), (5.0, 1.0, 0.99), (6.0, 2.0, 2.0))))
    assert _claim(text) == "holds only in part"
    assert "0.303° against 0.5° (PD-CTC) and 0.3° (PID-CTC) — 1× the better CTC" in text
    assert text.count("better than both") == 1 and text.count("(a tie)") == 1


def test_a_win_in_only_one_case_holds_only_in_part():
    text = rp.verdict(_rows(_table((0.5, 0.3, 0.2), (5.0, 1.0, 3.0), (6.0, 2.0, 3.0))))
    assert _claim(text) == "holds only in part"
    assert text.count("better than both") == 1
    # a win only in the combined case is also "in part"
    text = rp.verdict(_rows(_table((0.5, 0.3, 0.4), (5.0, 1.0, 3.0), (6.0, 2.0, 1.0))))
    assert _claim(text) == "holds only in part"
    # beating one CTC but not the other is not a win
    text = rp.verdict(_rows(_table((0.5, 0.3, 0.4), (5.0, 1.0, 3.0), (6.0, 2.0, 3.0))))
    assert _claim(text) == "does not hold"


def test_the_verdict_quotes_the_rule_bases_large_error_softening():
    text = rp.verdict(_rows(_table((0.5, 0.3, 0.2), (5.0, 1.0, 0.5), (6.0, 2.0, 1.0))))
    ratio = rp._large_error_gain_ratio()
    assert f"is {ratio:.2f}× Kp" in text
    # the paper's rule base is softer than PD at a third of the universe (README: 0.66·Kp)
    assert ratio == pytest.approx(0.66, abs=0.005)


def test_paper_figure_numbers_are_the_papers():
    assert rp.FIGURES == {
        ("nominal", "q5"): (11, 12, 13),
        ("disturbance", "q5"): (15, 16, 17),
        ("payload", "q5"): (18, 19, 20),
        ("disturbance", "errors"): (21, 22, 23),
    }
    assert rp.CONTROLLERS == ("pd", "pid", "flc")


SHORT = {"duration_s": 0.3, "hold_s": 0.1}


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    """Run a short reproduction, keeping every saved figure's lines: {file stem: axes}."""
    saved: dict[str, list] = {}
    real = matplotlib.figure.Figure.savefig

    def spy(self, fname, *args, **kwargs):
        # atomic_path names the temporary ".<stem>.<random>.partial<suffix>"
        stem = str(fname).rsplit("/", 1)[-1].lstrip(".").split(".")[0]
        saved[stem] = [[(np.asarray(line.get_xdata(), float),
                         np.asarray(line.get_ydata(), float), line.get_label())
                        for line in ax.get_lines()] for ax in self.axes]
        return real(self, fname, *args, **kwargs)

    mp = pytest.MonkeyPatch()
    mp.setattr(matplotlib.figure.Figure, "savefig", spy)
    try:
        out = tmp_path_factory.mktemp("paper")
        result = rp.reproduce(out, video=False, **SHORT)
    finally:
        mp.undo()
    runs = {(c, s): simulate(c, s, **SHORT) for s in PAPER_SCENARIOS for c in rp.CONTROLLERS}
    return saved, runs, result


def _curves(axes_lines, n):
    """The lines of an axes that are data (one point per sample), not markers."""
    return [(x, y, lab) for x, y, lab in axes_lines if len(y) == n]


def test_paper_tracking_figures_plot_joint_5_of_the_right_run(drawn):
    saved, runs, _ = drawn
    for (scen, kind), numbers in rp.FIGURES.items():
        if kind != "q5":
            continue
        for c, n in zip(rp.CONTROLLERS, numbers, strict=True):
            r = runs[(c, scen)]
            top, bottom = saved[f"fig{n}_q5_{c}_{scen}"]
            lines = _curves(top, len(r.time_s))
            assert len(lines) == 2, (n, [lab for _, _, lab in top])
            np.testing.assert_array_equal(lines[0][0], r.time_s)
            np.testing.assert_allclose(lines[0][1], np.degrees(r.q[:, 4]), rtol=1e-12)
            np.testing.assert_allclose(lines[1][1], np.degrees(r.q_d[:, 4]), rtol=1e-12)
            # the error panel is joint 5's e, in whatever unit it chose: proportional to it
            (_, e_plot, _), = _curves(bottom, len(r.time_s))
            e5 = np.degrees(r.q_d[:, 4] - r.q[:, 4])
            scale = np.max(np.abs(e_plot)) / np.max(np.abs(e5))
            np.testing.assert_allclose(e_plot, e5 * scale, rtol=1e-9, atol=1e-12)


def test_comparison_figures_plot_joint_5_of_each_controller(drawn):
    saved, runs, _ = drawn
    for s in PAPER_SCENARIOS:
        top = saved[f"compare_q5_{s}"][0]
        n = len(runs[("pd", s)].time_s)
        lines = _curves(top, n)
        plotted = [y for _, y, _ in lines]
        for c in rp.CONTROLLERS:
            want = np.degrees(runs[(c, s)].q[:, 4])
            assert any(np.allclose(y, want, rtol=1e-12) for y in plotted), (s, c)
        ref = np.degrees(runs[("pd", s)].q_d[:, 4])
        assert any(np.array_equal(y, ref) for y in plotted), s


def test_error_figures_plot_all_six_joints(drawn):
    saved, runs, _ = drawn
    for c, n in zip(rp.CONTROLLERS, rp.FIGURES[("disturbance", "errors")], strict=True):
        r = runs[(c, "disturbance")]
        (ax,) = saved[f"fig{n}_errors_{c}_disturbance"]
        lines = _curves(ax, len(r.time_s))
        assert len(lines) == 6
        e = np.degrees(r.q_d - r.q)
        scale = np.max(np.abs(lines[0][1])) / np.max(np.abs(e[:, 0]))
        for j, (_, y, _) in enumerate(lines):
            np.testing.assert_allclose(y, e[:, j] * scale, rtol=1e-9, atol=1e-12)


def test_the_reproductions_verdict_is_computed_from_its_rows(drawn):
    _, _, result = drawn
    assert result["verdict"] == rp.verdict(result["rows"])
    assert (result["out"] / "verdict.md").read_text().endswith(result["verdict"] + "\n")


def test_a_reproduction_without_a_study_links_no_leaderboard(drawn):
    """No study in its folder: no link to one (tests/test_report_html.py's reproduction,
    whose folder holds a study, links it)."""
    _, _, result = drawn
    page = (result["out"] / "index.html").read_text(encoding="utf-8")
    refs = set(re.findall(r'(?:src|href)="([^"#][^"]*)"', page))
    assert "study/leaderboard.html" not in refs and "study/index.html" not in refs
    assert "The study's leaderboard" not in page  # nor its section
