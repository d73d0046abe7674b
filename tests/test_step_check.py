"""The study's plant step checked (issue 29, item 7): a spec's finer physics step really is
``dt / n`` with the control period unchanged and the disturbance of the 1 ms grid; the check's
arithmetic and flags on synthetic rows; its settings' and the CLI's errors; a tiny study that
writes the check into study.json and index.md."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from pumactl.batch import simulate_batch
from pumactl.cli.app import main
from pumactl.draws import held_out_set, scenario_spec
from pumactl.step_check import THRESHOLD, check_settings, compare
from pumactl.sweep import RunSpec, run_one
from pumactl.sweep.batched import batch_inputs
from pumactl.sweep.spec import DT_S, physics_step, spec_key

SHORT = {"duration_s": 0.4, "hold_s": 0.1}


def test_a_physics_step_must_divide_the_control_period() -> None:
    assert physics_step(0.001) == DT_S
    assert physics_step(0.00025) == DT_S / 4 == 0.00025
    assert physics_step(0.001 / 3) == DT_S / 3
    for bad in (0.0003, 0.002, 0.0, -0.001, math.nan, 1e-6, True, "0.001"):
        with pytest.raises(ValueError, match="dt_s"):
            physics_step(bad)
    with pytest.raises(ValueError, match=r"dt_s = 0.0003 s must divide the control period "
                                         r"0.001 s"):
        RunSpec(dt_s=0.0003)


def test_the_default_step_leaves_a_specs_key_as_before() -> None:
    spec = RunSpec("pd", payload_kg=2.0, hardware="puma")
    before = {k: v for k, v in spec.to_dict().items() if k != "dt_s"}  # a table of before
    assert spec.key() == spec_key(before)
    assert dataclasses.replace(spec, dt_s=0.0005).key() != spec.key()


def _noise_scenario() -> dict:
    # a short move (the held-out moves last 0.4-1.6 x the study's move length)
    return next(s for s in held_out_set(12, 0, duration_s=SHORT["duration_s"])
                if s["kind"] == "noise")


def test_a_finer_step_spec_runs_at_dt_over_n_with_the_control_period_unchanged() -> None:
    """Inspect the model and the result: the plant's timestep is 0.25 ms, the controller runs
    every 4 physics steps (1 ms: the torque held over each 4), and the noise disturbance is
    the 1 ms run's, each row held over the 4 steps."""
    coarse = scenario_spec("dob", _noise_scenario(), {}, hardware="puma", **SHORT)
    fine = dataclasses.replace(coarse, dt_s=DT_S / 4)
    cfg, (run,) = batch_inputs([fine])
    assert cfg.dt_s == 0.00025 and cfg.control_every == 4 and cfg.ctrl_dt_s == DT_S
    assert run.plant.opt.timestep == 0.00025
    cfg1, (run1,) = batch_inputs([coarse])
    assert cfg1.dt_s == DT_S and cfg1.control_every == 1 and run1.plant.opt.timestep == DT_S
    (o,) = simulate_batch([run], cfg, keep=[0])
    (o1,) = simulate_batch([run1], cfg1, keep=[0])
    r, r1 = o.result, o1.result
    assert r.dt_s == 0.00025 and r.control_every == 4
    assert len(r.time_s) == 4 * len(r1.time_s) - 3
    blocks = r.tau_cmd[:-1].reshape(-1, 4, 6)
    assert np.all(blocks == blocks[:, :1])            # one command per 1 ms, held
    assert np.any(blocks[1:, 0] != blocks[:-1, 0])
    d = r.disturbance[:-1].reshape(-1, 4, 6)
    assert np.array_equal(d, np.repeat(r1.disturbance[:-1, None], 4, axis=1))
    assert np.any(r1.disturbance != r1.disturbance[0])  # a varying (noise) disturbance
    # the same loop integrated finer: close, not equal (a saturating 0.4 s move)
    dq = np.max(np.abs(r.q[::4] - r1.q))
    assert 0.0 < dq < 1e-2
    rms, rms1 = (x.metrics["overall"]["rms_error_rad"] for x in (o, o1))
    assert abs(rms / rms1 - 1) < 0.05
    # the serial sweep path gives the lockstep one's row
    row, row_b = run_one(fine), run_one(coarse)
    assert row["rms_error_rad"] == pytest.approx(o.metrics["overall"]["rms_error_rad"],
                                                 rel=1e-9)
    assert row["rms_error_rad"] != row_b["rms_error_rad"]


def _synthetic(n: int = 20) -> tuple[dict, dict]:
    rng = np.random.default_rng(1)
    base = {"pd": 1e-3 * (1 + 0.1 * rng.random(n)), "dob": 5e-4 * (1 + 0.1 * rng.random(n)),
            "flc": 2e-3 * (1 + 0.1 * rng.random(n))}
    return base, {c: np.zeros(n, dtype=bool) for c in base}


def test_the_comparison_computes_each_medians_change_and_flags_over_the_threshold() -> None:
    study, ok = _synthetic()
    fine = {"pd": study["pd"] * 1.02, "dob": study["dob"] * (1 + THRESHOLD / 2),
            "flc": study["flc"].copy()}
    out = compare(study, fine, ok, ok, alpha=0.05, seed=0, margin=0.01)
    laws = out["laws"]
    assert laws["pd"]["median_rms_error_rad"] == float(np.median(study["pd"]))
    assert laws["pd"]["relative_change"] == pytest.approx(0.02, rel=1e-12)
    assert laws["pd"]["over_threshold"]
    assert laws["dob"]["relative_change"] == pytest.approx(THRESHOLD / 2, rel=1e-9)
    assert not laws["dob"]["over_threshold"]
    assert laws["flc"]["relative_change"] == 0.0 and not laws["flc"]["over_threshold"]
    assert [f for f in out["flagged"] if "median" in f] == ["PD-CTC: median +2 %"]
    # the decisions: pd beats flc everywhere at both steps, nothing changed
    assert {d["table"] for d in out["decisions"]} == {"pairwise", "pairwise_constrained"}
    assert not any(d["changed"] for d in out["decisions"])


def test_a_changed_pairwise_decision_is_flagged_in_either_table() -> None:
    study, ok = _synthetic()
    # at the finer step flc's errors fall to pd's (a tie within the margin): pd no longer
    # beats it
    fine = {**study, "flc": study["pd"] * 1.001}
    out = compare(study, fine, ok, ok, alpha=0.05, seed=0, margin=0.01)
    changed = {(d["table"], d["pair"]): d for d in out["decisions"] if d["changed"]}
    assert set(changed) == {("pairwise", "pd_vs_flc"), ("pairwise_constrained", "pd_vs_flc")}
    d = changed[("pairwise", "pd_vs_flc")]
    assert d["decision"] == "pd" and d["decision_fine"] == "equivalent"
    assert "pd vs flc (pairwise): pd -> equivalent" in out["flagged"]
    # the constrained table alone: pd's runs break a constraint at the finer step
    broken = {**ok, "pd": np.ones(20, dtype=bool)}
    out = compare(study, study, ok, broken, alpha=0.05, seed=0, margin=0.01)
    changed = [(d["table"], d["pair"]) for d in out["decisions"] if d["changed"]]
    assert ("pairwise_constrained", "pd_vs_flc") in changed
    assert all(t == "pairwise_constrained" for t, _ in changed)
    assert not any(r["over_threshold"] for r in out["laws"].values())


def test_a_diverged_median_is_flagged() -> None:
    study, ok = _synthetic(3)
    fine = {**study, "dob": np.array([np.nan, np.nan, 1.0])}
    out = compare(study, fine, ok, ok, alpha=0.05, seed=0, margin=0.01)
    assert out["laws"]["dob"]["over_threshold"]


def test_the_checks_settings_are_checked() -> None:
    assert check_settings(40, 4, DT_S, 400) == (40, 4)
    assert check_settings(0, 4, DT_S, 12) == (0, 4)
    for args, match in (((13, 4, DT_S, 12), "step_check_size = 13 is more than the 12"),
                        ((-1, 4, DT_S, 12), "step_check_size must be an integer >= 0"),
                        ((4, 1, DT_S, 12), "step_check_factor must be an integer >= 2"),
                        ((4, 3, DT_S / 50, 12), "must divide the control period")):
        with pytest.raises(ValueError, match=match):
            check_settings(*args)


@pytest.mark.parametrize("argv,message", [
    (["--physics-step-ms", "0.3"], "--physics-step-ms 0.3: the physics step = 0.0003 s must "
                                   "divide the control period"),
    (["--step-check-size", "7"], "--step-check-size 7 is more than the 6 test scenarios"),
    (["--step-check-factor", "1"], "--step-check-factor 1:"),
    (["--physics-step-ms", "0.25", "--step-check-factor", "40"], "must divide the control"),
])
def test_the_cli_refuses_bad_step_options_in_one_line(argv, message, capsys, tmp_path) -> None:
    code = main(["study", "--quick", "--out", str(tmp_path / "s"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "s").exists()


def test_a_tiny_study_writes_its_check_to_study_json_and_index_md(tmp_path) -> None:
    from pumactl.study import study

    data = study(tmp_path, trials=2, test_size=2, duration_s=0.3, hold_s=0.1,
                 train="random:4", controllers=("pd", "dob"), gains=("groups",),
                 backend="batch", workers=1, tune_seeds=1, step_check_size=2)
    check = json.loads((tmp_path / "study.json").read_text())["physics_step_check"]
    assert check == json.loads(json.dumps(data["physics_step_check"]))
    assert check["size"] == 2 and check["factor"] == 4 and check["runs"] == 4
    assert check["physics_step_s"] == DT_S and check["check_physics_step_s"] == DT_S / 4
    assert check["control_period_s"] == DT_S
    from pumactl.sweep import read_results

    rows = read_results(tmp_path / "step_check_runs.csv")
    assert len(rows) == 4 and {r["dt_s"] for r in rows} == {DT_S / 4}
    laws = check["structures"]["groups"]["laws"]
    st = data["structures"]["groups"]["controllers"]
    for c in ("pd", "dob"):
        # the study's side of the comparison is the study's own test rows of those scenarios
        assert laws[c]["median_rms_error_rad"] == st[c]["test"]["median_rms_error_rad"]
        want = (laws[c]["median_rms_error_rad_fine"] / laws[c]["median_rms_error_rad"]) - 1
        assert laws[c]["relative_change"] == pytest.approx(want, rel=1e-12)
    md = (tmp_path / "index.md").read_text(encoding="utf-8")
    assert "## Physics step checked" in md
    assert ("**FLAGGED" in md) == bool(check["flagged"])
    assert "physics-step check" in data["profile"]["stages_s"]
