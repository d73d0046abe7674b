"""The study, version 2: the definitions it rests on, each with a case that fails if it is wrong.

Gain-structure expansion, the constraints (per-joint chatter against each joint's torque
limit, the linearised loop's damping ratio, saturation), Holm–Bonferroni, the Wilson interval,
the median ratio, the search's convergence and near-bound checks, the random training set's
seeds, PID anti-windup, the FLC's behaviour where e and ė share a sign, and a small tune with
groups gains whose per-joint parameters run through ``simulate --params``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import run_cli

from pumactl import stats
from pumactl.constraints import Constraints, check_runs, linearised_gains, loop_damping
from pumactl.controllers.registry import BUILTIN, Tunable, get_controller
from pumactl.draws import TEST_SEEDS, TRAIN_SEEDS, held_out_set, random_training_set
from pumactl.gain_structure import assemble, expand, flatten
from pumactl.hardware import PUMA_TORQUE_LIMITS_NM
from pumactl.tune import (
    DIVERGED,
    INFEASIBLE,
    RULED_OUT,
    converged,
    evaluate,
    near_bound,
    parse_train,
    penalty,
    recompute_objective,
    search_space,
    tune,
)

FAST = {"duration_s": 0.3, "hold_s": 0.1, "hardware": "ideal", "backend": "serial"}


# ------------------------------------------------------------------- gain structure

def test_groups_expand_every_tunable_into_arm_and_wrist_and_assemble_per_joint():
    tunables = (Tunable("a", 1.0, 10.0), Tunable("b", 0.1, 5.0, log=False))
    space = expand(tunables, "groups")
    assert [sp.name for sp in space] == ["a__arm", "a__wrist", "b__arm", "b__wrist"]
    assert [sp.joints for sp in space[:2]] == [(0, 1, 2), (3, 4, 5)]
    assert space[1].tunable is tunables[0]  # the group keeps its tunable's range and scale
    params = assemble({"a__arm": 2.0, "a__wrist": 7.0, "b__arm": 0.5, "b__wrist": 4.0},
                      tunables, "groups")
    assert params == {"a": [2.0, 2.0, 2.0, 7.0, 7.0, 7.0], "b": [0.5, 0.5, 0.5, 4.0, 4.0, 4.0]}
    assert flatten(params, tunables, "groups") == {"a__arm": 2.0, "a__wrist": 7.0,
                                                   "b__arm": 0.5, "b__wrist": 4.0}
    # scalar keeps the names and gives numbers; joint gives one value per joint
    assert [sp.name for sp in expand(tunables, "scalar")] == ["a", "b"]
    assert assemble({"a": 3.0, "b": 1.0}, tunables, "scalar") == {"a": 3.0, "b": 1.0}
    joint = expand(tunables, "joint")
    assert len(joint) == 12 and joint[4].name == "a__j5" and joint[4].joints == (4,)
    values = {sp.name: float(i + 1) for i, sp in enumerate(joint)}
    assert assemble(values, tunables, "joint")["b"] == [7.0, 8.0, 9.0, 10.0, 11.0, 12.0]
    # a log-scale tunable's group value from unequal joints is their geometric mean
    assert flatten({"a": [1, 4, 16, 2, 2, 2], "b": 1.0}, tunables, "groups")["a__arm"] == \
        pytest.approx(4.0)
    # a scalar of the whole law (an adaptation gain) stays one value under every structure
    whole = (Tunable("kp", 1.0, 10.0), Tunable("gamma", 0.1, 5.0, per_joint=False))
    assert [sp.name for sp in expand(whole, "groups")] == ["kp__arm", "kp__wrist", "gamma"]
    assert assemble({"kp__arm": 2.0, "kp__wrist": 3.0, "gamma": 0.5}, whole, "groups") == \
        {"gamma": 0.5, "kp": [2.0, 2.0, 2.0, 3.0, 3.0, 3.0]}
    with pytest.raises(ValueError, match="gain structure must be one of"):
        expand(tunables, "pairs")


@pytest.mark.parametrize("name", list(BUILTIN))
def test_every_builtin_law_expands_its_declared_tunables_and_builds_per_joint(name):
    entry = get_controller(name)
    space = expand(entry.tunable, "groups")
    assert len(space) == sum(2 if t.per_joint else 1 for t in entry.tunable)
    values = {sp.name: math.sqrt(sp.tunable.low * sp.tunable.high) for sp in space}
    law = entry.make(**assemble(values, entry.tunable, "groups"))
    assert law is not None


def test_declared_ranges_hold_the_audits_wrist_gain():
    kp = get_controller("pd").tunable_by_name()["kp"]
    assert kp.contains([8076.0] * 3 + [42065.0] * 3)
    from pumactl.gain_structure import SearchParam

    sp = SearchParam("kp__wrist", kp, (3, 4, 5))
    assert near_bound({"kp__wrist": 42065.0}, [sp]) == []
    assert near_bound({"kp__wrist": 0.95 * kp.high}, [sp]) == ["kp__wrist"]


# ------------------------------------------------------------------- constraints

def _row(chatter_j, sat=0.0, status="ok", rms=0.01):
    row = {"status": status, "rms_error_rad": rms if status == "ok" else math.nan,
           "saturation_fraction": sat,
           "torque_chatter_nm": float(np.sqrt(np.mean(np.square(chatter_j))))}
    row.update({f"torque_chatter_nm_j{j + 1}": float(c) for j, c in enumerate(chatter_j)})
    return row


def test_chatter_is_bounded_per_joint_relative_to_its_torque_limit():
    lim = PUMA_TORQUE_LIMITS_NM
    c = Constraints()  # 1 % of each joint's limit
    # 0.25 N·m on joint 5 is 1.24 % of its 20.1 N·m: broken; on joint 1 (97.6 N·m) it is not
    wrist = _row([0.1, 0.1, 0.1, 0.1, 0.25, 0.1])
    arm = _row([0.25, 0.1, 0.1, 0.1, 0.1, 0.1])
    assert check_runs([wrist], c, lim)["violations"] == ["chatter"]
    assert check_runs([arm], c, lim)["violations"] == []
    assert check_runs([wrist], c, lim)["chatter_share"] == pytest.approx(0.25 / 20.1)
    # 1.5 N·m on joint 2 (0.8 % of 186.4) is fine although its overall RMS exceeds 0.6 N·m
    big_arm = _row([0.5, 1.5, 0.5, 0.05, 0.05, 0.05])
    assert check_runs([big_arm], c, lim)["violations"] == []
    assert check_runs([big_arm], Constraints(chatter_nm=0.6), lim)["violations"] == ["chatter"]
    # saturation: 1 % allowed, 1.1 % not; a diverged run is its own violation
    assert check_runs([_row([0.1] * 6, sat=0.01)], c, lim)["violations"] == []
    assert check_runs([_row([0.1] * 6, sat=0.011)], c, lim)["violations"] == ["saturation"]
    res = check_runs([_row([0.1] * 6), _row([0.1] * 6, status="diverged")], c, lim)
    assert res["diverged"] == 1 and res["per_run"] == [[], ["diverged"]]
    # the damping bound is a property of the parameter set
    assert check_runs([arm], c, lim, damping=0.29)["violations"] == ["damping"]
    assert check_runs([arm], c, lim, damping=0.31)["violations"] == []


def test_a_trial_the_damping_bound_rules_out_ranks_below_every_simulated_trial():
    """A trial ruled out by ζ before any run ranks below every simulated one, whatever it
    broke. Scored alike, a trial just under the damping bound (its chatter and saturation
    unknown, counted as zero) beat simulated trials that broke a torque bound, and the fuzzy
    PID's search stayed under the bound. Simulated trials keep 10 + their summed excess."""
    lim, c = PUMA_TORQUE_LIMITS_NM, Constraints()
    worst = [_row([3.0 * x for x in lim], sat=1.0) for _ in range(8)]  # 8 runs, all broken
    mild = [_row([0.1] * 6, sat=0.02)]
    feasible = [_row([0.1] * 6, rms=0.5)]
    ruled_out = evaluate([], c, lim, damping=0.2967)  # 1.1 % under ζ ≥ 0.3
    o_worst = evaluate(worst, c, lim, damping=0.8)["objective"]
    o_mild = evaluate(mild, c, lim, damping=0.8)["objective"]
    o_div = evaluate([_row([0.1] * 6, status="diverged")], c, lim, damping=0.8)["objective"]
    o_ok = evaluate(feasible, c, lim, damping=0.8)
    assert o_ok["feasible"] and o_ok["objective"] == pytest.approx(0.5)
    assert o_ok["objective"] < INFEASIBLE < o_mild < DIVERGED == o_div < o_worst
    assert o_worst < ruled_out["objective"] and o_div < ruled_out["objective"]
    assert ruled_out["violation"] == "damping" and not ruled_out["feasible"]
    # simulated: 10 + the summed relative excess (0.02 saturation against 1 %: excess 1)
    assert o_mild == pytest.approx(INFEASIBLE + 1.0)
    assert penalty(1e12) == 0.5 * RULED_OUT < penalty(0.0, simulated=False) == RULED_OUT
    assert penalty(0.5, simulated=False) == RULED_OUT + 0.5


def test_damping_ratio_of_the_linearised_loop():
    rng = np.random.default_rng(3)
    for _ in range(5):
        kp, kv = float(rng.uniform(50, 5e4)), float(rng.uniform(1, 50))
        zeta = kv / (2.0 * math.sqrt(kp))
        if zeta < 1:
            assert loop_damping("pd", {"kp": kp, "kv": kv})["zeta"] == pytest.approx(zeta,
                                                                                    rel=1e-6)
    # the first study's tuned PD: poles −7.0 ± 91.8j
    assert loop_damping("pd", {"kp": 8476.0, "kv": 14.0})["zeta"] == pytest.approx(0.076,
                                                                                 abs=1e-3)
    # PID: the roots of s³ + Kv s² + Kp s + Ki; the default's slow pair −3.10 ± 2.21j
    roots = np.roots([1.0, 20.0, 100.0, 200.0])
    want = float(np.min(-roots.real / np.abs(roots)))
    assert loop_damping("pid")["zeta"] == pytest.approx(want, rel=1e-6)
    assert want == pytest.approx(3.10 / math.hypot(3.10, 2.21), abs=2e-3)
    # an unstable PID (Ki > Kp·Kv) has a negative ratio
    assert loop_damping("pid", {"kp": 100.0, "kv": 1.0, "ki": 500.0})["zeta"] < 0
    # the FLC is probed through its small-signal slopes: matched to PD 100/20, ζ = 1
    g = linearised_gains(get_controller("flc").make())
    np.testing.assert_allclose(g["kp"], 100.0, rtol=1e-6)
    np.testing.assert_allclose(g["kv"], 20.0, rtol=1e-6)
    np.testing.assert_array_equal(g["ki"], 0.0)
    g = linearised_gains(get_controller("fpid").make(ki=50.0))
    np.testing.assert_allclose(g["ki"], 50.0, rtol=1e-6)


# ------------------------------------------------------------------- statistics

def test_holm_adjusted_p_values_by_hand():
    # sorted 0.005, 0.01, 0.03, 0.04 -> 4·0.005, 3·0.01, 2·0.03, max(1·0.04, 0.06)
    assert stats.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert stats.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])  # monotone: never below 2·0.5
    assert stats.holm_levels([0.01, 0.04, 0.03, 0.005], 0.05) == pytest.approx(
        [1 - 0.05 / 3, 1 - 0.05 / 1, 1 - 0.05 / 2, 1 - 0.05 / 4])


def test_wilson_interval_equals_scipy_and_does_not_collapse_at_the_ends():
    from scipy.stats import binomtest

    for k, n in ((0, 40), (17, 40), (40, 40), (3, 7)):
        ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        lo, hi = stats.wilson_interval(k, n)
        assert lo == pytest.approx(ref.low, abs=1e-12) and hi == pytest.approx(ref.high,
                                                                             abs=1e-12)
    lo, hi = stats.wilson_interval(60, 60)
    assert 0.9 < lo < 0.95 and hi == pytest.approx(1.0)  # not [100, 100]
    lo, hi = stats.wilson_interval(0, 60)
    assert lo == pytest.approx(0.0) and 0.05 < hi < 0.1
    w = stats.win_rate(np.ones(60), np.full(60, 2.0))
    assert w["win_rate"] == 1.0 and w["ci"][0] < 0.95


def test_median_ratio_and_pairwise_decisions():
    rng = np.random.default_rng(5)
    b = rng.lognormal(0.0, 0.5, 200)
    a = 0.8 * b * rng.lognormal(0.0, 0.05, 200)
    mr = stats.median_ratio(a, b, seed=1)
    assert mr["median_ratio"] == pytest.approx(float(np.median(a / b)))
    assert mr["ci"][0] < 0.8 * 1.01 and mr["ci"][1] > 0.8 * 0.99 and mr["ci"][1] < 0.85
    noise = b * rng.lognormal(0.0, 0.5, 200)
    fam = stats.pairwise({"a": a, "b": b, "c": noise}, seed=1)
    assert fam["a_vs_b"]["decision"] == "a"
    assert fam["b_vs_c"]["decision"] == stats.NO_DIFFERENCE
    assert all(f["ci_holm"][0] <= f["ci"][0] and f["ci_holm"][1] >= f["ci"][1]
               for f in fam.values())  # Holm's intervals are at least as wide
    # a diverged run loses to any finished run and counts at DIVERGED_RAD in the ratio
    w = stats.win_rate([math.nan, 0.1], [0.2, 0.2])
    assert w["wins"] == 1 and w["losses"] == 1


# ------------------------------------------------------------------- search

def test_convergence_check_is_the_last_quarters_relative_gain():
    assert converged([10.0, 5.0, 4.0, 3.99])       # 0.25 % better: converged
    assert not converged([10.0, 5.0, 4.0, 3.0])    # 25 % better: not
    assert not converged([1.0, 1.0, 1.0])          # too few trials to say


def test_train_spec_and_random_training_seeds_disjoint_from_the_test_set():
    assert parse_train("random:8").label == "random:8"
    assert parse_train("random:5+paper").with_paper
    for bad in ("random", "random:0", "rand:3", "paper:2"):
        with pytest.raises(ValueError, match="train must be"):
            parse_train(bad)
    train, test = random_training_set(20, 0), held_out_set(50, 0)
    tr = {s[k] for s in train for k in ("seed", "noise_seed")}
    te = {s[k] for s in test for k in ("seed", "noise_seed")}
    assert not tr & te and len(tr) == 40
    assert all(TRAIN_SEEDS[0] <= s < TRAIN_SEEDS[1] for s in tr)
    assert all(TEST_SEEDS[0] <= s < TEST_SEEDS[1] for s in te)


def test_cmaes_tune_resumed_in_two_steps_equals_one_straight_run(tmp_path):
    a = tune("pd", trials=9, seed=2, gains="groups", sampler="cmaes", out_dir=tmp_path / "a",
             **FAST)
    tune("pd", trials=4, seed=2, gains="groups", sampler="cmaes", out_dir=tmp_path / "b",
         **FAST)
    b = tune("pd", trials=9, seed=2, gains="groups", sampler="cmaes", out_dir=tmp_path / "b",
             overwrite=True, **FAST)  # overwrite: another budget (the 4 trials are resumed)
    assert a.summary["sampler"] == "cmaes" and a.trials == b.trials
    assert len({json.dumps(t["wn__arm"]) for t in a.trials}) == 9  # CMA-ES really proposed


def test_groups_tune_writes_per_joint_params_that_simulate_accepts(tmp_path, capsys):
    r = tune("pd", trials=6, seed=0, gains="groups", out_dir=tmp_path, duration_s=0.3,
             hold_s=0.1, hardware="ideal", backend="serial",
             constraints=Constraints(damping_min=None))
    best = json.loads((tmp_path / "best_params.json").read_text())
    # searched in natural coordinates (ωn, ζ per group), the law's gains from them
    assert best["gains"] == "groups" and set(best["search_params"]) == {
        "wn__arm", "wn__wrist", "zeta__arm", "zeta__wrist"}
    kp, sp = best["params"]["kp"], best["search_params"]
    assert len(kp) == 6 and kp[:3] == [sp["wn__arm"] ** 2] * 3
    assert kp[3:] == [sp["wn__wrist"] ** 2] * 3
    assert best["params"]["kv"][3:] == [2 * sp["zeta__wrist"] * sp["wn__wrist"]] * 3
    assert r.trials[0]["wn__arm"] == r.trials[0]["wn__wrist"] == 10.0  # trial 0: defaults
    assert r.trials[0]["law_params"] == {"kp": [100.0] * 6, "kv": [20.0] * 6}
    rms = []
    for scen in best["scenarios"]:
        code, out, err = run_cli(capsys, "simulate", "--controller", "pd", "--scenario", scen,
                                 "--params", str(tmp_path / "best_params.json"), "--duration",
                                 "0.3", "--hold", "0.1", "--json")
        assert code == 0, err
        rms.append(json.loads(out)["overall"]["rms_error_rad"])
    assert float(np.mean(rms)) == best["objective"]


# ------------------------------------------------------------------- laws

def test_pid_anti_windup_clamp_is_tunable_alike_and_off_by_default():
    from pumactl.controllers.linear import PIDLaw

    pid, fpid = (get_controller(n).tunable_by_name()["integral_limit"] for n in ("pid", "fpid"))
    assert (pid.low, pid.high) == (fpid.low, fpid.high)
    assert get_controller("pid").make().integral_limit is None  # the paper's default PID
    out = np.zeros(6)
    clamped, free = PIDLaw(ki=10.0, integral_limit=0.05), PIDLaw(ki=10.0)
    for law in (clamped, free):
        for _ in range(200):  # 0.2 s of e = 1 rad
            law.compute(np.ones(6), np.zeros(6), 0.001, out)
        for _ in range(10):   # then 10 ms of e = −1 rad: the clamped one unwinds at once
            law.compute(-np.ones(6), np.zeros(6), 0.001, out)
    np.testing.assert_allclose(clamped.integral, 0.04, atol=1e-12)
    np.testing.assert_allclose(free.integral, 0.19, atol=1e-12)


def test_flc_behaves_like_a_max_where_e_and_de_share_a_sign():
    from pumactl.controllers.fuzzy.engine import make_engine

    eng = make_engine("fast")
    for x in (0.01, 0.05, 0.1, 0.2, 0.3):
        both = float(eng.evaluate(np.array([x]), np.array([x]))[0])
        e_only = float(eng.evaluate(np.array([x]), np.array([0.0]))[0])
        de_only = float(eng.evaluate(np.array([0.0]), np.array([x]))[0])
        assert both == pytest.approx(max(e_only, de_only), rel=1e-9)
        assert both == pytest.approx(0.5 * (e_only + de_only), rel=1e-9)  # not the sum


# ------------------------------------------------------------------- start points
def test_a_start_point_is_an_extra_trial_after_the_search_and_does_not_steer_it(tmp_path):
    """tune(start_from=...) evaluates the point (projected onto the structure) after the
    search: the search's trials are those of the same tune without it, the point's objective
    is its own evaluation, and the best is the better of the two."""
    kw = {"trials": 4, "seed": 1, "gains": "groups", **FAST,
          "constraints": Constraints(damping_min=None)}
    plain = tune("pd", out_dir=tmp_path / "plain", **kw)
    start = {"kp": 2500.0, "kv": 100.0}  # a scalar point: stiff, critically damped
    r = tune("pd", out_dir=tmp_path / "start", start_from=[start], **kw)
    search = [t for t in r.trials if not t["start_point"]]
    assert [{k: v for k, v in t.items() if k != "start_point"} for t in search] == \
        [{k: v for k, v in t.items() if k != "start_point"} for t in plain.trials]
    (extra,) = [t for t in r.trials if t["start_point"]]
    assert extra["trial"] == 4  # after the budget's trials 0..3
    assert extra["wn__arm"] == extra["wn__wrist"] == 50.0  # scalar -> groups: exact
    assert extra["zeta__arm"] == extra["zeta__wrist"] == 1.0
    assert extra["law_params"] == {"kp": [2500.0] * 6, "kv": [100.0] * 6}
    rms = recompute_objective("pd", start, r.summary["training_scenarios"], hardware="ideal",
                              duration_s=FAST["duration_s"], hold_s=FAST["hold_s"])
    assert extra["feasible"] and extra["objective"] == pytest.approx(float(np.mean(rms)), rel=1e-9)
    runs = (tmp_path / "start" / "runs.csv").read_text()
    again = tune("pd", out_dir=tmp_path / "start", start_from=[start], **kw)  # resumed
    assert again.trials == r.trials and (tmp_path / "start" / "runs.csv").read_text() == runs
    feasible = [t["objective"] for t in r.trials if t["feasible"]]
    assert r.summary["best_is_start_point"] == (min(feasible) == extra["objective"])
    assert r.objective == min(feasible)
    assert r.summary["trials"] == 4 and len(r.summary["start_points"]) == 1


def test_a_start_point_outside_the_declared_range_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match=r"start_from\[0\] for pd: kp__arm = 2000000.0 lies "
                                         r"outside its declared range \[1, 1e\+06\]"):
        tune("pd", trials=2, gains="groups", out_dir=tmp_path, start_from=[
            {"kp": [2e6] * 3 + [10.0] * 3, "kv": 20.0}], **FAST)
    assert not tmp_path.joinpath("tune_settings.json").exists()
    with pytest.raises(ValueError, match=r"start_from\[0\] for pd: missing parameter 'kv'"):
        tune("pd", trials=2, out_dir=tmp_path, start_from=[{"kp": 10.0}], **FAST)


def test_a_study_of_several_structures_never_reports_a_richer_one_worse_on_training(tmp_path):
    """The study runs a law's structures poorest first and hands each richer tune the poorer
    ones' tuned parameters as start points: groups' training objective <= scalar's."""
    from pumactl.study import _chains, study

    jobs = [{"controller": c, "gains": g, "trials": 1} for g in ("joint", "scalar", "groups")
            for c in ("pd", "flc")]
    assert [[j["gains"] for j in ch] for ch in _chains(jobs)] == \
        [["scalar", "groups", "joint"]] * 2
    # the guarantee is about feasible bests: 0.3 s moves saturate, chatter and hit the speed
    # limit in every trial of these 3, so those bounds are lifted here (the least-violating
    # trial, reported when none is feasible, has no such guarantee)
    data = study(tmp_path, trials=3, test_size=2, duration_s=0.3, hold_s=0.1,
                 train="random:4", controllers=("pd", "flc"), gains=("groups", "scalar"),
                 backend="batch", workers=1, tune_seeds=1,
                 constraints=Constraints(chatter_share=1.0, saturation=1.0, speed=1.0))
    for c in ("pd", "flc"):
        rich = data["structures"]["groups"]["controllers"][c]
        poor = data["structures"]["scalar"]["controllers"][c]
        assert rich["train_feasible"] and poor["train_feasible"]
        assert rich["train_objective"] <= poor["train_objective"]
        best = json.loads((tmp_path / f"tune_{c}_groups" / "best_params.json").read_text())
        assert len(best["start_points"]) == 1
        assert best["start_points"][0]["search_params"] == search_space(
            get_controller(c), "groups", "auto", 0.3).values(poor["params"])


def test_tune_cli_start_from_a_scalar_tunes_best_params(tmp_path, capsys):
    args = ["tune", "--controller", "pd", "--trials", "3", "--duration", "0.3", "--hold", "0.1",
            "--hardware", "ideal", "--backend", "serial", "--damping-min", "off"]
    code, _, err = run_cli(capsys, *args, "--out", str(tmp_path / "s"))
    assert code == 0, err
    best = tmp_path / "s" / "best_params.json"
    code, out, err = run_cli(capsys, *args, "--gains", "groups", "--start-from", str(best),
                             "--out", str(tmp_path / "g"))
    assert code == 0, err
    assert "best of 3 trials and 1 start point" in out
    g = json.loads((tmp_path / "g" / "best_params.json").read_text())
    s = json.loads(best.read_text())
    assert g["objective"] <= s["objective"]
    assert g["start_points"][0]["search_params"] == search_space(
        get_controller("pd"), "groups", "auto", None).values(s["params"])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"kp": 1e9, "kv": 20.0}))
    code, _, err = run_cli(capsys, *args, "--start-from", str(bad), "--out", str(tmp_path / "b"))
    assert code == 2 and "--start-from:" in err and "kp" in err and "\n" not in err.strip()
