"""The benchmark library's report structure (nothing here is timed or compared to a limit).

One ``run_perf(quick=True)`` run (a few seconds) is shared by the structure checks; the
argument checks fail before any measurement starts.
"""

from __future__ import annotations

import json
import math

import pytest

from pumactl import perf

pytestmark = pytest.mark.filterwarnings(
    # scikit-fuzzy 0.5 calls np.maximum(a, b, out) positionally, deprecated in NumPy 2.4
    "ignore:Passing more than 2 positional arguments:DeprecationWarning"
)


@pytest.fixture(scope="module")
def timed_quick_run() -> tuple[dict, list[tuple[int, int]], float]:
    """The shared quick run, its progress calls and the wall time the call took [s]."""
    import time

    calls: list[tuple[int, int]] = []
    t0 = time.perf_counter()
    report = perf.run_perf(quick=True, progress=lambda done, total: calls.append((done, total)))
    return report, calls, time.perf_counter() - t0


@pytest.fixture(scope="module")
def quick_run(timed_quick_run) -> tuple[dict, list[tuple[int, int]]]:
    return timed_quick_run[:2]


def _positive_finite(x: object) -> bool:
    return isinstance(x, float) and math.isfinite(x) and x > 0.0


def test_quick_run_reports_every_documented_number(quick_run):
    report, _ = quick_run
    us = report["us_per_step"]
    assert set(us) == set(perf.US_PER_STEP_KEYS)
    for name, value in us.items():
        assert _positive_finite(value), (name, value)
    for section in ("steady_us_per_step", "realtime_factor"):
        assert set(report[section]) == {"pd_ctc", "pid_ctc", "flc"}
        assert all(_positive_finite(v) for v in report[section].values()), section
    assert report["flc_skfuzzy_calls"] == perf.QUICK_SKFUZZY_CALLS
    assert len(report["samples"]["flc_skfuzzy"]) == perf.QUICK_SKFUZZY_CALLS
    assert all(_positive_finite(v) for v in report["ratios"].values())
    assert set(report["ratios_per_round"]) <= set(report["ratios"])
    assert all(_positive_finite(v) for v in report["ratios_per_round"].values())
    assert report["ratios"]["pd_ctc/floor_ctc"] == pytest.approx(us["pd_ctc"] / us["floor_ctc"])
    fps = report["render_fps"]
    if fps is None:  # no OpenGL here: the reason is recorded instead
        assert isinstance(report["render"]["error"], str) and report["render"]["error"]
    else:
        assert _positive_finite(fps)
        assert report["render"]["error"] is None
    assert report["settings"]["quick"] is True
    assert report["settings"]["steps"] == perf.DEFAULT_STEPS
    json.dumps(report)  # JSON-ready


def test_machine_records_cpu_cores_versions_and_load(quick_run):
    machine = quick_run[0]["machine"]
    for key in ("cpu", "python", "mujoco", "numpy", "os"):
        assert isinstance(machine[key], str) and machine[key], key
    assert isinstance(machine["logical_cores"], int) and machine["logical_cores"] >= 1
    from pumactl.controllers.batched_laws import task_kernel_error
    from pumactl.controllers.fuzzy import FuzzyEngine

    assert machine["fuzzy_backend"] == FuzzyEngine().backend
    assert f"fuzzy engine {machine['fuzzy_backend']}" in perf.format_table(quick_run[0])
    assert machine["task_kernel"] == ("numpy" if task_kernel_error() else "c")
    assert f"task-space kernel {machine['task_kernel']}" in perf.format_table(quick_run[0])
    from pumactl.controllers.ctc import pd_step_error

    assert machine["ctc_step"] == ("numpy" if pd_step_error() else "c")
    assert f"PD-CTC step {machine['ctc_step']}" in perf.format_table(quick_run[0])
    for key in ("loadavg", "loadavg_end"):
        assert machine[key] is None or len(machine[key]) == 3


def test_targets_have_value_limit_and_met_consistent_with_the_comparison(quick_run):
    targets = quick_run[0]["targets"]
    assert set(targets) == {name for name, _, _, _ in perf.TARGETS}
    for name, t in targets.items():
        assert _positive_finite(t["value"]), name
        assert _positive_finite(float(t["limit"])), name
        assert isinstance(t["met"], bool), name
        want = t["value"] <= t["limit"] if t["op"] == "<=" else t["value"] >= t["limit"]
        assert t["met"] == want, name


def test_target_limits_are_pinned():
    # The README quotes these limits; changing one is a decision, not a refactoring.
    assert perf.TARGETS == (
        ("pd_ctc/floor_ctc", "ratio", "<=", 1.4),
        ("flc/pd_ctc", "ratio", "<=", 2.0),
        ("batch_pd/floor_step", "ratio", "<=", 1.0),
        ("batch_flc/batch_pd", "ratio", "<=", 1.4),
        ("batch_pd/pool_pd", "ratio", "<=", 0.6),
        ("flc_engine_us", "us", "<=", 20.0),
        ("flc_skfuzzy/flc_engine", "ratio", ">=", 1000.0),
        ("realtime_pd_ctc", "rtf", ">=", 50.0),
        ("realtime_pid_ctc", "rtf", ">=", 50.0),
        ("realtime_flc", "rtf", ">=", 25.0),
        ("batch_smc/batch_pd", "ratio", "<=", 1.2),
        ("batch_pdg/batch_pd", "ratio", "<=", 1.2),
        ("batch_pbc/batch_pd", "ratio", "<=", 2.0),
        ("batch_dob/batch_pd", "ratio", "<=", 2.0),
        ("batch_osc/batch_pd", "ratio", "<=", 2.0),
        ("batch_cpd/batch_pd", "ratio", "<=", 2.0),
        ("batch_adaptive/batch_pd", "ratio", "<=", 4.0),
    )


def test_report_carries_each_targets_own_limit_and_comparison(quick_run):
    targets = quick_run[0]["targets"]
    assert list(targets) == [name for name, _, _, _ in perf.TARGETS]
    for name, _, op, limit in perf.TARGETS:
        assert (targets[name]["op"], targets[name]["limit"]) == (op, limit), name
    ratios, rtf = quick_run[0]["ratios"], quick_run[0]["realtime_factor"]
    assert targets["flc/pd_ctc"]["value"] == ratios["flc/pd_ctc"]
    assert targets["realtime_flc"]["value"] == rtf["flc"]
    assert targets["flc_engine_us"]["value"] == quick_run[0]["us_per_step"]["flc_engine"]


def test_ratios_and_real_time_factors_follow_from_the_timings(quick_run):
    report = quick_run[0]
    us, steady, rtf, ratios = (report[k] for k in ("us_per_step", "steady_us_per_step",
                                                   "realtime_factor", "ratios"))
    want = {f"{a}/{b}": us[a] / us[b] for a, b in (
        ("pd_ctc", "floor_ctc"), ("pid_ctc", "floor_ctc"), ("flc", "floor_ctc"),
        ("flc", "pd_ctc"), ("floor_ctc", "floor_step"), ("flc_skfuzzy", "flc_engine"),
        ("batch_pd", "floor_step"), ("batch_flc", "batch_pd"), ("batch_pd", "pool_pd"),
        ("batch_flc", "pool_flc"), ("pd_ctc", "batch_pd"))}
    want["steady pd_ctc/floor_ctc"] = steady["pd_ctc"] / us["floor_ctc"]
    want["steady flc/pd_ctc"] = steady["flc"] / steady["pd_ctc"]
    for law, _ in perf.TORQUE_LAWS:  # the batched torque laws against PD in as many runs
        want[f"batch_{law}/batch_pd"] = us[f"batch_{law}"] / us["batch_pd_64"]
    assert ratios == pytest.approx(want, rel=1e-12)
    # simulated seconds per wall second: (steps·dt)/(steps·µs·1e-6) = dt·1e6/µs
    for key, _ in perf.CONTROLLERS:
        assert rtf[key] * us[key] == pytest.approx(perf.DT_S * 1e6, rel=1e-9), key


def test_benchmark_wall_time_is_the_time_the_call_took(timed_quick_run):
    report, _, elapsed = timed_quick_run
    assert 0.0 < report["wall_s"] <= elapsed


def test_the_full_benchmark_is_the_default():
    import inspect

    params = inspect.signature(perf.run_perf).parameters
    assert params["quick"].default is False
    assert params["repeats"].default is None and perf.DEFAULT_REPEATS == 9
    assert perf.QUICK_REPEATS == 3 and perf.DEFAULT_STEPS == 6000


def test_table_names_every_number_ratio_and_target(quick_run):
    report, _ = quick_run
    table = perf.format_table(report)
    names = [*report["us_per_step"], *report["ratios"], *report["targets"],
             *report["realtime_factor"], report["machine"]["cpu"], "render"]
    for name in names:
        assert name in table, name
    for name, t in report["targets"].items():
        line = next(ln for ln in table.splitlines() if ln.strip().startswith(name)
                    and ("met" in ln))
        assert line.rstrip().endswith("NOT met" if not t["met"] else "met"), line
        assert ("NOT met" in line) == (not t["met"]), line
    assert perf.format_table(json.loads(json.dumps(report))) == table


def test_progress_counts_up_to_the_total(quick_run):
    _, calls = quick_run
    assert calls and all(total == calls[0][1] for _, total in calls)
    assert [done for done, _ in calls] == list(range(1, calls[0][1] + 1))


@pytest.mark.parametrize("kwargs, fragment", [
    ({"quick": "yes"}, "quick"),
    ({"repeats": 0}, "repeats"),
    ({"repeats": 2.5}, "repeats"),
    ({"repeats": True}, "repeats"),
    ({"steps": 10}, "steps"),
    ({"steps": "6000"}, "steps"),
    ({"steps": 10**9}, "steps"),
    ({"progress": 3}, "progress"),
])
def test_bad_arguments_raise_value_error_naming_them(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        perf.run_perf(**kwargs)


def test_format_table_rejects_what_is_not_a_report():
    with pytest.raises(ValueError, match="report"):
        perf.format_table({"machine": {}})
    with pytest.raises(ValueError, match="report"):
        perf.format_table([])  # type: ignore[arg-type]


def test_command_line_bad_argument_exits_2(capsys):
    assert perf.main(["--repeats", "0"]) == 2
    assert "repeats" in capsys.readouterr().err
