"""pumactl.plots: every figure is written as a real PNG, never clobbers, and rejects bad input."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from pumactl import plots
from pumactl.simulate import SimResult, simulate

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
LABELS = plots.FUZZY_LABELS
TABLE = tuple(
    tuple(LABELS[min(6, max(0, i + k - 3))] for k in range(7)) for i in range(7)
)


@pytest.fixture(scope="module")
def runs() -> dict[str, SimResult]:
    """Short PD and PID runs in the disturbance scenario, a stand-in FLC result, and a PD
    run with a payload and a long hold (its legends once collided with the title)."""
    pd = simulate("pd", "disturbance", duration_s=0.5, hold_s=0.1)
    pid = simulate("pid", "disturbance", duration_s=0.5, hold_s=0.1)
    # The fuzzy law is not needed to test the drawing: relabel a run with a smaller error.
    flc = dataclasses.replace(pid, controller="flc", q=pid.q + 0.5 * (pid.q_d - pid.q))
    payload = simulate("pd", "payload", duration_s=0.5, hold_s=0.5)
    return {"pd": pd, "pid": pid, "flc": flc, "payload": payload}


@pytest.fixture(scope="module")
def mf_data() -> tuple[np.ndarray, dict[str, np.ndarray]]:
    x = np.linspace(-1.0, 1.0, 201)
    centres = np.linspace(-1.0, 1.0, 7)
    mfs = {lab: np.clip(1.0 - np.abs(x - c) / (centres[1] - centres[0]), 0.0, 1.0)
           for lab, c in zip(LABELS, centres, strict=True)}
    return x, mfs


@pytest.fixture(scope="module")
def metric_rows(runs: dict[str, SimResult]) -> list[dict]:
    rows = []
    for scale, scen in ((1.0, "disturbance"), (1e-4, "nominal")):
        for name in ("pd", "pid", "flc"):
            r = runs[name]
            m = r.metrics()
            m["metrics"] = {k: [v * scale for v in vals] for k, vals in m["metrics"].items()}
            rows.append({"controller": name, "scenario": scen, **m})
    return rows


def assert_valid_png(path: Path) -> None:
    """The file is a PNG that decodes to a non-blank RGB(A) image of a sensible size."""
    assert path.is_file()
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    assert img.shape[0] >= 400 and img.shape[1] >= 600
    assert float(np.ptp(img[..., :3])) > 0.5, "image is (nearly) one colour"


# One call per public figure function: name -> (function of (path, runs, mf_data, rows)).
FIGURES = {
    "joint_tracking": lambda p, r, m, rows, **kw: plots.plot_joint_tracking(r["pd"], p, **kw),
    "errors": lambda p, r, m, rows, **kw: plots.plot_errors(r["pid"], p, **kw),
    "errors_payload": lambda p, r, m, rows, **kw: plots.plot_errors(r["payload"], p, **kw),
    "overview": lambda p, r, m, rows, **kw: plots.plot_tracking_and_error_overview(
        r["pd"], p, **kw),
    "comparison": lambda p, r, m, rows, **kw: plots.plot_comparison(
        [r["pd"], r["pid"], r["flc"]], p, **kw),
    "membership": lambda p, r, m, rows, **kw: plots.plot_membership_functions(
        m[0], m[1], p, "Input e(t)", "normalised error e / e_max", scale=3.0, unit="deg",
        **kw),
    "rule_table": lambda p, r, m, rows, **kw: plots.plot_rule_table(TABLE, p, **kw),
    "control_surface": lambda p, r, m, rows, **kw: plots.plot_control_surface(
        np.linspace(-1, 1, 21), np.linspace(-2, 2, 15),
        np.tanh(np.add.outer(np.linspace(-1, 1, 21), 0.3 * np.linspace(-2, 2, 15))), p,
        "FLC surface", units=("", "", ""), **kw),
    "metric_bars": lambda p, r, m, rows, **kw: plots.plot_metric_bars(rows, p, **kw),
    "heatmap": lambda p, r, m, rows, **kw: plots.plot_heatmap(
        [0.0, 2.0, 6.0], [0.5, 1.0], [[1.0, 2.0, 4.0], [2.0, np.nan, 8.0]], p,
        "payload mass [kg]", "disturbance scale [-]", "PD-CTC sweep", "RMS error [deg]",
        log=True, **kw),
}


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_each_figure_is_written_as_a_valid_png(name, tmp_path, runs, mf_data, metric_rows):
    path = tmp_path / "sub" / f"{name}.png"
    out = FIGURES[name](path, runs, mf_data, metric_rows)
    assert out == path
    assert_valid_png(path)
    leftovers = [p.name for p in path.parent.iterdir() if p.name != path.name]
    assert leftovers == [], "the atomic write left a temporary file behind"


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_existing_file_is_refused_and_left_unchanged_without_overwrite(
        name, tmp_path, runs, mf_data, metric_rows):
    path = tmp_path / f"{name}.png"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match=str(path)):
        FIGURES[name](path, runs, mf_data, metric_rows)
    assert path.read_bytes() == b"precious"


def test_overwrite_true_replaces_an_existing_file(tmp_path, runs):
    path = tmp_path / "q5.png"
    path.write_bytes(b"old")
    plots.plot_joint_tracking(runs["flc"], path, overwrite=True)
    assert_valid_png(path)


def test_other_suffixes_write_that_format_and_unknown_ones_are_rejected(tmp_path, runs):
    svg = plots.plot_errors(runs["pd"], tmp_path / "e.svg")
    assert svg.read_text(encoding="utf-8").lstrip().startswith("<?xml")
    with pytest.raises(ValueError, match="path"):
        plots.plot_errors(runs["pd"], tmp_path / "e.jpgx")
    with pytest.raises(ValueError, match="path"):
        plots.plot_errors(runs["pd"], tmp_path / "noext")


@pytest.mark.parametrize("joint", [-1, 6, 4.0, True, "4"])
def test_joint_outside_0_to_5_raises_value_error_naming_joint(joint, tmp_path, runs):
    with pytest.raises(ValueError, match="joint"):
        plots.plot_joint_tracking(runs["pd"], tmp_path / "a.png", joint=joint)
    with pytest.raises(ValueError, match="joint"):
        plots.plot_comparison([runs["pd"]], tmp_path / "b.png", joint=joint)
    assert not any(tmp_path.iterdir())


def test_every_joint_index_0_to_5_is_accepted(tmp_path, runs):
    for j in range(6):
        plots.plot_joint_tracking(runs["pd"], tmp_path / f"q{j + 1}.png", joint=j)
    assert len(list(tmp_path.glob("q*.png"))) == 6


def test_empty_results_list_raises_value_error_naming_results(tmp_path):
    with pytest.raises(ValueError, match="results"):
        plots.plot_comparison([], tmp_path / "c.png")


def test_comparison_rejects_bad_error_scale_and_non_results(tmp_path, runs):
    with pytest.raises(ValueError, match="error_scale"):
        plots.plot_comparison([runs["pd"]], tmp_path / "c.png", error_scale="symlog")
    with pytest.raises(ValueError, match=r"results\[1\]"):
        plots.plot_comparison([runs["pd"], object()], tmp_path / "c.png")


def test_comparison_log_scale_and_mixed_scenarios_are_drawn(tmp_path, runs):
    nominal = dataclasses.replace(runs["pd"], scenario={"name": "nominal"},
                                  q=runs["pd"].q_d - 1e-5)
    out = plots.plot_comparison([runs["pd"], nominal, runs["flc"]], tmp_path / "c.png",
                                error_scale="log")
    assert_valid_png(out)


def test_result_without_arrays_raises_value_error_naming_result(tmp_path):
    with pytest.raises(ValueError, match="result"):
        plots.plot_errors(object(), tmp_path / "e.png")


def test_control_surface_with_mismatched_grid_shapes_raises_value_error(tmp_path):
    e, de = np.linspace(-1, 1, 5), np.linspace(-1, 1, 4)
    with pytest.raises(ValueError, match="u_grid"):
        plots.plot_control_surface(e, de, np.zeros((4, 5)), tmp_path / "s.png", "t")
    with pytest.raises(ValueError, match="e_grid"):
        plots.plot_control_surface(e[::-1], de, np.zeros((5, 4)), tmp_path / "s.png", "t")
    with pytest.raises(ValueError, match="de_grid"):
        plots.plot_control_surface(e, np.zeros((2, 2)), np.zeros((5, 4)), tmp_path / "s.png",
                                   "t")


def test_heatmap_with_mismatched_shape_or_bad_log_values_raises_value_error(tmp_path):
    x, y = [1.0, 2.0, 3.0], [0.1, 0.2]
    with pytest.raises(ValueError, match="z"):
        plots.plot_heatmap(x, y, np.ones((3, 2)), tmp_path / "h.png", "x", "y", "t", "c")
    with pytest.raises(ValueError, match="z"):
        plots.plot_heatmap(x, y, -np.ones((2, 3)), tmp_path / "h.png", "x", "y", "t", "c",
                           log=True)
    with pytest.raises(ValueError, match="cmap"):
        plots.plot_heatmap(x, y, np.ones((2, 3)), tmp_path / "h.png", "x", "y", "t", "c",
                           cmap="no-such-map")


def test_large_heatmap_is_drawn_without_annotations(tmp_path):
    x, y = np.linspace(0, 6, 30), np.linspace(0, 2, 25)
    out = plots.plot_heatmap(x, y, np.add.outer(y, x), tmp_path / "h.png", "payload [kg]",
                             "scale [-]", "PD-CTC sweep", "RMS error [deg]")
    assert_valid_png(out)


def test_unknown_metric_raises_value_error_naming_metric(tmp_path, metric_rows):
    with pytest.raises(ValueError, match="metric"):
        plots.plot_metric_bars(metric_rows, tmp_path / "m.png", metric="rms_error_deg")


def test_metric_bars_reject_empty_duplicate_and_malformed_rows(tmp_path, metric_rows):
    with pytest.raises(ValueError, match="rows"):
        plots.plot_metric_bars([], tmp_path / "m.png")
    with pytest.raises(ValueError, match="rows"):
        plots.plot_metric_bars(metric_rows + metric_rows[:1], tmp_path / "m.png")
    with pytest.raises(ValueError, match=r"rows\[0\]"):
        plots.plot_metric_bars([{"controller": "pd"}], tmp_path / "m.png")
    with pytest.raises(ValueError, match="groups"):
        plots.plot_metric_bars(metric_rows, tmp_path / "m.png", groups={"bad": [7]})


def test_metric_bars_draw_torque_metrics_on_a_linear_axis(tmp_path, metric_rows):
    rows = [r for r in metric_rows if r["scenario"] == "disturbance"]
    out = plots.plot_metric_bars(rows, tmp_path / "t.png", metric="peak_torque_nm",
                                 log=False)
    assert_valid_png(out)


def test_membership_functions_reject_mismatched_or_out_of_range_curves(tmp_path, mf_data):
    x, mfs = mf_data
    with pytest.raises(ValueError, match="mfs"):
        plots.plot_membership_functions(x, {"ZE": mfs["ZE"][:-1]}, tmp_path / "m.png", "t",
                                        "x")
    with pytest.raises(ValueError, match="mfs"):
        plots.plot_membership_functions(x, {"ZE": 2 * mfs["ZE"]}, tmp_path / "m.png", "t",
                                        "x")
    with pytest.raises(ValueError, match="mfs"):
        plots.plot_membership_functions(x, {}, tmp_path / "m.png", "t", "x")
    with pytest.raises(ValueError, match="universe"):
        plots.plot_membership_functions(x[::-1], mfs, tmp_path / "m.png", "t", "x")
    with pytest.raises(ValueError, match="scale"):
        plots.plot_membership_functions(x, mfs, tmp_path / "m.png", "t", "x", scale=0.0)


def test_rule_table_markdown_has_a_header_and_seven_rows():
    text = plots.rule_table_markdown(TABLE)
    lines = text.strip().splitlines()
    assert len(lines) == 9
    assert [c.strip() for c in lines[0].strip("|").split("|")][1:] == list(LABELS)
    assert set(lines[1]) <= set("|-: ")
    for label, row, line in zip(LABELS, TABLE, lines[2:], strict=True):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[0].strip("*") == label
        assert cells[1:] == list(row)


def test_rule_table_accepts_empty_cells_and_rejects_bad_shapes_and_labels(tmp_path):
    gaps = tuple(tuple(None if k == 3 else c for k, c in enumerate(row)) for row in TABLE)
    assert "—" in plots.rule_table_markdown(gaps)
    assert_valid_png(plots.plot_rule_table(gaps, tmp_path / "r.png"))
    with pytest.raises(ValueError, match="table"):
        plots.rule_table_markdown(TABLE[:6])
    with pytest.raises(ValueError, match="table"):
        plots.plot_rule_table(TABLE[:6] + (("NB",) * 6,), tmp_path / "bad.png")
    with pytest.raises(ValueError, match="table"):
        plots.rule_table_markdown(TABLE[:6] + (("XX",) * 7,))


def test_controllers_have_fixed_distinct_colours_and_paper_labels():
    colours = [plots.controller_color(c) for c in ("pd", "pid", "flc")]
    assert len(set(colours)) == 3
    assert plots.controller_color("pd") == plots.controller_color("pd")
    assert plots.controller_color("other") not in colours
    assert [plots.controller_label(c) for c in ("pd", "pid", "flc", "x")] == [
        "PD-CTC", "PID-CTC", "FLC", "x"]


def test_plots_never_import_pyplot_and_respect_a_chosen_backend(tmp_path):
    code = (
        "import sys, matplotlib, numpy as np\n"
        "from pumactl import plots\n"
        "x = np.linspace(-1, 1, 11)\n"
        f"plots.plot_membership_functions(x, {{'ZE': 1 - abs(x)}}, {str(tmp_path / 'm.png')!r},"
        " 't', 'x')\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "print(matplotlib.get_backend())\n"
    )
    env = {**os.environ, "MPLBACKEND": "svg"}
    env.pop("DISPLAY", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True, timeout=120)
    assert out.stdout.strip().lower() == "svg"
    assert_valid_png(tmp_path / "m.png")


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_texts_stay_inside_the_figure_and_legends_clear_the_title(
        name, tmp_path, runs, mf_data, metric_rows, monkeypatch):
    from matplotlib.figure import Figure
    from matplotlib.legend import Legend

    saved: list[Figure] = []
    original = Figure.savefig

    def capture(self, *args, **kwargs):
        saved.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", capture)
    FIGURES[name](tmp_path / f"{name}.png", runs, mf_data, metric_rows)
    (fig,) = saved
    renderer = fig.canvas.get_renderer()
    fig.canvas.draw()
    page = fig.bbox.padded(1.0)

    def inside(box) -> bool:
        return page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0 and \
            box.y1 <= page.y1

    for ax in fig.axes:  # tick labels, axis labels, titles, annotations as drawn
        assert inside(ax.get_tightbbox(renderer)), f"clipped around axes {ax.get_label()!r}"
    title = fig._suptitle
    assert title is not None and title.get_text()
    title_box = title.get_window_extent(renderer)
    assert inside(title_box)
    for leg in fig.findobj(Legend):
        box = leg.get_window_extent(renderer)
        assert inside(box), "legend outside the figure"
        assert not box.overlaps(title_box), "legend hits the title"


def _figures(monkeypatch) -> list:
    """Every matplotlib Figure the plotting module makes from now on."""
    made = []

    class Recorded(plots.Figure):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(plots, "Figure", Recorded)
    return made


def _legend_clear_of_the_axes(fig) -> None:
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    legends = [*fig.legends, *([ax.get_legend()] if ax.get_legend() else [])]
    assert legends, "no legend"
    box = ax.get_window_extent(renderer)
    for legend in legends:
        assert not legend.get_window_extent(renderer).overlaps(box)


def test_convergence_and_pareto_legends_cover_no_data(tmp_path, monkeypatch) -> None:
    made = _figures(monkeypatch)
    rng = np.random.default_rng(0)
    n = 40
    objective = np.abs(rng.normal(0.02, 0.01, n))
    plots.plot_convergence(np.arange(n), objective, objective < 0.035,
                           tmp_path / "convergence.png", title="t")
    _legend_clear_of_the_axes(made[-1])
    points = {c: (rng.uniform(0.1, 2.0, 30), rng.uniform(0.001, 0.1, 30))
              for c in ("pd", "pid", "flc")}
    plots.plot_pareto(points, tmp_path / "pareto.png", title="t", bounds=(0.5, 1.0))
    fig = made[-1]
    _legend_clear_of_the_axes(fig)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "chatter bound 0.5 N·m" in labels and "chatter bound 1 N·m" in labels
    assert not fig.axes[0].texts  # no label written over the points


# A tune title of a plugin controller with a long name: once ran off both edges.
LONG_TITLE = ("pumactl tune some_company.robotics.controllers.computed_torque_variants:"
              "AdaptiveComputedTorqueWithFrictionCompensation (joint gains, cmaes): best "
              "feasible objective (puma hardware, random:30+paper training)")
_RNG = np.random.default_rng(1)
_OBJ = np.abs(_RNG.normal(0.02, 0.01, 20))
# Every figure that takes the caller's title: name -> function of (path, title).
TITLED = {
    "convergence": lambda p, t: plots.plot_convergence(
        np.arange(20), _OBJ, _OBJ < 0.03, p, title=t),
    "pareto": lambda p, t: plots.plot_pareto(
        {"pd": (_RNG.uniform(0.1, 2, 20), _OBJ)}, p, title=t, bounds=(1.0,)),
    "metric_distribution": lambda p, t: plots.plot_metric_distribution(
        {"pd": _OBJ, "pid": _OBJ / 2}, {"pd": _OBJ * 2, "pid": _OBJ}, p, title=t),
    "scatter": lambda p, t: plots.plot_scatter(
        _OBJ, _OBJ[::-1], _OBJ, p, "x [-]", "y [-]", t, "z [deg]"),
    "heatmap": lambda p, t: plots.plot_heatmap(
        [0.0, 1.0], [0.0, 1.0], [[1.0, 2.0], [3.0, 4.0]], p, "x [-]", "y [-]", t, "z"),
    "membership": lambda p, t: plots.plot_membership_functions(
        np.linspace(-1, 1, 11), {"ZE": np.clip(1 - np.abs(np.linspace(-1, 1, 11)), 0, 1)},
        p, t, "e [-]"),
    "rule_table": lambda p, t: plots.plot_rule_table(TABLE, p, title=t),
    "control_surface": lambda p, t: plots.plot_control_surface(
        np.linspace(-1, 1, 5), np.linspace(-1, 1, 4), np.ones((5, 4)), p, t),
    "surface_slices": lambda p, t: plots.plot_surface_slices(
        np.linspace(-1, 1, 5), {"along e": (np.zeros(5), np.zeros(5))}, p, t),
}


@pytest.mark.parametrize("name", sorted(TITLED))
def test_a_long_title_is_wrapped_inside_the_figure_and_a_short_one_stays_one_line(
        name, tmp_path, monkeypatch) -> None:
    from matplotlib.legend import Legend

    made = _figures(monkeypatch)
    for k, title in enumerate((LONG_TITLE, "short title")):
        TITLED[name](tmp_path / f"{name}{k}.png", title)
        fig = made[-1]
        fig.canvas.draw()
        shown = fig._suptitle or fig.axes[0].title
        text = shown.get_text()
        box = shown.get_window_extent()
        assert fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1, f"title clipped: {text!r}"
        assert fig.bbox.y0 <= box.y0 and box.y1 <= fig.bbox.y1, f"title clipped: {text!r}"
        assert "".join(title.split()) in "".join(text.split()), "title lost characters"
        for leg in fig.findobj(Legend):
            assert not leg.get_window_extent().overlaps(box), "legend hits the title"
        if title == LONG_TITLE:
            assert text.count("\n") >= 1
        else:
            assert "\n" not in text and title in text
