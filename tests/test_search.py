"""The tuner's search: natural coordinates (the damping bound as a box bound), IPOP-CMA-ES
restarts with their stopping rule, resume by replay, and ``--params`` in either coordinates."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pumactl.constraints import linearised_gains, loop_damping
from pumactl.controllers import coordinates
from pumactl.controllers.registry import get_controller
from pumactl.ipop import RESTART_GAIN, TOL_HIST_FUN, TOL_X, IpopSearch, history_length
from pumactl.params_file import from_natural, load_params
from pumactl.tune import first_params, search_space, tune

FAST = {"duration_s": 0.3, "hold_s": 0.1, "hardware": "ideal", "backend": "serial"}
LAWS = ("pd", "pid", "flc", "fpid")
KEPT = {"pid": {"integral_limit": 0.5}, "flc": {"e_scale": 0.2},
        "fpid": {"e_scale": 0.2, "integral_limit": 0.5}}


def _natural(law, rng):
    v = {"wn": float(np.exp(rng.uniform(np.log(2.0), np.log(500.0)))),
         "zeta": float(rng.uniform(0.31, 0.99))}
    if coordinates.COORDINATES[law].loop == "pid":
        v["wi"] = float(np.exp(rng.uniform(np.log(0.05), np.log(50.0))))
    return {**v, **KEPT.get(law, {})}


@pytest.mark.parametrize("law", LAWS)
def test_the_placed_loop_is_the_one_the_damping_check_probes(law):
    """The law built from (ωn, ζ[, ωi]) has the small-signal gains of s² + 2ζωn·s + ωn² (times
    s + ωi), probed from the law itself; its damping is ζ."""
    rng = np.random.default_rng(1)
    for _ in range(5):
        nat = _natural(law, rng)
        params = coordinates.to_law(law, nat)
        g = linearised_gains(get_controller(law).make(**params))
        wn, z, wi = nat["wn"], nat["zeta"], nat.get("wi", 0.0)
        want = np.polymul([1.0, 2 * z * wn, wn * wn], [1.0, wi]) if "wi" in nat else \
            np.array([1.0, 2 * z * wn, wn * wn])
        got = [1.0, g["kv"][0], g["kp"][0], *([g["ki"][0]] if "wi" in nat else [])]
        np.testing.assert_allclose(got, want, rtol=5e-6)
        assert loop_damping(law, params)["zeta"] == pytest.approx(z, rel=2e-6)


@pytest.mark.parametrize("law", [*LAWS, "dob", "osc"])
def test_natural_coordinates_round_trip_per_joint(law):
    rng = np.random.default_rng(2)
    names = coordinates.COORDINATES[law].names
    nat = {k: [_natural(law, rng).get(k, 40.0) for _ in range(6)] for k in names}
    if law == "osc":
        nat["wn"] = [min(w, 99.0) for w in nat["wn"]]
    back = coordinates.from_law(law, coordinates.to_law(law, nat))
    for k in names:
        np.testing.assert_allclose(back[k], nat[k], rtol=1e-9)


def test_an_overdamped_pid_maps_back_to_the_same_gains():
    # (s + 1)(s + 10)(s + 20): three real roots, the slowest the integral's corner
    raw = {"kp": 230.0, "kv": 31.0, "ki": 200.0, "integral_limit": 1.0}
    nat = coordinates.from_law("pid", raw)
    assert nat["wi"] == pytest.approx(1.0) and nat["wn"] == pytest.approx(math.sqrt(200.0))
    assert nat["zeta"] == pytest.approx(30.0 / (2 * math.sqrt(200.0)))
    for k, v in coordinates.to_law("pid", nat).items():
        assert v == pytest.approx(raw[k], rel=1e-9)
    with pytest.raises(ValueError, match="not a stable loop"):
        coordinates.from_law("pid", {"kp": 1.0, "kv": 1.0, "ki": 100.0, "integral_limit": 1})


def test_the_damping_bound_is_the_lower_edge_of_zetas_range():
    entry = get_controller("pid")
    sp = search_space(entry, "groups", "auto", 0.3)
    zeta = {p.name: p.tunable for p in sp.params if p.name.startswith("zeta")}
    assert set(zeta) == {"zeta__arm", "zeta__wrist"}
    assert all(t.low == 0.3 * (1 + coordinates.ZETA_EDGE_MARGIN) and not t.log
               for t in zeta.values())
    # on the edge, every joint of the built law passes the numeric check
    for law in LAWS:
        s = search_space(get_controller(law), "scalar", "auto", 0.3)
        low = {p.name: (p.tunable.low if p.name == "zeta" else
                        {"wn": 1.0, "wi": 0.01}.get(p.name, p.tunable.high))
               for p in s.params}
        assert loop_damping(law, s.law(low))["zeta"] >= 0.3
    assert search_space(get_controller("smc"), "groups").coords == "raw"
    with pytest.raises(ValueError, match="has none"):
        search_space(get_controller("smc"), "groups", "natural")


def test_trial_zero_is_the_defaults_in_natural_coordinates():
    entry = get_controller("pd")
    sp = search_space(entry, "groups", "auto", 0.3)
    first = first_params(entry, sp)
    assert first == {"wn__arm": 10.0, "wn__wrist": 10.0, "zeta__arm": 1.0, "zeta__wrist": 1.0}
    assert sp.law(first) == {"kp": [100.0] * 6, "kv": [20.0] * 6}


def _sphere(x):
    return float(0.01 + np.sum((np.asarray(x) - 0.3) ** 2))


def _drive(search, f, values, stop_after=None):
    proposed = []
    while True:
        pending = search.advance(values)
        if pending is None:
            return proposed
        for i, x in pending:
            if i not in values:
                proposed.append((i, x.copy()))
                values[i] = f(x)
        if stop_after is not None and len(values) >= stop_after:
            return proposed


def test_ipop_restarts_double_the_population_until_a_restart_gains_under_half_a_percent():
    s = IpopSearch(np.full(3, 0.9), seed=4, popsize=6, cap=5000)
    values = {0: _sphere(np.full(3, 0.9))}
    _drive(s, _sphere, values)
    summ = s.summary()
    rs = summ["restarts"]
    assert summ["converged"] and summ["stop"] == "converged" and len(rs) >= 2
    assert [r["popsize"] for r in rs] == [6 * 2 ** k for k in range(len(rs))]
    last = rs[-1]
    assert (last["best_before"] - s.best) / last["best_before"] < RESTART_GAIN
    assert last["best"] <= last["best_before"] * (1 + RESTART_GAIN)  # it found the best again
    for r in rs[1:-1]:  # every earlier restart after the first gained 0.5 % or more, or
        # stalled more than 0.5 % above the best before it (confirming nothing)
        gained = (r["best_before"] - min(r["best"], r["best_before"])) / r["best_before"]
        assert gained >= RESTART_GAIN or r["best"] > r["best_before"] * (1 + RESTART_GAIN)
    assert s.best == min(values.values()) == pytest.approx(0.01, rel=1e-3)
    assert s.trials == len(values) == last["last_trial"] + 1
    # consecutive restarts: each starts where the one before it ended
    assert all(b["first_trial"] == a["last_trial"] + 1
               for a, b in zip(rs[:-1], rs[1:], strict=True))


def test_ipop_replayed_from_a_partial_record_proposes_the_same_trials():
    f = _sphere
    a = IpopSearch(np.full(4, 0.8), seed=1, popsize=8, cap=400)
    va = {0: f(np.full(4, 0.8))}
    pa = _drive(a, f, va)
    b = IpopSearch(np.full(4, 0.8), seed=1, popsize=8, cap=400)
    vb = {0: va[0]}
    _drive(b, f, vb, stop_after=131)  # "killed" mid-generation
    part = {i: v for i, v in vb.items() if i < 125}  # a torn record: some of a round lost
    c = IpopSearch(np.full(4, 0.8), seed=1, popsize=8, cap=400)
    pc = _drive(c, f, part)
    assert {i for i, _ in pc} == set(range(125, len(va)))
    assert all(np.array_equal(x, dict(pa)[i]) for i, x in pc)
    assert c.summary() == a.summary()
    # the cap cuts the search short, unconverged, without changing the trials before it
    d = IpopSearch(np.full(4, 0.8), seed=1, popsize=8, cap=50)
    vd = {0: va[0]}
    pd_ = _drive(d, f, vd)
    assert d.summary()["stop"] == "cap" and not d.summary()["converged"] and d.trials == 50
    assert all(np.array_equal(x, dict(pa)[i]) for i, x in pd_)
    # a cap of 1 is trial 0 alone: stopped at the cap before any restart's generation
    e = IpopSearch(np.full(4, 0.8), seed=1, popsize=8, cap=1)
    assert e.advance({0: va[0]}) is None and e.trials == 1
    assert e.summary()["stop"] == "cap" and e.summary()["restarts"][0]["end"] == "cap"


def test_an_ipop_tune_records_restarts_both_coordinates_and_resumes(tmp_path):
    kw = dict(seed=3, gains="groups", out_dir=tmp_path / "a", **FAST)
    a = tune("pd", trials=30, **kw)
    s = a.summary
    assert s["sampler"] == "ipop" and s["coords"] == "natural" and s["trial_cap"] == 30
    assert s["trials"] == 30 and s["converged"] is False and s["search"]["stop"] == "cap"
    assert s["search"]["restarts"][0]["popsize"] == 8
    # both coordinates, consistent with each other
    nat, raw = s["natural_params"], s["params"]
    np.testing.assert_allclose(np.square(nat["wn"]), raw["kp"], rtol=1e-12)
    np.testing.assert_allclose(2 * np.multiply(nat["zeta"], nat["wn"]), raw["kv"], rtol=1e-12)
    assert all(z >= 0.3 for z in nat["zeta"])
    # every trial meets the damping bound by its box: none ruled out by it
    assert not any("damping" in (t["violation"] or "") for t in a.trials)
    # a tune stopped at a smaller cap, then resumed with a larger one, equals a straight run
    kb = dict(kw, out_dir=tmp_path / "b")
    tune("pd", trials=12, **kb)
    b = tune("pd", trials=30, overwrite=True, **kb)
    assert (tmp_path / "a" / "trials.csv").read_text() == \
        (tmp_path / "b" / "trials.csv").read_text()
    assert b.summary["search"] == s["search"]
    # the same cap again reads the record: nothing new is run
    again = tune("pd", trials=30, **kb)
    assert again.summary == b.summary


def test_params_files_take_either_coordinates(tmp_path):
    nat = {"wn": [30.0] * 3 + [60.0] * 3, "zeta": 0.8}
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"controller": "pd", "params": nat}))
    assert load_params(p, ["pd"]) == ("pd", {"kp": [900.0] * 3 + [3600.0] * 3,
                                             "kv": [48.0] * 3 + [96.0] * 3})
    law, params = load_params(p, ["pd"])
    q = tmp_path / "q.json"
    q.write_text(json.dumps(params))
    assert load_params(q, ["pd"]) == (law, params)
    with pytest.raises(ValueError, match=r"p\.json: give either natural .* or the raw gains"):
        from_natural("pd", {"wn": 3.0, "zeta": 0.5, "kp": 9.0}, source=str(p))
    with pytest.raises(ValueError, match="missing parameter 'e_scale'"):
        from_natural("flc", {"wn": 3.0, "zeta": 0.5})
    r = tmp_path / "r.json"
    r.write_text(json.dumps({"wn": 2000.0, "zeta": 0.5}))  # kp = 4e6 > its range
    with pytest.raises(ValueError, match=r"kp = 4000000.0 is outside its declared range"):
        load_params(r, ["pd"], bounds=True)


def test_a_natural_point_mapping_outside_a_declared_range_is_ruled_out_unsimulated():
    # flc: S_u = ωn²·S_e/f_x and S_de = S_u·f_y/(2ζωn); at ωn = 1000 rad/s, ζ = 0.5 and
    # S_e = 10 rad, S_u = 6.6e6 rad/s² > 1e6 and S_de = 1e4 rad/s > 1e3
    from pumactl.tune import RULED_OUT, _out_of_range, range_excess

    entry = get_controller("flc")
    params = coordinates.to_law("flc", {"wn": 1000.0, "zeta": 0.5, "e_scale": 10.0})
    x = range_excess(entry, params)
    assert x == pytest.approx(math.log(params["u_scale"] / 1e6)
                              + math.log(params["de_scale"] / 1e3), rel=1e-12)
    ev = _out_of_range(x)
    assert ev["objective"] == RULED_OUT + x and not ev["feasible"] and ev["violation"] == "range"
    assert range_excess(entry, coordinates.to_law("flc", {"wn": 10.0, "zeta": 0.5,
                                                          "e_scale": 1.0})) == 0.0


def test_simulate_takes_natural_params_and_tune_refuses_natural_for_a_law_without(
        tmp_path, capsys):
    from conftest import run_cli

    nat, raw = tmp_path / "nat.json", tmp_path / "raw.json"
    nat.write_text(json.dumps({"wn": 40.0, "zeta": 0.7}))
    raw.write_text(json.dumps({"kp": 1600.0, "kv": 56.0}))  # ωn², 2ζωn
    assert coordinates.to_law("pd", {"wn": 40.0, "zeta": 0.7}) == json.loads(raw.read_text())
    outs = []
    for f in (nat, raw):
        code, out, err = run_cli(capsys, "simulate", "--controller", "pd", "--scenario",
                                 "nominal", "--params", str(f), "--duration", "0.2", "--hold",
                                 "0", "--json")
        assert code == 0, err
        doc = json.loads(out)
        assert doc["params"]["kp"] in (1600.0, [1600.0] * 6)
        outs.append(doc["overall"]["rms_error_rad"])
    assert outs[0] == outs[1]
    code, _, err = run_cli(capsys, "tune", "--controller", "smc", "--coords", "natural",
                           "--trials", "1", "--out", str(tmp_path / "t"))
    assert code == 2 and "coords 'natural'" in err and "smc" in err
    assert "\n" not in err.strip()


def test_the_default_budget_is_the_rule_and_a_cap_ten_times_it_for_ipop():
    from pumactl.study import FULL
    from pumactl.tune import TRIAL_CAP_FACTOR, default_budget

    assert default_budget("pd", "scalar") == 40 + 70 * 2  # TPE: the rule itself
    assert default_budget("pd", "groups") == (40 + 70 * 4) * TRIAL_CAP_FACTOR == 3200
    assert default_budget("pd", "groups", sampler="cmaes") == 320
    assert default_budget("flc", "groups") == (40 + 70 * 6) * 10
    assert FULL["cap_factor"] == TRIAL_CAP_FACTOR


def test_a_restart_that_stalls_far_above_the_best_does_not_count_as_convergence():
    # trial 0 (the defaults) is far better than anything the restarts can reach: each restart
    # improves nothing (gain 0 < 0.5 %) but ends ~1e4 above the best, so none confirms it and
    # the search runs to its cap (the rule before counted restart 1 as convergence)
    s = IpopSearch(np.full(3, 0.9), seed=4, popsize=6, cap=400)
    values = {0: 1e-4}
    _drive(s, lambda x: 1.0 + _sphere(x), values)
    summ = s.summary()
    assert summ["stop"] == "cap" and not summ["converged"]
    assert len(summ["restarts"]) >= 2
    assert all(r["best"] > 1.0 for r in summ["restarts"][1:])


def _one_restart(f, n=3, popsize=6, seed=4, cap=20000, first=None):
    """Drive an IPOP search on ``f`` until its first restart ends; its restart and the
    generations' (unit point, value) lists, in order."""
    x0 = np.full(n, 0.9)
    s = IpopSearch(x0, seed=seed, popsize=popsize, cap=cap)
    values = {0: f(x0) if first is None else first}
    gens = []
    while not s.stopped:
        pending = s.advance(values)
        if pending is None or s.restarts[0].end:  # its CMA-ES phase ended (a polish follows)
            break
        gens.append([(x.copy(), f(x)) for _, x in pending])
        values.update({i: v for (i, _), (_, v) in zip(pending, gens[-1], strict=True)})
    return s, s.restarts[0], gens


def test_tolhistfun_is_ten_plus_thirty_n_over_lambda_generations_of_generation_bests():
    assert history_length(4, 8) == 10 + 15 and history_length(4, 16) == 10 + 8
    assert history_length(4, 32) == 10 + 4 and history_length(6, 9) == 10 + 20
    # a flat objective: every generation's best is the same, so the restart ends exactly when
    # the history is full, not before (TolHistFun), with its distribution still wide
    s, rs, gens = _one_restart(lambda x: 0.25)
    assert rs.end == "tolhistfun" and len(gens) == len(rs.generation_bests) == \
        history_length(3, 6)
    # on a quadratic bowl of height 1.01 it ends at the first generation whose last
    # history_length generation bests lie within TOL_HIST_FUN of the restart's best,
    # recomputed here (a bowl at 0.01 concentrates to TOL_X first: 1e-3 of 0.01 is small)
    s, rs, gens = _one_restart(lambda x: 1.0 + _sphere(x))
    h = history_length(3, 6)
    gb = [min(v for _, v in g) for g in gens]
    assert gb == rs.generation_bests

    def holds(k):  # after generation k (0-based)
        best = min(gb[:k + 1])
        w = gb[max(0, k + 1 - h):k + 1]
        return k + 1 >= h and max(w) - min(w) <= TOL_HIST_FUN * best

    assert rs.end == "tolhistfun" and holds(len(gb) - 1)
    assert not any(holds(k) for k in range(len(gb) - 1))
    assert rs.best == pytest.approx(1.01, rel=TOL_HIST_FUN)  # concentrated at the optimum


def test_a_stalled_incumbent_with_a_wide_distribution_does_not_end_the_restart():
    # one lucky sample in the restart's first generation (trial 1 scores 1e-3) that nothing
    # beats, while the samples of a wide distribution scatter between 1 and 4: the restart's
    # best so far stands still from generation 1, so the old "stall" rule (best improved
    # < 0.1 % over max(3, ⌈20·n/λ⌉) = 10 generations) ended it at generation 11; the
    # distribution had not concentrated, so the restart must go on until it has
    calls = []

    def f(x):
        calls.append(1)
        return 1e-3 if len(calls) == 2 else 1.0 + float(np.sum(np.abs(np.asarray(x) - 0.4)))

    s, rs, gens = _one_restart(f)
    assert rs.best == 1e-3 and rs.best_trial == 1
    best_so_far = np.minimum.accumulate([min(v for _, v in g) for g in gens])
    old_w = max(3, math.ceil(20 * 3 / 6))
    old_end = next(k + 1 for k in range(len(gens)) if k + 1 > old_w and
                   (best_so_far[k - old_w] - best_so_far[k]) / best_so_far[k - old_w] < 1e-3)
    assert old_end == old_w + 1 == 11
    assert len(gens) > 3 * old_w  # the restart went on far past where "stall" ended it
    wide = np.array([x for x, _ in gens[old_end - 1]])
    last = np.array([x for x, _ in gens[-1]])
    assert rs.end in ("tolhistfun", "tolx", "should_stop")
    # it ended once its samples had concentrated: at the old end they spread over > 0.05 of
    # the box, at its own end over < 100 TOL_X
    assert np.max(np.ptp(last, axis=0)) < 100 * TOL_X < 0.05 < np.max(np.ptp(wide, axis=0))


def test_tolx_ends_a_restart_whose_generation_bests_keep_falling():
    # a cusp at the optimum (value 0): the generation bests keep falling by a factor, so
    # their range is never within 0.1 % of the best; the distribution's spread σ·max√C_ii
    # in the unit box falls below TOL_X and ends it ("tolx")
    from pumactl.ipop import _spread

    s, rs, gens = _one_restart(lambda x: float(np.sqrt(np.sum((np.asarray(x) - 0.3) ** 2))))
    assert rs.end == "tolx" and _spread(rs.cma) < TOL_X
    assert rs.best < 10 * TOL_X


def test_a_record_made_under_another_ipop_rule_is_refused_not_replayed(tmp_path, monkeypatch):
    import pumactl.ipop as ipop_mod

    kw = dict(seed=3, gains="groups", out_dir=tmp_path / "a", **FAST)
    tune("pd", trials=12, **kw)
    # the same folder resumed by a search that proposes other points from trial 1 on (here:
    # another initial step): its recorded objectives belong to other points, so the replay
    # stops with what to do instead of telling CMA-ES values of points it did not propose
    monkeypatch.setattr(ipop_mod, "SIGMA0", 0.3)
    with pytest.raises(ValueError, match=r"recorded trial 1 is not the point this search "
                                         r"proposes there .* remove this folder"):
        tune("pd", trials=20, overwrite=True, **kw)
    monkeypatch.undo()  # the rule that made the record resumes it
    assert tune("pd", trials=20, overwrite=True, **kw).summary["trials"] == 20


# a corner optimum: f = K − x0 − x1 + x2 + x3 on the unit box inside the narrow ellipse
# (x0/A)² + (x1/B)² ≤ 1; the minimum lies where the ellipse's normal is (1, 1) with x2 = x3 = 0
# (both on their box edge): x* = (A², B², 0, 0)/√(A² + B²), f* = K − √(A² + B²) = 0.01
_A, _B = 0.9, 0.1
_K = math.hypot(_A, _B) + 0.01
_X_STAR = np.array([_A * _A, _B * _B, 0.0, 0.0]) / math.hypot(_A, _B)


def _corner(x):
    """(objective, (margin,)): the ellipse's margin ≥ 0 inside."""
    x = np.asarray(x)
    return _K - x[0] - x[1] + x[2] + x[3], (1.0 - (x[0] / _A) ** 2 - (x[1] / _B) ** 2,)


def _corner_value(x):  # the tune's death penalty: infeasible above every feasible point
    f, (g,) = _corner(x)
    return f if g >= 0 else 10.0 - g


def _drive_measured(search, values, measures, stop_after=None):
    proposed = []
    while True:
        pending = search.advance(values, measures=measures)
        if pending is None:
            return proposed
        for i, x in pending:
            if i not in values:
                proposed.append((i, x.copy(), search.phase))
                values[i], measures[i] = _corner_value(x), _corner(x)
        if stop_after is not None and len(values) >= stop_after:
            return proposed


def _corner_search(polish_trials=None, cap=1100, seed=2):
    x0 = np.array([0.3, 0.05, 0.5, 0.5])
    return IpopSearch(x0, seed=seed, popsize=8, cap=cap, polish_trials=polish_trials), \
        {0: _corner_value(x0)}, {0: _corner(x0)}


def test_the_polish_reaches_a_constrained_corner_where_cma_es_creeps():
    from pumactl.ipop import POLISH_TRIALS_PER_PARAM

    # plain CMA-ES (no polish) under the death penalty: restart 0 concentrates (TolX) while
    # still 0.2 % above f*, creeping along the ellipse
    plain, v, m = _corner_search(polish_trials=0)
    _drive_measured(plain, v, m)
    r0 = plain.summary()["restarts"][0]
    assert r0["end"] == "tolx" and "polish" not in r0
    assert r0["best"] / 0.01 - 1 > 2e-3
    # the same restart polished by COBYQA from its best, on the objective and the margin
    s, v, m = _corner_search()
    proposed = _drive_measured(s, v, m)
    rs = s.summary()["restarts"][0]
    pol = rs["polish"]
    # the CMA-ES phase is the plain one, trial for trial; the polish follows it
    assert {k: rs[k] for k in ("end", "generations", "popsize")} == \
        {k: r0[k] for k in ("end", "generations", "popsize")}
    assert pol["best_before"] == r0["best"] and pol["first_trial"] == r0["last_trial"] + 1
    assert pol["method"] == "COBYQA" and pol["end"] == "converged"
    assert 0 < pol["trials"] <= POLISH_TRIALS_PER_PARAM * 4
    assert rs["last_trial"] == pol["last_trial"] and rs["best"] == pol["best"]
    assert [p for i, _, p in proposed if pol["first_trial"] <= i <= pol["last_trial"]] == \
        ["polish"] * pol["trials"]
    # at the corner: f* within 1e-5, relative, every polish trial feasible or not counted
    assert rs["best"] == pytest.approx(0.01, rel=1e-5) and rs["best"] >= 0.01 - 1e-12
    best_x = s.restarts[0].best_x
    np.testing.assert_allclose(best_x, _X_STAR, atol=2e-4)
    assert _corner(best_x)[1][0] >= 0  # feasible
    assert s.summary()["rule"]["polish"]["trials"] == POLISH_TRIALS_PER_PARAM * 4


def test_a_polish_replayed_from_a_partial_record_proposes_the_same_trials():
    a, va, ma = _corner_search(cap=1100)
    pa = _drive_measured(a, va, ma)
    pol = a.summary()["restarts"][0]["polish"]
    cut = pol["first_trial"] + pol["trials"] // 2  # "killed" in the middle of the polish
    b, vb, mb = _corner_search(cap=1100)
    part = {i: va[i] for i in range(cut)}
    pb = _drive_measured(b, part, {i: ma[i] for i in range(cut)})
    assert [i for i, _, _ in pb] == list(range(cut, len(va)))
    assert all(np.array_equal(x, pa[i - 1][1]) and p == pa[i - 1][2] for i, x, p in pb)
    assert b.summary() == a.summary()
    # a record whose polish trial holds another point is refused at that trial
    c, _, _ = _corner_search(cap=1100)
    seen = []

    def check(i, x):
        seen.append(i)
        if i == cut:
            raise ValueError("another point")

    with pytest.raises(ValueError, match="another point"):
        c.advance(va, check, ma)
    assert seen[-1] == cut


def test_an_ipop_tune_records_its_polish_and_resumes_to_the_same_trials(tmp_path,
                                                                       monkeypatch):
    import csv

    import pumactl.ipop as ipop_mod

    # restarts end after two generations and polish for at most 12 trials, so that a short
    # tune holds a whole polish: restart 0 = trials 1–16, its polish 17–, then restart 1
    monkeypatch.setattr(ipop_mod, "_concentrated",
                        lambda rs, h: "tolhistfun" if len(rs.generation_bests) >= 2 else "")
    monkeypatch.setattr(ipop_mod, "POLISH_TRIALS_PER_PARAM", 3)
    kw = dict(seed=3, gains="groups", **FAST)
    a = tune("pd", trials=50, out_dir=tmp_path / "a", **kw)
    rs = a.summary["search"]["restarts"]
    pol = rs[0]["polish"]
    assert pol["first_trial"] == 17 and 1 <= pol["trials"] <= 12
    assert rs[1]["first_trial"] == pol["last_trial"] + 1 and rs[1]["popsize"] == 16
    assert rs[0]["best"] == min(t["objective"] for t in a.trials
                                if 1 <= t["trial"] <= pol["last_trial"])
    assert a.summary["search"]["rule"]["polish"]["method"].startswith("COBYQA")
    rows = list(csv.DictReader((tmp_path / "a" / "trials.csv").open()))
    phases = {int(r["trial"]): (r["restart"], r["phase"]) for r in rows}
    assert phases[0] == ("", "")
    assert all(phases[i] == ("0", "cma") for i in range(1, 17))
    assert all(phases[i] == ("0", "polish") for i in range(17, pol["last_trial"] + 1))
    assert phases[pol["last_trial"] + 1] == ("1", "cma")
    # killed in the polish (a cap inside it), resumed with the full cap: the same trials
    kb = dict(kw, out_dir=tmp_path / "b")
    tune("pd", trials=pol["first_trial"] + 1, **kb)
    b = tune("pd", trials=50, overwrite=True, **kb)
    assert (tmp_path / "a" / "trials.csv").read_text() == \
        (tmp_path / "b" / "trials.csv").read_text()
    assert b.summary["search"] == a.summary["search"]
