"""Hardware profiles: ideal is bit-identical to before; puma saturates, quantises, estimates
velocity, delays; custom JSON profiles are validated field by field."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import load_json, run_cli

from pumactl import params
from pumactl.config import RunConfig
from pumactl.hardware import HARDWARE, PUMA_TORQUE_LIMITS_NM, HardwareProfile, Sensor, get_hardware
from pumactl.scenarios import PAPER_SCENARIOS
from pumactl.simulate import simulate

SHORT = {"duration_s": 0.6, "hold_s": 0.2}


def _profile(**kw):
    base = {"name": "test", "description": "test profile"}
    return HardwareProfile(**{**base, **kw})


# ------------------------------------------------------------------------- ideal

@pytest.mark.parametrize("cell", [f"{c}/{s}" for s in PAPER_SCENARIOS
                                  for c in ("pd", "pid", "flc")])
def test_ideal_reproduces_the_stored_paper_metrics_bit_for_bit(cell):
    stored = load_json("paper_metrics_ideal.json")["cells"][cell]
    controller, scenario = cell.split("/")
    m = simulate(controller, scenario, hardware="ideal").metrics()
    for key, value in stored["overall"].items():
        assert m["overall"][key] == value, (cell, key)
    for key, values in stored["metrics"].items():
        assert m["metrics"][key] == values, (cell, key)


def test_ideal_profile_is_the_default_and_reported():
    r = simulate("pd", "nominal", **SHORT)
    assert r.hardware["name"] == "ideal" and r.tau_cmd is None and r.q_meas is None
    assert r.report()["hardware"]["torque_limit_nm"] is None
    assert HARDWARE["ideal"].is_ideal and not HARDWARE["puma"].is_ideal


# ------------------------------------------------------------------------- saturation

def test_puma_applied_torque_never_exceeds_the_limits_and_high_gains_saturate():
    r = simulate("pd", "disturbance+payload", hardware="puma", gains={"kp": 4e4, "kv": 400},
                 **SHORT)
    assert np.all(np.abs(r.tau) <= PUMA_TORQUE_LIMITS_NM[None, :])
    m = r.metrics()
    assert m["overall"]["saturation_fraction"] > 0.0
    # saturation is counted where the (one period late) command exceeded the limit
    over = np.abs(r.tau_cmd[:-1]) > PUMA_TORQUE_LIMITS_NM[None, :]
    at_limit = np.abs(r.tau[1:]) == PUMA_TORQUE_LIMITS_NM[None, :]
    np.testing.assert_array_equal(over, at_limit)
    first = np.abs(r.tau[:1]) == PUMA_TORQUE_LIMITS_NM[None, :]
    frac = np.concatenate([first, at_limit]).mean(axis=0)
    np.testing.assert_array_equal(m["metrics"]["saturation_fraction"], frac)


def test_default_gains_on_puma_do_not_saturate_in_the_paper_move():
    r = simulate("pd", "disturbance+payload", hardware="puma")
    assert r.metrics()["overall"]["saturation_fraction"] == 0.0


# ------------------------------------------------------------------------- sensing

def test_measured_q_is_a_whole_number_of_encoder_counts():
    r = simulate("pid", "payload", hardware="puma", **SHORT)
    res = HARDWARE["puma"].resolution_rad
    counts = r.q_meas / res[None, :]
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)
    # and differs from the true angle by at most half a count plus the noise (5 sigma)
    assert np.all(np.abs(r.q_meas - r.q) <= 0.5 * res + 5 * 1e-5)


def test_resolution_follows_from_the_counts_and_the_gear_ratios():
    res = HARDWARE["puma"].resolution_rad
    counts = np.array([1000, 800, 1000, 1000, 1000, 500])  # Corke 1996 (test_hardware_sources)
    np.testing.assert_allclose(res, 2 * np.pi / (counts * np.abs(params.GEAR_RATIO)), rtol=1e-15)
    np.testing.assert_allclose(res[0], 1.0035e-4, rtol=1e-3)


def _reference_filter(q_meas: np.ndarray, T: float, fc: float) -> np.ndarray:
    """The documented estimate, written independently: backward difference, then
    y_k = y_{k-1} + (1 - exp(-2 pi fc T)) (v_k - y_{k-1}); start at rest."""
    alpha = 1.0 - math.exp(-2.0 * math.pi * fc * T)
    y = np.zeros_like(q_meas)
    prev_q, prev_y = q_meas[0], np.zeros(q_meas.shape[1])
    for k in range(len(q_meas)):
        v = (q_meas[k] - prev_q) / T
        prev_y = prev_y + alpha * (v - prev_y)
        y[k] = prev_y
        prev_q = q_meas[k]
    return y


def test_velocity_estimate_equals_the_documented_filter_on_a_known_signal():
    T, fc = 0.002, 30.0
    prof = _profile(encoder_counts_per_rev=500, velocity="estimated", velocity_filter_hz=fc)
    sensor = Sensor(prof, T)
    t = np.arange(400) * T
    q_true = np.sin(2 * np.pi * 1.5 * t)[:, None] * np.linspace(0.2, 1.2, 6)[None, :]
    out = np.empty((2, 6))
    got_q, got_qd = [], []
    for row in q_true:
        sensor.measure(row, np.zeros(6), out)
        got_q.append(out[0].copy())
        got_qd.append(out[1].copy())
    got_q, got_qd = np.array(got_q), np.array(got_qd)
    res = prof.resolution_rad
    np.testing.assert_array_equal(got_q, res * np.round(q_true / res))
    np.testing.assert_allclose(got_qd, _reference_filter(got_q, T, fc), rtol=0, atol=1e-12)
    # the estimate tracks the true velocity with the filter's lag (~ tau = 5.3 ms)
    true_qd = (2 * np.pi * 1.5) * np.cos(2 * np.pi * 1.5 * t)[:, None] * \
        np.linspace(0.2, 1.2, 6)[None, :]
    assert np.max(np.abs(got_qd[100:] - true_qd[100:])) < 0.1 * np.max(np.abs(true_qd))


def test_closed_loop_velocity_estimate_matches_the_filter_applied_to_the_log():
    prof = _profile(encoder_counts_per_rev=1000, velocity="estimated", velocity_filter_hz=50)
    r = simulate("pd", "disturbance", hardware=prof, control_every=2, **SHORT)
    q_meas = r.q_meas[::2]  # one measurement per control period
    np.testing.assert_allclose(r.qd_meas[::2], _reference_filter(q_meas, 0.002, 50.0),
                               rtol=0, atol=1e-9)


def test_noise_is_seeded_and_zero_noise_is_allowed():
    a = simulate("pd", "nominal", hardware="puma", **SHORT)
    b = simulate("pd", "nominal", hardware="puma", **SHORT)
    np.testing.assert_array_equal(a.q_meas, b.q_meas)
    other = HardwareProfile.from_dict({**HARDWARE["puma"].to_dict(), "noise_seed": 7})
    c = simulate("pd", "nominal", hardware=other, **SHORT)
    assert not np.array_equal(a.q_meas, c.q_meas)
    quiet = HardwareProfile.from_dict({**HARDWARE["puma"].to_dict(), "q_noise_rad": 0})
    d = simulate("pd", "nominal", hardware=quiet, **SHORT)
    res = HARDWARE["puma"].resolution_rad
    np.testing.assert_array_equal(d.q_meas, res * np.round(d.q / res))


def test_noise_makes_torque_chatter():
    # the paper's 5 s move: its own torque lies far below the 20 Hz cut-off
    quiet = simulate("pd", "nominal", hardware="ideal").metrics()["overall"]
    noisy = simulate("pd", "nominal", hardware="puma").metrics()["overall"]
    assert quiet["torque_chatter_nm"] < 1e-3 < 0.1 < noisy["torque_chatter_nm"]


# ------------------------------------------------------------------------- delay

@pytest.mark.parametrize("delay, every", [(1, 1), (3, 1), (2, 4)])
def test_delay_shifts_the_applied_torque_by_whole_control_periods(delay, every):
    prof = _profile(delay_periods=delay)
    r = simulate("pd", "disturbance", hardware=prof, control_every=every, **SHORT)
    shift = delay * every
    # what is applied at step k is what was commanded shift steps before
    np.testing.assert_array_equal(r.tau[shift:], r.tau_cmd[:-shift])
    # until the pipeline fills, the first command is applied
    np.testing.assert_array_equal(r.tau[:shift], np.broadcast_to(r.tau_cmd[0], (shift, 6)))
    # the first command is the undelayed run's: same state, same law
    undelayed = simulate("pd", "disturbance", control_every=every, **SHORT)
    np.testing.assert_array_equal(r.tau_cmd[0], undelayed.tau[0])
    assert not np.array_equal(r.q, undelayed.q)  # and the delay changes the motion


# ------------------------------------------------------------------------- profiles

def test_profile_round_trips_through_json(tmp_path):
    path = tmp_path / "hw.json"
    path.write_text(json.dumps(HARDWARE["puma"].to_dict()))
    back = get_hardware(str(path))
    assert back.to_dict() == HARDWARE["puma"].to_dict()


@pytest.mark.parametrize("field, value, match", [
    ("torque_limit_nm", [-1, 2, 3, 4, 5, 6], "torque_limit_nm must be > 0"),
    ("torque_limit_nm", [1, 2, 3], "torque_limit_nm must be a scalar or of shape"),
    ("encoder_counts_per_rev", 0, "encoder_counts_per_rev must be > 0"),
    ("delay_periods", 1.5, "delay_periods must be a whole number"),
    ("delay_periods", -1, "delay_periods must be a whole number >= 0"),
    ("q_noise_rad", -1e-3, "q_noise_rad must be >= 0"),
    ("velocity", "guessed", "velocity must be one of measured, estimated"),
    ("velocity_filter_hz", 0, "velocity_filter_hz must be > 0"),
    ("wheels", 4, "unknown hardware field 'wheels'"),
])
def test_bad_profile_fields_are_refused_naming_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        HardwareProfile.from_dict({field: value})


def test_run_config_validates_once_and_names_the_argument():
    with pytest.raises(ValueError, match="duration_s must be a real number"):
        RunConfig(duration_s="5")
    with pytest.raises(ValueError, match="control_every = 7000 is not shorter than the run"):
        RunConfig(control_every=7000)
    with pytest.raises(ValueError, match="unknown hardware profile 'mars'"):
        RunConfig(hardware="mars")
    cfg = RunConfig(hardware="puma")
    assert RunConfig.from_dict(cfg.to_dict()) == cfg


# ------------------------------------------------------------------------- CLI

def test_simulate_json_reports_the_hardware_and_the_new_metrics(capsys):
    code, out, _ = run_cli(capsys, "simulate", "--hardware", "puma", "--json", "--duration", "0.5",
                        "--hold", "0.1")
    assert code == 0
    rep = json.loads(out)
    assert rep["hardware"]["name"] == "puma"
    assert rep["hardware"]["torque_limit_nm"] == PUMA_TORQUE_LIMITS_NM.tolist()
    for key in ("saturation_fraction", "torque_chatter_nm"):
        assert len(rep["metrics"][key]) == 6 and key in rep["overall"]


def _bad_profile(tmp_path, text):
    p = tmp_path / "hw.json"
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("make, match", [
    (lambda d: "moon", "--hardware: unknown hardware profile 'moon'"),
    (lambda d: _bad_profile(d, '{"gears": 3}'), "unknown hardware field 'gears'"),
    (lambda d: _bad_profile(d, '{"q_noise_rad": NaN}'), "non-finite number NaN"),
    (lambda d: _bad_profile(d, '{"torque_limit_nm": -5}'), "torque_limit_nm must be > 0"),
    (lambda d: _bad_profile(d, '{"delay_periods": 0.5}'), "delay_periods must be a whole"),
    (lambda d: _bad_profile(d, '{"delay_periods": -2}'), "delay_periods must be a whole"),
    (lambda d: _bad_profile(d, '{"encoder_counts_per_rev": 0}'),
     "encoder_counts_per_rev must be > 0"),
    (lambda d: str(d / "missing.json"), "cannot read hardware profile"),
])
def test_bad_hardware_on_the_command_line_is_one_line_and_exit_2(capsys, tmp_path, make, match):
    code, out, err = run_cli(capsys, "simulate", "--hardware", make(tmp_path), "--duration", "0.1",
                          "--hold", "0")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and match in err and "--hardware" in err


def test_the_live_viewer_loop_runs_through_the_hardware_profile():
    from pumactl.viewer import LiveLoop

    ideal = LiveLoop("pd", "disturbance+payload", duration_s=0.5, hold_s=0.1)
    puma = LiveLoop("pd", "disturbance+payload", duration_s=0.5, hold_s=0.1, hardware="puma",
                    gains={"pd": {"kp": 4e4, "kv": 400}})
    taus = []
    for _ in range(300):
        ideal.step()
        puma.step()
        taus.append(puma.tau.copy())
    assert np.all(np.abs(np.array(taus)) <= PUMA_TORQUE_LIMITS_NM[None, :])
    assert np.any(np.abs(np.array(taus)) == PUMA_TORQUE_LIMITS_NM[None, :])  # it saturated
    assert "puma hardware" in puma.status()[1] and not ideal.diverged
