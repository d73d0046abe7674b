"""The wider held-out family (issue 29, item 6): drawn moves (joint and tool-space lines),
per-link model errors, drawn disturbance directions, the move-speed class, stratified
training draws, and the new RunSpec fields on every path a spec takes."""

from __future__ import annotations

import json
import math
import pickle
from collections import Counter

import numpy as np
import pytest

from pumactl import kinematics as kin
from pumactl import moves, params
from pumactl.draws import (
    DISTURBANCE_KINDS,
    MIN_TRAINING_SIZE,
    TEST_SEEDS,
    TRAIN_SEEDS,
    draw_scenarios,
    held_out_set,
    random_training_set,
    scenario_spec,
)
from pumactl.hardware import PUMA_TORQUE_LIMITS_NM
from pumactl.model import LINK_BODIES, load_model
from pumactl.references import CartesianPolyline, JointMove
from pumactl.scenarios import ConstantDisturbance
from pumactl.sweep import (
    ResultsWriter,
    RunSpec,
    disturbance_amplitude,
    read_results,
    run_one,
    spec_nominal,
    spec_scenario,
)
from pumactl.sweep.batched import run_batch
from pumactl.tune import parse_train

SHORT_S = 0.25
"""A study move length that keeps drawn moves short (0.1–0.4 s) where a test needs many."""


@pytest.fixture(scope="module")
def many() -> list[dict]:
    """300 held-out scenarios of short moves (one draw shared by the distribution tests)."""
    return held_out_set(300, seed=2, duration_s=SHORT_S)


def _box() -> np.ndarray:
    return moves.trimmed_ranges()


def _rng(i: int, stream: int = 11) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([5, stream, i]))


# ------------------------------------------------------------------------ drawn moves


def test_the_trimmed_ranges_leave_ten_percent_of_each_range_at_each_end():
    lim = np.degrees(params.JOINT_LIMITS_RAD)
    box = np.degrees(_box())
    width = lim[:, 1] - lim[:, 0]
    np.testing.assert_allclose(box[:, 0], lim[:, 0] + 0.1 * width, atol=1e-9)
    np.testing.assert_allclose(box[:, 1], lim[:, 1] - 0.1 * width, atol=1e-9)
    np.testing.assert_allclose(box[0], [-128.0, 128.0], atol=1e-9)  # j1: ±160° less 32°


def test_drawn_joint_moves_lie_in_the_trimmed_ranges_last_2_to_8_s_and_respect_the_speeds():
    box = _box()
    vmax = params.JOINT_SPEED_LIMIT_RAD_S
    durations = []
    for i in range(400):
        m = moves.draw_move(_rng(i), "joint")
        ref = moves.move_reference(m["move"])
        assert isinstance(ref, JointMove) and m["move_family"] == "joint"
        t = m["duration_s"]
        durations.append(t)
        assert 2.0 <= t <= 8.0 and ref.duration_s == t
        assert abs(t * 1000 - round(t * 1000)) < 1e-9  # whole 1 ms steps
        for q in (np.array(ref.q0), np.array(ref.qf)):
            assert np.all(q >= box[:, 0]) and np.all(q <= box[:, 1])
        # the quintic's peak speed 1.875·Δ/T is at most 80 % of every limit
        peak = 1.875 * np.abs(np.array(ref.qf) - np.array(ref.q0)) / t
        assert np.all(peak <= moves.SPEED_FRACTION * vmax * (1 + 1e-12))
        assert m["peak_speed_ratio"] == pytest.approx(float(np.max(peak / vmax)), rel=1e-12)
    # uniform in [2, 8]: the mean near 5 s (the paper's), both ends reached
    assert abs(np.mean(durations) - 5.0) < 0.25
    assert min(durations) < 2.2 and max(durations) > 7.8


def test_a_joint_move_too_fast_for_the_limits_is_pulled_toward_its_start():
    """The goal lies on the segment from the start to the drawn candidate: the same
    direction, shortened so the fastest joint peaks at exactly 80 % of its limit."""
    pulled = 0
    for i in range(200):
        rng = _rng(i, stream=12)
        m = moves.draw_move(rng, "joint")
        ref = moves.move_reference(m["move"])
        if m["peak_speed_ratio"] < moves.SPEED_FRACTION - 1e-12:
            continue
        pulled += 1
        # redraw the candidate from the same stream: duration, q0, g
        again = _rng(i, stream=12)
        t = round(float(again.uniform(2.0, 8.0)) * 1000.0) / 1000.0
        q0 = again.uniform(_box()[:, 0], _box()[:, 1])
        g = again.uniform(_box()[:, 0], _box()[:, 1])
        assert t == m["duration_s"] and np.array_equal(q0, ref.q0)
        c = (np.array(ref.qf) - q0) / (g - q0)
        assert np.allclose(c, c[0], rtol=1e-9) and 0 < c[0] < 1
    assert pulled > 20


@pytest.mark.parametrize("i", range(6))
def test_drawn_tool_space_lines_stay_in_the_trimmed_ranges_and_are_continuous(i):
    box = _box()
    m = moves.draw_move(_rng(i, stream=13), "line")
    ref = moves.move_reference(m["move"])
    assert isinstance(ref, CartesianPolyline) and ref.label == "line"
    t_s = m["duration_s"]
    assert 2.0 <= t_s <= 8.0 and ref.duration_s == pytest.approx(t_s, abs=1e-12)
    t = np.linspace(0.0, t_s, int(round(t_s * 1000)) + 1)
    q, qd, _ = ref.sample(t)
    assert np.all(q >= box[:, 0]) and np.all(q <= box[:, 1])
    vmax = params.JOINT_SPEED_LIMIT_RAD_S
    assert np.max(np.abs(qd) / vmax) <= moves.SPEED_FRACTION
    # continuous: no 1 ms step moves a joint further than its speed allows (a branch flip
    # or a wrapped turn would)
    assert np.all(np.abs(np.diff(q, axis=0)) <= vmax * 1e-3)
    # a straight line of the flange: every position on the segment from start to end
    p = np.stack([kin.fkine(qk)[:3, 3] for qk in q[::50]])
    a, b = p[0], kin.fkine(q[-1])[:3, 3]
    d = (b - a) / np.linalg.norm(b - a)
    off = (p - a) - ((p - a) @ d)[:, None] * d
    assert np.max(np.linalg.norm(off, axis=1)) < 1e-6
    # on one branch throughout (the start's)
    assert {kin.branch_of(qk) for qk in q[::250]} == {kin.branch_of(q[0])}
    assert m["peak_speed_ratio"] == pytest.approx(moves.peak_speed_ratio(ref), rel=1e-12)


def test_the_move_speed_class_is_the_peak_speed_ratio_against_the_documented_edges():
    assert moves.SPEED_CLASS_EDGES == (0.3, 0.6)
    assert [moves.speed_class(r) for r in (0.0, 0.2999, 0.3, 0.5999, 0.6, 0.8)] == \
        ["slow", "slow", "medium", "medium", "fast", "fast"]
    with pytest.raises(ValueError, match="peak-speed ratio"):
        moves.speed_class(-0.1)
    # the paper's move (q0 -> qf in 5 s): j2 peaks at 1.875·90°/5 s = 0.589 rad/s, 0.39 of
    # its 1.51 rad/s
    r = moves.quintic_speed_ratio(params.Q_ZERO_RAD, params.Q_GOAL_RAD, 5.0)
    assert r == pytest.approx(1.875 * math.radians(90) / 5.0 / 1.51, rel=1e-12)
    assert moves.speed_class(r) == "medium"
    # every drawn scenario's class is that of its reference's peak speed: exact for a
    # jtraj move, over the 1 ms grid for a line (which never exceeds the exact peak)
    for sc in held_out_set(30, seed=4, duration_s=SHORT_S):
        ref = moves.move_reference(sc["move"])
        if sc["move_family"] == "joint":
            ratio = moves.quintic_speed_ratio(ref.q0, ref.qf, ref.duration_s)
            assert moves.peak_speed_ratio(ref) <= ratio * (1 + 1e-12)
        else:
            ratio = moves.peak_speed_ratio(ref)
        assert sc["peak_speed_ratio"] == pytest.approx(ratio, rel=1e-12)
        assert sc["speed_class"] == moves.speed_class(sc["peak_speed_ratio"])


def test_the_study_classes_carry_move_speed_family_and_the_rms_link_error():
    from pumactl.study import CLASS_AXES, _classes

    assert CLASS_AXES[-2:] == ("move speed", "move family")
    sc = held_out_set(1, seed=0)[0]
    lab = _classes(sc)
    assert lab["move speed"] == f"{sc['speed_class']} move"
    assert lab["move family"] == f"{sc['move_family']} move"
    base = {"payload_kg": 0.0, "kind": "constant"}
    # the RMS over the links: 0.12 on one link alone is 0.049 RMS (< 10 %), on all 0.12
    assert _classes({**base, "link_mass_errors": [0.12, 0, 0, 0, 0, 0]})["model error"] == \
        "mass error < 10 %"
    assert _classes({**base, "link_mass_errors": [0.12] * 6})["model error"] == \
        "mass error ≥ 10 %"
    assert _classes({**base, "mass_error": -0.15})["model error"] == "mass error ≥ 10 %"
    assert _classes({**base, "mass_error": 0.0})["move speed"] == "medium move"  # the paper's


# ------------------------------------------------------------------ per-link errors, direction


def test_per_link_errors_are_drawn_independently_per_link_and_applied_link_by_link(many):
    draws = many
    e = np.array([sc["link_mass_errors"] for sc in draws])
    assert e.shape == (300, 6) and np.all(np.abs(e) <= 0.2)
    assert "mass_error" not in draws[0]
    corr = np.corrcoef(e.T)
    assert np.max(np.abs(corr - np.eye(6))) < 0.2  # independent: no two links move together
    assert np.all(np.ptp(e, axis=1) > 0.0)  # never one factor for every link
    np.testing.assert_allclose(e.mean(axis=0), 0.0, atol=0.04)
    np.testing.assert_allclose(e.std(axis=0), 0.4 / math.sqrt(12), rtol=0.15)  # U(±0.2)
    # the nominal model: link i's mass and inertia are (1 + e_i) times the plant's
    errs = [0.2, -0.2, 0.1, -0.05, 0.0, 0.15]
    spec = RunSpec(link_mass_errors=errs)
    nom, ref = spec_nominal(spec, visual=False), load_model(scene=False, visual=False)
    for b, ei in zip(LINK_BODIES, errs, strict=True):
        i = ref.body(b).id
        assert nom.body_mass[i] == ref.body_mass[i] * (1 + ei)
        np.testing.assert_array_equal(nom.body_inertia[i], ref.body_inertia[i] * (1 + ei))
    # six equal link errors are the scalar mass error
    a = spec_nominal(RunSpec(link_mass_errors=[0.1] * 6), visual=False)
    b = spec_nominal(RunSpec(mass_error=0.1), visual=False)
    np.testing.assert_array_equal(a.body_mass, b.body_mass)
    np.testing.assert_array_equal(a.body_inertia, b.body_inertia)


def test_bad_per_link_errors_are_refused_naming_the_field():
    with pytest.raises(ValueError, match=r"link_mass_errors\[2\] must be in \[-0.2, 0.2\]"):
        RunSpec(link_mass_errors=[0, 0, 0.3, 0, 0, 0])
    with pytest.raises(ValueError, match="link_mass_errors must be six numbers"):
        RunSpec(link_mass_errors=[0.1] * 5)
    with pytest.raises(ValueError, match="mass_error must be 0 when link_mass_errors"):
        RunSpec(mass_error=0.1, link_mass_errors=[0.1] * 6)


def test_the_disturbance_direction_is_a_unit_vector_scaled_by_the_torque_limits(many):
    draws = many
    u = np.array([sc["disturbance_direction"] for sc in draws])
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-12)
    # uniform on the sphere: each component's square averages 1/6, signs balanced
    np.testing.assert_allclose((u ** 2).mean(axis=0), 1 / 6, atol=0.04)
    assert np.all(np.abs((u > 0).mean(axis=0) - 0.5) < 0.1)
    tau_d = params.PAPER_DISTURBANCE_NM
    size = np.linalg.norm(tau_d / PUMA_TORQUE_LIMITS_NM)
    for sc in draws[:40]:
        spec = scenario_spec("pd", sc, {}, duration_s=SHORT_S, hold_s=0.1)
        s = sc["disturbance_scale"] or sc["noise_scale"]
        amp = disturbance_amplitude(spec, s)
        want = s / 0.1 * size * np.array(sc["disturbance_direction"]) * PUMA_TORQUE_LIMITS_NM
        np.testing.assert_allclose(amp, want, rtol=1e-12, atol=1e-15)
        # as large (limit-normalised) as the paper's disturbance of the same size
        assert np.linalg.norm(amp / PUMA_TORQUE_LIMITS_NM) == pytest.approx(
            np.linalg.norm(s / 0.1 * tau_d / PUMA_TORQUE_LIMITS_NM), rel=1e-12)
    # the paper's direction gives the paper's torque; no direction is bit for bit the old one
    paper_u = (tau_d / PUMA_TORQUE_LIMITS_NM) / size
    np.testing.assert_allclose(
        disturbance_amplitude(RunSpec(disturbance_scale=0.1, disturbance_direction=paper_u),
                              0.1), tau_d, rtol=1e-12)
    plain = spec_scenario(RunSpec(disturbance_scale=0.3))
    assert isinstance(plain.disturbance, ConstantDisturbance)
    assert np.array_equal(plain.disturbance.amplitude_nm, 0.3 / 0.1 * tau_d)
    with pytest.raises(ValueError, match="disturbance_direction must have Euclidean norm 1"):
        RunSpec(disturbance_direction=[1, 1, 0, 0, 0, 0])


# ------------------------------------------------------------------ stratified training draws


@pytest.mark.parametrize("seed", [0, 1, 5])
@pytest.mark.parametrize("n", [4, 5, 7, 9])
def test_every_training_set_holds_every_disturbance_kind_and_move_family(seed, n):
    train = random_training_set(n, seed, duration_s=SHORT_S)
    kinds = Counter(s["kind"] for s in train)
    assert set(kinds) == set(DISTURBANCE_KINDS)
    assert max(kinds.values()) - min(kinds.values()) <= 1
    families = Counter(s["move_family"] for s in train)
    assert set(families) == set(moves.MOVE_FAMILIES)
    # one line in every full block of four, at most one more in the partial block
    assert n // 4 <= families["line"] <= n // 4 + 1
    # only kinds and families are stratified: every other draw is the unstratified one's
    plain = draw_scenarios(n, seed, 4099, TRAIN_SEEDS, duration_s=SHORT_S)
    skip = {"kind", "disturbance_scale", "disturbance_kind", "noise_scale", "move",
            "move_family", "duration_s", "peak_speed_ratio", "speed_class"}
    assert [{k: v for k, v in s.items() if k not in skip} for s in train] == \
        [{k: v for k, v in s.items() if k not in skip} for s in plain]
    for s, p in zip(train, plain, strict=True):  # a family as drawn: the same move
        if s["move_family"] == p["move_family"]:
            assert s["move"] == p["move"]


@pytest.mark.parametrize("n", [1, 2, 3])
def test_a_training_set_too_small_for_every_kind_and_family_is_refused(n):
    assert MIN_TRAINING_SIZE == 4
    with pytest.raises(ValueError, match=f"at least 4 scenarios .* got {n}"):
        random_training_set(n, 0)
    with pytest.raises(ValueError, match=r"N >= 4 \(every disturbance kind and move family"):
        parse_train(f"random:{n}")
    assert parse_train("random:4").n == 4


def test_train_and_test_draws_are_disjoint_and_reproducible():
    train = random_training_set(8, 0, duration_s=SHORT_S)
    test = held_out_set(40, 0, duration_s=SHORT_S)
    tr = {s[k] for s in train for k in ("seed", "noise_seed")}
    te = {s[k] for s in test for k in ("seed", "noise_seed")}
    assert not tr & te and len(tr) == 16 and len(te) == 80
    assert all(TRAIN_SEEDS[0] <= s < TRAIN_SEEDS[1] for s in tr)
    assert all(TEST_SEEDS[0] <= s < TEST_SEEDS[1] for s in te)
    assert not {json.dumps(s["move"]) for s in train} & {json.dumps(s["move"]) for s in test}
    assert held_out_set(40, 0, duration_s=SHORT_S) == test  # same seed, same draw
    assert random_training_set(8, 0, duration_s=SHORT_S) == train
    assert held_out_set(40, 1, duration_s=SHORT_S) != test
    # the study's move length sets the durations: U(0.4, 1.6)·D
    assert all(0.4 * SHORT_S - 5e-4 <= s["duration_s"] <= 1.6 * SHORT_S + 5e-4 for s in test)


# ------------------------------------------------------------------ RunSpec: every path


def _drawn_specs() -> list[RunSpec]:
    scs = held_out_set(12, seed=0, duration_s=SHORT_S)
    line = next(s for s in scs if s["move_family"] == "line")
    joint = next(s for s in scs if s["move_family"] == "joint" and s["kind"] != "noise")
    return [scenario_spec(c, sc, {}, duration_s=SHORT_S, hold_s=0.1)
            for sc in (joint, line) for c in ("pd", "smc_ctc")]


def test_a_drawn_spec_round_trips_through_dict_pickle_key_and_the_results_table(tmp_path):
    specs = _drawn_specs()
    for spec in specs:
        assert spec.move and spec.link_mass_errors and spec.disturbance_direction
        again = RunSpec(**spec.to_dict())
        assert again == spec and again.key() == spec.key()
        assert pickle.loads(pickle.dumps(spec)) == spec  # process pool, Ray
        assert json.loads(spec.move) == json.loads(json.dumps(json.loads(spec.move)))
    # the new fields enter the key only when set: the old keys stay valid
    assert RunSpec().key() == RunSpec(move="", link_mass_errors="",
                                      disturbance_direction="").key()
    assert len({s.key() for s in specs}) == len(specs)
    rows = [run_one(s) for s in specs[:2]]
    path = tmp_path / "runs.csv"
    w = ResultsWriter(path)
    for r in rows:
        w.write(r)
    w.close()
    back = read_results(path)
    assert [r["key"] for r in back] == [r["key"] for r in rows]
    for a, b in zip(back, rows, strict=True):
        assert RunSpec(**{k: a[k] for k in RunSpec.__dataclass_fields__}) == \
            RunSpec(**{k: b[k] for k in RunSpec.__dataclass_fields__})
        assert a["rms_error_rad"] == b["rms_error_rad"]


def test_a_drawn_spec_runs_the_same_on_the_serial_and_the_lockstep_loop():
    specs = _drawn_specs()
    serial = [run_one(s) for s in specs]
    batched = run_batch(specs, nthread=1)
    for s, a, b in zip(specs, serial, batched, strict=True):
        assert a["status"] == b["status"] == "ok"
        assert b["rms_error_rad"] == pytest.approx(a["rms_error_rad"], rel=1e-9)
        ref = moves.move_reference(s.move)
        # the run followed the drawn move: it ends at its goal, not the paper's
        assert not np.allclose(ref.q_end, params.Q_GOAL_RAD)


def test_a_move_whose_duration_is_not_the_specs_is_refused():
    m = moves.draw_move(_rng(0), "joint")
    with pytest.raises(ValueError, match="duration_s must be the move's duration"):
        RunSpec(move=m["move"], duration_s=5.0 if m["duration_s"] != 5.0 else 4.0)
    with pytest.raises(ValueError, match="reference kind must be one of"):
        RunSpec(move={"kind": "spiral"}, duration_s=1.0)
    with pytest.raises(ValueError, match="move must be a reference's plain data as JSON"):
        RunSpec(move="{not json", duration_s=1.0)
