"""pumactl tune and pumactl study: determinism, resume after SIGKILL, the stored objective
reproduced by simulate, tuned never worse than default, seeds, bootstrap, bad input."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from pumactl import stats
from pumactl.study import held_out_set, study
from pumactl.tune import scenario_spec, tune

FAST = {"duration_s": 0.3, "hold_s": 0.1, "hardware": "ideal", "backend": "serial"}
FAST_CLI = ["--duration", "0.3", "--hold", "0.1", "--hardware", "ideal", "--backend", "serial"]


def test_same_command_and_seed_give_identical_best_params(tmp_path):
    a = tune("pd", trials=6, seed=3, out_dir=tmp_path / "a", **FAST)
    b = tune("pd", trials=6, seed=3, out_dir=tmp_path / "b", **FAST)
    assert (tmp_path / "a" / "best_params.json").read_bytes() == \
        (tmp_path / "b" / "best_params.json").read_bytes()
    assert a.params == b.params
    c = tune("pd", trials=6, seed=4, out_dir=tmp_path / "c", **FAST)
    assert c.trials[1] != a.trials[1]  # another seed proposes other trials


class _RunSweepEachRound:
    """The tuner's runs as before :class:`pumactl.sweep.SweepTable`: one ``run_sweep`` per
    round, the whole runs.csv read through (twice) each time."""

    def __init__(self, path, *, backend, workers, progress):
        self.path, self.backend, self.workers = path, backend, workers

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return None

    def run(self, specs):
        from pumactl.sweep import run_sweep

        return run_sweep(specs, self.path, backend=self.backend, workers=self.workers,
                         progress=False)


@pytest.mark.parametrize("controller, gains, trials", [("pd", "groups", 17),  # ipop
                                                       ("pd", "scalar", 10),  # tpe
                                                       ("smc_ctc", "groups", 17)])
def test_the_runs_table_read_once_gives_the_trials_of_one_read_per_round(
        tmp_path, monkeypatch, controller, gains, trials):
    import pumactl.sweep

    kw = {**FAST, "backend": "batch", "workers": 1, "hardware": "puma", "train": "random:4",
          "gains": gains, "trials": trials, "seed": 1, "batch": 4}
    tune(controller, out_dir=tmp_path / "once", **kw)
    monkeypatch.setattr(pumactl.sweep, "SweepTable", _RunSweepEachRound)
    tune(controller, out_dir=tmp_path / "each", **kw)
    for name in ("trials.csv", "best_params.json"):
        assert (tmp_path / "once" / name).read_bytes() == (tmp_path / "each" / name).read_bytes()
    text = (tmp_path / "once" / "trials.csv").read_text()
    assert text.count("\n") == trials + 1 and "restart" in text.splitlines()[0] \
        or gains == "scalar"


@pytest.mark.parametrize("controller", ["pd", "pid", "flc", "fpid"])
def test_tuned_objective_is_never_worse_than_the_default(tmp_path, controller):
    r = tune(controller, trials=5, seed=0, out_dir=tmp_path, **FAST)
    assert r.trials[0]["trial"] == 0
    defaults = r.summary["default_params"]
    assert {k: r.trials[0][k] for k in defaults} == defaults  # trial 0 is the defaults
    assert r.objective <= r.default_objective
    summary = json.loads((tmp_path / "best_params.json").read_text())
    for key in ("controller", "params", "objective", "constraints", "trials", "seed",
                "hardware", "scenarios"):
        assert key in summary
    assert summary["trials"] == 5 and summary["controller"] == controller
    with open(tmp_path / "trials.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 5
    assert (tmp_path / "convergence.png").stat().st_size > 0


def test_simulate_with_best_params_reproduces_the_stored_objective_exactly(tmp_path, capsys):
    tune("pid", trials=5, seed=1, out_dir=tmp_path, duration_s=0.3, hold_s=0.1,
         hardware="puma", backend="serial")
    best = json.loads((tmp_path / "best_params.json").read_text())
    rms = []
    for scen in best["scenarios"]:
        code, out, err = run_cli(capsys, "simulate", "--controller", "pid", "--scenario", scen,
                              "--params", str(tmp_path / "best_params.json"), "--hardware",
                              "puma", "--duration", "0.3", "--hold", "0.1", "--json")
        assert code == 0, err
        rms.append(json.loads(out)["overall"]["rms_error_rad"])
    assert float(np.mean(rms)) == best["objective"]


def test_training_specs_equal_the_named_scenarios():
    from pumactl.simulate import simulate
    from pumactl.sweep import run_one

    for name in ("disturbance", "payload", "disturbance+payload"):
        row = run_one(scenario_spec(name, "pd", hardware="ideal", duration_s=0.3, hold_s=0.1))
        direct = simulate("pd", name, duration_s=0.3, hold_s=0.1).metrics()["overall"]
        assert row["rms_error_rad"] == direct["rms_error_rad"], name


def _tune_cmd(out: Path, trials: int) -> list[str]:
    return [sys.executable, "-m", "pumactl", "tune", "--controller", "pd", "--trials",
            str(trials), "--seed", "5", "--batch", "2", "--out", str(out), *FAST_CLI]


def test_a_killed_tune_resumes_to_exactly_n_trials_and_the_same_best(tmp_path):
    n = 10
    ref = tmp_path / "ref"
    subprocess.run(_tune_cmd(ref, n), check=True, capture_output=True, timeout=300)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(_tune_cmd(killed, n), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    runs = killed / "runs.csv"
    while time.monotonic() < deadline:  # kill once a few trials' runs are in the table
        if runs.exists() and runs.read_text().count("\n") > 12:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert not (killed / "best_params.json").exists()  # it really was interrupted
    subprocess.run(_tune_cmd(killed, n), check=True, capture_output=True, timeout=300)
    a = json.loads((ref / "best_params.json").read_text())
    b = json.loads((killed / "best_params.json").read_text())
    assert a == b
    assert (ref / "trials.csv").read_text() == (killed / "trials.csv").read_text()
    with open(killed / "runs.csv", newline="") as fh:
        keys = [r["key"] for r in csv.DictReader(fh)]
    assert len(keys) == len(set(keys))  # no run was done twice
    with open(ref / "runs.csv", newline="") as fh:
        assert sorted(keys) == sorted(r["key"] for r in csv.DictReader(fh))


# ------------------------------------------------------------------------- study

def test_test_set_seeds_are_disjoint_from_training_and_from_each_other():
    a = held_out_set(50, seed=0)
    seeds = [s["seed"] for s in a] + [s["noise_seed"] for s in a]
    assert len(seeds) == len(set(seeds)) and min(seeds) >= 1
    assert {s["kind"] for s in a} == {"constant", "step", "sine", "noise"}
    assert all(0 <= s["payload_kg"] <= 10 and max(map(abs, s["link_mass_errors"])) <= 0.2
               for s in a)
    # the same seed the same draws (scenario i from its own SeedSequence, so also the first
    # few of a longer set), another seed others
    assert held_out_set(8, seed=0) == a[:8] and held_out_set(8, seed=1) != a[:8]


def test_a_small_study_writes_its_files_with_disjoint_seeds(tmp_path):
    data = study(tmp_path, trials=3, test_size=6, duration_s=0.3, hold_s=0.1, train="random:4",
                 tune_seeds=1,
                 gains=("scalar", "groups"), backend="batch", workers=1,
                 controllers=("pd", "pid", "flc", "fpid"))
    on_disk = json.loads((tmp_path / "study.json").read_text())
    assert on_disk["verdict"] == data["verdict"] and "claim" in data["verdict"]
    assert "depend on the gain structure" in data["verdict"]
    train = {s[k] for s in on_disk["training_scenarios"] for k in ("seed", "noise_seed")}
    test = set(on_disk["test_seeds"]["run_seeds"]) | set(on_disk["test_seeds"]["noise_seeds"])
    assert len(train) == 8 and not train & test and len(test) == 12  # random:4: 4 x 2 seeds
    for g in ("scalar", "groups"):
        st = on_disk["structures"][g]
        assert g in st["verdict"]
        for c in ("pd", "pid", "flc", "fpid"):
            entry = st["controllers"][c]
            assert set(entry["test"]) >= {"median_rms_error_rad", "p90_rms_error_rad",
                                          "mean_rms_error_rad", "gross_failures", "diverged"}
            assert set(entry["test_violations"]["tuned"]) >= {"chatter", "saturation",
                                                              "diverged", "damping"}
            assert len(entry["paper_scenarios_rms_error_rad"]) == 4
            best = json.loads((tmp_path / f"tune_{c}_{g}" / "best_params.json").read_text())
            assert best["gains"] == g and best["train"] == "random:4"
            assert entry["train_objective"] <= entry["default_train_objective"] or \
                not best["constraints"]["feasible"]
        assert len(st["pairwise"]["tuned"]) == 6  # the family Holm corrects over
        assert on_disk["settings"]["tie_margin"] == 0.01
        assert all(math.isfinite(st["controllers"][c]["damping"]) for c in st["controllers"])
        for key, w in st["pairwise"]["tuned"].items():
            k = st["pairwise_constrained"]["tuned"][key]
            assert w["tie_margin"] == k["tie_margin"] == 0.01
            a, b = key.split("_vs_")
            clean = all(st["controllers"][n]["test_violations"]["tuned"]["any"] == 0
                        for n in (a, b))
            if clean:  # nobody broke a constraint: the two tables agree
                assert (k["wins"], k["ties"], k["losses"]) == (w["wins"], w["ties"],
                                                               w["losses"])
        for key in ("pd_vs_flc", "pid_vs_flc", "flc_vs_fpid"):
            w = st["pairwise"]["tuned"][key]
            assert 0 <= w["ci_holm"][0] <= w["win_rate"] <= w["ci_holm"][1] <= 1
            assert w["ci_holm"][0] < w["ci_holm"][1]  # Wilson: never a point
            assert w["median_ratio"]["ci"][0] <= w["median_ratio"]["median_ratio"] <= \
                w["median_ratio"]["ci"][1]
        for name in (f"pareto_{g}.png", f"test_rms_error_{g}.png"):
            assert (tmp_path / name).stat().st_size > 0
    for name in ("index.md", "index.html", "profile.json"):
        assert (tmp_path / name).stat().st_size > 0
    # the test runs used the held-out noise seeds, never a training seed
    with open(tmp_path / "test_runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert all(json.loads(r["hardware"])["noise_seed"] in test for r in rows)


def test_the_quick_study_says_it_is_a_smoke_run(tmp_path):
    data = study(tmp_path, quick=True, trials=2, test_size=3, duration_s=0.2, hold_s=0.1,
                 backend="batch", workers=1, controllers=("pd", "flc"))
    assert data["verdict"].startswith("This is a smoke run")
    md = (tmp_path / "index.md").read_text()
    assert md.startswith("# pumactl study (smoke run, --quick): not a result")
    assert "smoke run" in (tmp_path / "index.html").read_text()


def test_interval_equals_scipy_on_a_synthetic_sample():
    from scipy import stats as sps

    rng = np.random.default_rng(11)
    a, b = rng.normal(1.0, 0.3, 80), rng.normal(1.1, 0.3, 80)
    scores = stats.win_scores(a, b)
    ref = sps.bootstrap((scores,), np.mean, confidence_level=0.95, n_resamples=9999,
                        method="percentile", vectorized=True, rng=np.random.default_rng(4))
    lo, hi = stats.bootstrap_ci(scores, seed=4, method="percentile")
    assert (lo, hi) == (ref.confidence_interval.low, ref.confidence_interval.high)
    w = stats.win_rate(a, b)
    wins = int(np.sum(a < b))
    ref = sps.binomtest(wins, 80).proportion_ci(method="wilson")
    assert w["win_rate"] == np.mean(a < b)
    assert w["ci"] == pytest.approx([ref.low, ref.high], abs=1e-12)
    assert stats.win_scores([1, 2, 3], [1, 3, 2]).tolist() == [0.5, 1.0, 0.0]
    assert stats.bootstrap_ci([1.0, 1.0, 1.0]) == (1.0, 1.0)


# ------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("argv, match", [
    (["--controller", "lqr", "--trials", "3"], "unknown controller 'lqr'"),
    (["--controller", "pd", "--trials", "0"], "--trials must be >= 1"),
    (["--controller", "pd", "--trials", "3", "--hardware", "mars"], "--hardware"),
    (["--controller", "pd", "--trials", "3", "--chatter-bound", "-1"],
     "--chatter-bound must be a finite number > 0"),
    (["--controller", "pd", "--trials", "3", "--scenarios", "windy"], "unknown scenario"),
])
def test_bad_tune_input_is_one_line_and_exit_2(capsys, tmp_path, argv, match):
    code, out, err = run_cli(capsys, "tune", *argv, "--out", str(tmp_path / "t"))
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and match in err


@pytest.mark.parametrize("content, match", [
    ({"controller": "pd", "params": {"kp": 10.0, "ki": 5.0}}, "unknown parameter 'ki'"),
    # the law's rule, as for --kp (issue 30: a value outside the search range runs)
    ({"controller": "pd", "params": {"kp": -10.0}}, "kp must be >= 0 on every joint"),
    ({"controller": "flc", "params": {"e_scale": 0.5}}, "made for controller 'flc'"),
])
def test_bad_params_files_for_simulate_are_one_line_and_exit_2(capsys, tmp_path, content,
                                                               match):
    path = tmp_path / "best_params.json"
    path.write_text(json.dumps(content))
    code, out, err = run_cli(capsys, "simulate", "--controller", "pd", "--params", str(path),
                          "--duration", "0.2", "--hold", "0")
    assert code == 2 and len(err.strip().splitlines()) == 1 and match in err, err


ROOT = Path(__file__).resolve().parent.parent
"""The repository root: ``examples.my_pd:MyPD`` imports from it."""


def test_a_scalar_only_plugin_under_groups_fails_clearly_and_blocks_no_later_tune(
        capsys, tmp_path, monkeypatch):
    # the README's example law takes scalars only (float(kp)); groups passes 6 values each
    monkeypatch.syspath_prepend(str(ROOT))
    out = tmp_path / "t"
    code, stdout, err = run_cli(capsys, "tune", "--controller", "examples.my_pd:MyPD",
                                "--gains", "groups", "--trials", "3", "--out", str(out),
                                *FAST_CLI)
    assert code == 2 and stdout == "" and len(err.strip().splitlines()) == 1, err
    for part in ("pumactl tune: error: controller 'examples.my_pd:MyPD'", "--gains groups",
                 "tunables 'kp', 'kv'", "6 values, one per joint", "kp=[100.0, 100.0",
                 "float() argument", "accept a scalar or 6 values per tunable",
                 "numpy.broadcast_to(numpy.asarray(kp, dtype=float), (6,))",
                 "or tune with --gains scalar"):
        assert part in err, (part, err)
    assert not out.exists()  # refused before anything was written or simulated
    # the next tune into the same folder, with other settings, is not refused
    code, stdout, err = run_cli(capsys, "tune", "--controller", "examples.my_pd:MyPD",
                                "--gains", "scalar", "--trials", "2", "--out", str(out),
                                *FAST_CLI)
    assert code == 0, err
    best = json.loads((out / "best_params.json").read_text())
    assert best["gains"] == "scalar" and best["trials"] == 2


def test_a_tune_failing_before_its_first_trial_leaves_nothing_that_refuses_the_next(
        capsys, tmp_path, monkeypatch):
    (tmp_path / "boomlaw.py").write_text(textwrap.dedent("""
        from examples.my_pd import MyPD

        class Boom(MyPD):
            def compute(self, e, de, dt, out):
                raise RuntimeError("boom")
    """))
    monkeypatch.syspath_prepend(str(ROOT))
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "t"
    out.mkdir()
    (out / "notes.txt").write_text("mine")  # not the tune's: kept
    code, _, err = run_cli(capsys, "tune", "--controller", "boomlaw:Boom", "--trials", "2",
                           "--out", str(out), *FAST_CLI)
    assert code == 1 and "compute() raised RuntimeError: boom" in err, err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    code, _, err = run_cli(capsys, "tune", "--controller", "pd", "--trials", "1",
                           "--out", str(out), *FAST_CLI)
    assert code == 0, err
    # a refused start removes nothing of a tune that completed trials
    code, _, err = run_cli(capsys, "tune", "--controller", "pd", "--trials", "1", "--seed",
                           "1", "--out", str(out), *FAST_CLI)
    assert code == 2 and "holds a tune with other settings" in err
    assert (out / "tune_settings.json").is_file() and (out / "best_params.json").is_file()


def test_tune_has_a_default_folder_reports_degrees_and_says_when_the_defaults_won(
        capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # the overall chatter bound of the first study (1 N·m; the per-joint share is not defined
    # on ideal hardware, which has no torque limits)
    code, out, err = run_cli(capsys, "tune", "--controller", "pd", "--trials", "1",
                             "--chatter-bound", "1", *FAST_CLI)
    assert code == 0, err
    best = json.loads((tmp_path / "out" / "tune_pd" / "best_params.json").read_text())
    assert best["best_trial"] == 0  # one trial: the defaults themselves
    deg = f"{math.degrees(best['objective']):.6g} deg"
    # on ideal hardware the defaults' chatter breaks the bound: said, not a 700° "objective"
    assert not best["default_feasible"]
    assert f"objective (mean RMS error) {deg} (defaults: infeasible); feasible: NO" in out
    assert "no trial beat the defaults (trial 0): the defaults are reported" in out


def _sans_timing(x):
    if isinstance(x, dict):
        return {k: _sans_timing(v) for k, v in x.items()
                if k not in ("wall_time_s", "profile", "compute_us_per_step", "seconds")}
    if isinstance(x, list):
        return [_sans_timing(v) for v in x]
    return x


def test_a_study_run_law_by_law_in_processes_equals_one_run_in_this_process(tmp_path):
    # the batch backend on two cores runs the laws two at a time in pool processes, one
    # thread each; workers=1 runs them one after the other here: the same study, number for
    # number, and DIR/test_runs.csv holds every law's test runs
    kw = dict(trials=3, test_size=4, duration_s=0.3, hold_s=0.1, train="random:4",
              controllers=("pd", "smc", "flc"), backend="batch", tune_seeds=2)
    pooled = study(tmp_path / "pool", workers=2, **kw)
    here = study(tmp_path / "here", workers=1, **kw)
    assert _sans_timing(pooled) == _sans_timing(here)
    assert "tuning, test and paper-scenario runs" in pooled["profile"]["stages_s"]
    for d in ("pool", "here"):
        with open(tmp_path / d / "test_runs.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert sorted({r["controller"] for r in rows}) == ["flc", "pd", "smc"]
        per_law = sum(len((tmp_path / d / f"tune_{c}_groups" / "test_runs.csv").read_text()
                          .splitlines()) - 1 for c in ("pd", "smc", "flc"))
        # the second tune seed runs its tuned parameters only
        seed_1 = sum(len((tmp_path / d / f"tune_{c}_groups_s1" / "test_runs.csv").read_text()
                         .splitlines()) - 1 for c in ("pd", "smc", "flc"))
        assert per_law <= 3 * 3 * 4  # default, tuned, tight (equal ones once)
        assert len(rows) <= per_law + seed_1 and seed_1 == 3 * 4


def test_a_killed_pooled_study_leaves_no_process_and_resumes_to_the_same_study(tmp_path):
    from conftest import wait_gone

    def cmd(out):
        return [sys.executable, "-m", "pumactl", "study", "--out", str(out), "--trials", "6",
                "--test-size", "4", "--train", "random:4", "--duration", "0.3", "--hold",
                "0.1", "--controllers", "pd,smc,flc", "--workers", "2", "--tune-seeds", "1"]

    subprocess.run(cmd(tmp_path / "ref"), check=True, capture_output=True, timeout=300)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(cmd(killed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # kill once a law's tune has runs in its table
        if any(p.read_text().count("\n") > 4 for p in killed.glob("tune_*/runs.csv")):
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert wait_gone(proc.pid, 20) == []  # the pool's processes end with the study
    assert not (killed / "study.json").exists()  # it really was interrupted
    subprocess.run(cmd(killed), check=True, capture_output=True, timeout=300)
    a = json.loads((tmp_path / "ref" / "study.json").read_text())
    b = json.loads((killed / "study.json").read_text())
    assert _sans_timing(a) == _sans_timing(b)
