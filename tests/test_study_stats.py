"""The study's definitions pinned: the numeric damping rule for every law (against the closed
form, the observer at gain 0 against PD-CTC), the tie margin, equivalence (TOST, Holm) and the
constrained table in which a run that breaks a training constraint loses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pumactl import stats
from pumactl.constraints import Constraints, loop_damping
from pumactl.controllers.registry import BUILTIN
from pumactl.damping import closed_loop_damping
from pumactl.draws import held_out_set, scenario_spec
from pumactl.hardware import PUMA_TORQUE_LIMITS_NM
from pumactl.study import _broken, damping

# ------------------------------------------------------------------ damping


@pytest.mark.parametrize("params", [
    {},                                                    # a double real pole: ζ = 1
    {"kp": 8476.0, "kv": 14.0},                            # the first study's ringing PD
    {"kp": [400, 300, 100, 900, 50, 2500], "kv": [5, 50, 2, 60, 20, 10]},
])
def test_numeric_damping_of_pd_ctc_is_the_closed_form(params):
    closed = loop_damping("pd", params)["zeta"]
    numeric = closed_loop_damping("pd", params)
    assert abs(numeric["zeta"] - closed) <= 1e-6
    assert numeric["law_states"] == []  # PD has no state
    assert len(numeric["zeta_per_point"]) == 3


@pytest.mark.parametrize("params", [
    {},
    {"kp": 100.0, "kv": 1.0, "ki": 500.0},                 # unstable: ζ < 0
    {"kp": [300, 200, 100, 50, 50, 50], "kv": [5, 10, 20, 30, 1, 2],
     "ki": [10, 100, 500, 0, 30, 1000]},
])
def test_numeric_damping_of_pid_ctc_is_the_closed_form_with_its_integrator(params):
    closed = loop_damping("pid", params)["zeta"]
    numeric = closed_loop_damping("pid", params)
    assert abs(numeric["zeta"] - closed) <= 1e-6
    # the integral is the law's state (a joint without integral action drops its own)
    ki = np.broadcast_to(np.asarray(params.get("ki", 200.0), dtype=float), (6,))
    assert numeric["law_states"] == [f"integral[{j}]" for j in range(6) if ki[j] != 0.0]


def test_the_observer_at_gain_zero_has_pd_ctcs_damping_and_its_integral_is_dropped():
    for kp, kv in ((100.0, 20.0), (900.0, 9.0)):
        pd = closed_loop_damping("pd", {"kp": kp, "kv": kv})
        dob = closed_loop_damping("dob", {"kp": kp, "kv": kv, "k_o": 0.0})
        assert dob["zeta"] == pytest.approx(pd["zeta"], abs=1e-12)
        assert dob["law_states"] == []  # at gain 0 nothing reads the observer's integral
    # with a gain the observer's integral is a state of the loop, and it changes ζ
    dob = closed_loop_damping("dob", {"kp": 900.0, "kv": 9.0, "k_o": 50.0})
    assert dob["law_states"] == [f"_integral[{j}]" for j in range(6)]
    assert dob["zeta"] != pytest.approx(closed_loop_damping("pd", {"kp": 900.0,
                                                                   "kv": 9.0})["zeta"])


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_every_builtin_law_has_a_finite_damping_ratio(name):
    d = damping(name, {})
    assert math.isfinite(d["zeta"]) and -1.0 <= d["zeta"] <= 1.0
    # torque laws through loop_damping too (the tuner's check): no more "not defined"
    assert loop_damping(name, {})["zeta"] == pytest.approx(d["zeta"], abs=1e-6)
    if BUILTIN[name].kind == "outer":
        assert d["closed_form"] == pytest.approx(d["zeta"], abs=1e-6)
    else:
        assert d["closed_form"] is None


@pytest.mark.parametrize("name", ["adaptive", "adaptive_ctc"])
def test_the_adaptive_laws_estimate_is_held(name):
    d = closed_loop_damping(name, {})
    assert not any(s.startswith("theta_hat") for s in d["law_states"])


@pytest.mark.parametrize("name", ["adaptive", "adaptive_ctc"])
def test_one_evaluation_of_the_loop_leaves_the_held_estimate_where_it_was(name):
    # held means held for every evaluation of the Jacobian: the estimate a step moves is
    # put back, so the columns do not depend on the order they are computed in
    from pumactl import damping as dm
    from pumactl.params import Q_GOAL_RAD, Q_ZERO_RAD
    from pumactl.trajectory import jtraj

    loop = dm._Loop(name, {}, 0.001, dm.load_model(scene=False, visual=False))
    qr, qdr, qddr = jtraj(Q_ZERO_RAD, Q_GOAL_RAD, np.linspace(0.0, 5.0, 5001))
    ref = (qr[300], qdr[300], qddr[300])
    loop.step(0.0, qr[0], qdr[0], ref)
    loop.freeze()
    before = [np.array(getattr(o, n)) for o, n in dm._held(loop.law)]
    assert before and before[0].size == 60
    x = np.concatenate([qr[300] + 1e-3, qdr[300] - 2e-3])  # off the path: the estimate moves
    loop.map(0.3, x, loop.sigma(), ref)
    after = [np.array(getattr(o, n)) for o, n in dm._held(loop.law)]
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))
    law_step = dm._Loop(name, {}, 0.001, dm.load_model(scene=False, visual=False))
    law_step.step(0.0, qr[0], qdr[0], ref)
    law_step.step(0.3, x[:6], x[6:], ref)  # a real step does move it
    assert not np.array_equal(getattr(law_step.law, dm._held(law_step.law)[0][1]), before[0])


@pytest.mark.parametrize("name, params", [("dob", {"kp": 900.0, "kv": 9.0, "k_o": 50.0}),
                                          ("pid", {"kp": 400.0, "kv": 30.0, "ki": 900.0}),
                                          ("adaptive_ctc", {"kp": 900.0, "kv": 20.0})])
def test_the_jacobian_without_the_constants_columns_is_the_full_ones_where_read(name, params):
    # the law's constants (gains, a table) are not differentiated: what the rule reads of
    # the Jacobian — the kept states and their rows and columns — is the full one's bit for
    # bit, and the constants' rows are the identity
    from pumactl import damping as dm
    from pumactl.params import Q_GOAL_RAD, Q_ZERO_RAD
    from pumactl.trajectory import jtraj

    loop = dm._Loop(name, params, 0.001, dm.load_model(scene=False, visual=False))
    qr, qdr, qddr = jtraj(Q_ZERO_RAD, Q_GOAL_RAD, np.linspace(0.0, 5.0, 5001))
    for k in range(1001):
        loop.step(k * 0.001, qr[k], qdr[k], (qr[k], qdr[k], qddr[k]))
        if not loop.slots:
            loop.freeze()
    x, ref = np.concatenate([qr[1000], qdr[1000]]), (qr[1000], qdr[1000], qddr[1000])
    pruned = dm._jacobian(loop, 1.0, x, ref)
    z = np.concatenate([x, loop.sigma()])
    steps = np.concatenate([np.full(12, dm._H_X),
                            dm._H_SIGMA * np.maximum(np.abs(loop.sigma()), 1.0)])
    full = np.zeros_like(pruned)
    for i in range(z.size):
        zp, zm = z.copy(), z.copy()
        zp[i] += steps[i]
        zm[i] -= steps[i]
        fp = np.concatenate(loop.map(1.0, zp[:12], zp[12:], ref))
        fm = np.concatenate(loop.map(1.0, zm[:12], zm[12:], ref))
        full[:, i] = (fp - fm) / (2.0 * steps[i])
    keep = dm._kept_states(full)
    assert dm._kept_states(pruned) == keep
    if name != "adaptive_ctc":
        assert keep  # the observer's integral, the PID's integrator
    idx = list(range(12)) + [12 + i for i in keep]
    assert np.array_equal(pruned[np.ix_(idx, idx)], full[np.ix_(idx, idx)])
    constant = [12 + i for i in np.flatnonzero(dm._constants(loop, 1.0, z, steps, ref))]
    assert len(constant) >= 12  # at least the gains
    assert not set(constant) & {12 + i for i in keep}
    for i in constant:
        assert np.array_equal(pruned[i], np.eye(z.size)[i])
        assert np.allclose(full[i], np.eye(z.size)[i], atol=1e-7)


def test_damping_points_are_checked():
    with pytest.raises(ValueError, match="points"):
        closed_loop_damping("pd", {}, points=(0.0, 1.5))


# ------------------------------------------------------------------ ties and equivalence


def test_a_tie_is_within_the_margin_on_the_log_ratio():
    b = np.ones(4)
    a = np.array([1.0, 1.0099, 1.0101, 1 / 1.0099])  # symmetric on the log ratio
    assert stats.win_scores(a, b, 0.01).tolist() == [0.5, 0.5, 0.0, 0.5]
    assert stats.win_scores(a, b).tolist() == [0.5, 0.0, 0.0, 1.0]  # margin 0: equality
    with pytest.raises(ValueError, match="tie margin.*-0.1"):
        stats.win_scores(a, b, -0.1)
    with pytest.raises(ValueError, match="tie margin"):
        stats.pairwise({"a": a, "b": b}, margin=1.0)


def test_a_law_against_itself_is_equivalent_not_merely_no_difference():
    x = np.random.default_rng(3).lognormal(-5.0, 0.5, 40)
    p = stats.pairwise({"a": x, "b": x.copy()})["a_vs_b"]
    assert p["ties"] == 40 and p["win_rate"] == 0.5
    assert p["p_equivalence"] == pytest.approx(0.5 ** 40)  # every log ratio inside ±δ
    assert p["decision"] == stats.EQUIVALENT and p["tie_margin"] == stats.TIE_MARGIN
    # margin 0: nothing is equivalent and only exact equality ties
    p0 = stats.pairwise({"a": x, "b": x.copy()}, margin=0.0)["a_vs_b"]
    assert p0["decision"] == stats.NO_DIFFERENCE and p0["p_equivalence"] == 1.0


def test_equivalence_is_two_one_sided_sign_tests_and_holm_corrected():
    b = np.ones(10)
    a = b * np.exp(np.array([0.005] * 9 + [0.05]))  # 9 inside +-ln 1.01, one above
    # H0-: r <= -d: all 10 above -d -> 0.5^10; H0+: r >= d: 9 of 10 below d
    from scipy.stats import binomtest

    want = max(0.5 ** 10, binomtest(9, 10, 0.5, alternative="greater").pvalue)
    assert stats.equivalence_p(a, b, 0.01) == pytest.approx(want)
    far = b * 1.03  # 3 % worse every time: not equivalent, and b wins
    fam = stats.pairwise({"a": a, "b": b, "far": far})
    assert fam["b_vs_far"]["decision"] == "b"
    ps = [fam[k]["p_equivalence"] for k in fam]
    assert [fam[k]["p_equivalence_holm"] for k in fam] == stats.holm(ps)


def test_default_pd_ctc_and_default_smc_are_the_same_law_and_tie(tmp_path):
    """Inside its boundary layer the default SMC is PD-CTC: on the quick study's 12 test
    scenarios (drawn moves and disturbance directions) 10 paired runs agree to < 1e-6
    relative (float noise, which ties only at equality scored as wins and losses), two leave
    the layer (a large disturbance) and differ by 26 % and 160 % in log ratio (~40 % on the
    paper's move before the moves were drawn). Now the 10 are ties and the pair is
    equivalent."""
    from pumactl.sweep import run_sweep

    scenarios = held_out_set(12, seed=0)
    rms = {}
    for c in ("pd", "smc"):
        specs = [scenario_spec(c, sc, {}, duration_s=5.0, hold_s=1.0) for sc in scenarios]
        rows = run_sweep(specs, tmp_path / f"{c}.csv", backend="serial", progress=False)
        by_key = {r["key"]: r for r in rows}
        rms[c] = np.array([float(by_key[s.key()]["rms_error_rad"]) for s in specs])
    r = np.log(rms["pd"] / rms["smc"])
    same = np.abs(r) < 1e-6
    assert same.sum() == 10 and np.all(np.abs(r[~same]) > 0.2)
    strict = stats.pairwise(rms, margin=0.0)["pd_vs_smc"]
    assert strict["ties"] < 12 - 2  # at float equality the same law "wins" and "loses"
    p = stats.pairwise(rms)["pd_vs_smc"]
    assert p["ties"] == 10 and p["wins"] + p["losses"] == 2
    assert p["decision"] == stats.EQUIVALENT


# ------------------------------------------------------------------ constraint breakers lose


def test_a_run_that_breaks_a_constraint_loses_whatever_its_error():
    a = np.array([0.01, 0.01, 0.03, 0.03])
    b = np.array([0.02, 0.02, 0.02, 0.02])
    broken_a = [True, False, True, False]
    broken_b = [False, True, True, False]
    # a broken and better: loses; b broken: a wins; both broken: by error; neither: by error
    assert stats.win_scores(a, b, 0.01, broken_a, broken_b).tolist() == [0.0, 1.0, 0.0, 0.0]
    fam = stats.pairwise({"a": a, "b": b}, broken={"a": broken_a, "b": broken_b})
    assert fam["a_vs_b"]["wins"] == 1 and fam["a_vs_b"]["losses"] == 3
    with pytest.raises(ValueError, match="broken"):
        stats.pairwise({"a": a, "b": b}, broken={"a": broken_a})


def _row(chatter_nm=0.1, sat=0.0, status="ok"):
    row = {"status": status, "rms_error_rad": 0.01 if status == "ok" else math.nan,
           "saturation_fraction": sat, "torque_chatter_nm": chatter_nm}
    row.update({f"torque_chatter_nm_j{j}": chatter_nm for j in range(1, 7)})
    return row


def test_which_test_runs_break_a_training_constraint():
    rows = [_row(), _row(chatter_nm=0.5), _row(sat=0.02), _row(status="diverged")]
    c = Constraints()
    assert np.max(0.5 / np.asarray(PUMA_TORQUE_LIMITS_NM)) > c.chatter_share
    assert _broken(rows, c, zeta=0.5).tolist() == [False, True, True, True]
    # ζ below the bound: a property of the parameter set, so every run breaks it
    assert _broken(rows, c, zeta=0.2).tolist() == [True] * 4
    assert _broken(rows, Constraints(damping_min=None), zeta=0.2).tolist() == \
        [False, True, True, True]


# ------------------------------------------------------------------ repeated tunes


def test_a_study_tunes_every_law_from_several_seeds_and_settles_a_pair_only_if_all_agree(
        tmp_path):
    from pumactl.study import UNSETTLED, study

    data = study(tmp_path, trials=2, test_size=4, duration_s=0.3, hold_s=0.1,
                 train="random:4", gains=("scalar",), backend="batch", workers=1,
                 controllers=("pd", "flc"), tune_seeds=2, seed=5)
    assert data["settings"]["tune_seeds"] == 2
    st = data["structures"]["scalar"]
    test = set(data["test_seeds"]["run_seeds"]) | set(data["test_seeds"]["noise_seeds"])
    for c, entry in st["controllers"].items():
        tunes = entry["tunes"]
        assert [t["seed"] for t in tunes] == [5, 6]
        assert [t["folder"] for t in tunes] == [f"tune_{c}_scalar", f"tune_{c}_scalar_s1"]
        assert (tmp_path / f"tune_{c}_scalar_s1" / "best_params.json").is_file()
        # each tune its own training draw, disjoint from the other's and from the test set
        draws = [{x for sc in t["training_scenarios"] for x in (sc["seed"], sc["noise_seed"])}
                 for t in tunes]
        assert len(draws[0]) == len(draws[1]) == 8  # random:4, two seeds each
        assert not draws[0] & draws[1] and not (draws[0] | draws[1]) & test
        assert tunes[0]["train_objective"] == entry["train_objective"]
        obj = [t["train_objective"] for t in tunes]
        med = [t["test_median_rms_error_rad"] for t in tunes]
        assert entry["spread"] == {"n": 2, "train_objective_rad": [min(obj), max(obj)],
                                   "test_median_rms_error_rad": [min(med), max(med)]}
        assert all(math.isfinite(t["damping"]) for t in tunes)
    assert st["pairwise_per_seed"][0] == st["pairwise_constrained"]["tuned"]
    per = st["seed_decisions"]["pd_vs_flc"]["per_seed"]
    assert per == [t["pd_vs_flc"]["decision"] for t in st["pairwise_per_seed"]]
    want = per[0] if per[0] == per[1] else UNSETTLED
    assert st["seed_decisions"]["pd_vs_flc"]["decision"] == want
    assert "tuned 2 times (seeds 5, 6" in data["verdict"]
    md = (tmp_path / "index.md").read_text()
    assert "(2 tunes)" in md and "→" in md


def test_tune_seeds_must_be_a_whole_number(tmp_path):
    from pumactl.study import study

    with pytest.raises(ValueError, match="tune_seeds must be an integer >= 1, got 0"):
        study(tmp_path, tune_seeds=0, controllers=("pd", "flc"))


@pytest.mark.parametrize("argv, match", [
    (["--tune-seeds", "0"], "--tune-seeds must be >= 1, got 0"),
    (["--tie-margin", "1.5"], "--tie-margin must be a fraction in [0, 1), got 1.5"),
    (["--tie-margin", "nan"], "--tie-margin must be a fraction in [0, 1), got nan"),
])
def test_study_cli_refuses_bad_seeds_and_margins_in_one_line(capsys, tmp_path, argv, match):
    from conftest import run_cli

    code, out, err = run_cli(capsys, "study", "--out", str(tmp_path / "s"), *argv)
    assert code == 2 and len(err.strip().splitlines()) == 1 and match in err, err
    assert not (tmp_path / "s").exists()


# ------------------------------------------------------------------ stratified training draws


@pytest.mark.parametrize("seed", [0, 1, 2, 7])
@pytest.mark.parametrize("n", [4, 5, 8, 13])
def test_every_training_set_of_four_or_more_holds_every_disturbance_kind(seed, n):
    from collections import Counter

    from pumactl.draws import DISTURBANCE_KINDS, draw_scenarios, random_training_set

    train = random_training_set(n, seed)
    counts = Counter(s["kind"] for s in train)
    assert set(counts) == set(DISTURBANCE_KINDS)
    assert max(counts.values()) - min(counts.values()) <= 1
    # only the kinds and move families are stratified: every other draw is the
    # unstratified one's
    plain = draw_scenarios(n, seed, 4099, (2**62, 2**63 - 1))
    skip = ("kind", "disturbance_scale", "disturbance_kind", "noise_scale", "move",
            "move_family", "duration_s", "peak_speed_ratio", "speed_class")
    assert [{k: v for k, v in s.items() if k not in skip} for s in train] == \
        [{k: v for k, v in s.items() if k not in skip} for s in plain]
    for s in train:  # the amplitude goes to the kind's field, as in the test set
        amp = s["noise_scale"] if s["kind"] == "noise" else s["disturbance_scale"]
        assert 0.0 <= amp <= 0.5
        assert (s["noise_scale"] == 0.0) == (s["kind"] != "noise")


def test_the_test_set_is_still_drawn_independently():
    from pumactl.draws import _TEST_STREAM, TEST_SEEDS, draw_scenarios

    assert held_out_set(40, 3) == draw_scenarios(40, 3, _TEST_STREAM, TEST_SEEDS)


def test_a_plugins_tune_folder_has_no_colon():
    """A plugin's ``package.module:ClassName`` names its study folders without the colon that
    Windows refuses, as its heat maps and videos do; distinct laws keep distinct folders."""
    from pumactl.study import tune_folder

    assert tune_folder("examples.my_pdg:MyPDG", "groups") == "tune_examples.my_pdg-MyPDG_groups"
    assert tune_folder("examples.my_pdg:MyPDG", "groups", 2) == \
        "tune_examples.my_pdg-MyPDG_groups_s2"
    assert tune_folder("pd", "scalar", 1) == "tune_pd_scalar_s1"
    with pytest.raises(ValueError, match="unknown controller"):
        tune_folder("no_such_law", "groups")
