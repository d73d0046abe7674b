"""The ``puma`` profile against its sources (issue 32): Corke's encoder counts (checked with
the 1990 counts-per-degree listing), joint speed limits reported and counted as a
constraint, the torque limits stated against ``Km · I_max · |G|``, the 924 µs servo period
as a profile of its own. Each figure is pinned to its source table, so the old assumption
(1000 counts on every joint) fails here."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_cli

from pumactl import params
from pumactl.batch import batch_inputs, simulate_batch
from pumactl.config import DEFAULT_DT_S, RunConfig
from pumactl.constraints import Constraints, check_runs
from pumactl.hardware import (
    HARDWARE,
    PUMA_COUNTS_PER_JOINT_DEG_1990,
    PUMA_CURRENT_LIMIT_A,
    PUMA_ENCODER_COUNTS_PER_REV,
    PUMA_SERVO_PERIOD_S,
    PUMA_TORQUE_CONSTANT_NM_PER_A,
    PUMA_TORQUE_LIMITS_NM,
    HardwareProfile,
    current_loop_torque_nm,
)
from pumactl.metrics import worst_joint
from pumactl.references import MultiSegment
from pumactl.simulate import simulate
from pumactl.sweep import RunSpec

PUMA = HARDWARE["puma"]
# a 90° move of every joint in 0.6 s: jtraj's peak speed 1.875·(π/2)/0.6 = 4.9 rad/s is above
# the arm's limits on joints 1-3 and under them on the wrist's 5.09-5.74 rad/s
FAST = {"duration_s": 0.6, "hold_s": 0.2, "qf": (np.pi / 2,) * 6}

# Corke 1996, Visual Control of Robot Manipulators, ch. 2 (the PUMA 560 tables)
CORKE_COUNTS_PER_MOTOR_REV = [1000, 800, 1000, 1000, 1000, 500]
CORKE_JOINT_LSB_DEG = [0.00575, 0.00417, 0.0067, 0.00473, 0.00501, 0.00939]
CORKE_SPEED_LIMIT_RAD_S = [1.92, 1.51, 2.40, 5.34, 5.09, 5.74]
CORKE_KM_NM_PER_A = [0.227, 0.228, 0.238, 0.0675, 0.0718, 0.0534]
CORKE_IMAX_A = [8.83, 8.77, 8.74, 4.42, 4.42, 4.49]
# the independent 1990 listing, counts per joint degree
LISTING_1990_COUNTS_PER_DEG = [173.92, 239.59, 149.18, 211.21, 199.79, 106.51]
# AKB 1986 Table 7 as quoted
AKB_TORQUE_LIMITS_NM = [97.6, 186.4, 89.4, 24.2, 20.1, 21.3]


# ------------------------------------------------------------------------- encoders

def test_encoder_counts_are_corkes_table_not_1000_on_every_joint():
    assert PUMA.encoder_counts_per_rev.tolist() == CORKE_COUNTS_PER_MOTOR_REV
    assert PUMA_ENCODER_COUNTS_PER_REV.tolist() == CORKE_COUNTS_PER_MOTOR_REV
    assert not np.array_equal(PUMA.encoder_counts_per_rev, np.full(6, 1000.0))


def test_counts_times_gear_ratio_give_the_1990_counts_per_joint_degree():
    per_deg = PUMA.encoder_counts_per_rev * np.abs(params.GEAR_RATIO) / 360.0
    assert np.round(per_deg, 2).tolist() == LISTING_1990_COUNTS_PER_DEG
    assert PUMA_COUNTS_PER_JOINT_DEG_1990.tolist() == LISTING_1990_COUNTS_PER_DEG
    # 1000 counts on joint 2 would give 299.49 counts/deg, on joint 6 213.02
    old = 1000 * np.abs(params.GEAR_RATIO) / 360.0
    assert np.round(old[[1, 5]], 2).tolist() != [LISTING_1990_COUNTS_PER_DEG[i] for i in (1, 5)]


def test_resolution_at_the_joint_is_corkes_lsb():
    lsb_deg = np.degrees(PUMA.resolution_rad)
    assert [float(f"{x:.3g}") for x in lsb_deg] == CORKE_JOINT_LSB_DEG
    np.testing.assert_allclose(PUMA.resolution_rad, 2 * np.pi / (
        np.array(CORKE_COUNTS_PER_MOTOR_REV) * np.abs(params.GEAR_RATIO)), rtol=1e-15)


def test_measured_q_is_a_whole_number_of_the_per_joint_counts():
    r = simulate("pd", "payload", hardware="puma", duration_s=0.4, hold_s=0.1)
    counts = r.q_meas / PUMA.resolution_rad[None, :]
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)


# ------------------------------------------------------------------------- torque limits

def test_torque_limits_are_stated_against_the_current_loop_bound():
    assert PUMA_TORQUE_CONSTANT_NM_PER_A.tolist() == CORKE_KM_NM_PER_A
    assert PUMA_CURRENT_LIMIT_A.tolist() == CORKE_IMAX_A
    bound = current_loop_torque_nm()
    np.testing.assert_allclose(bound, np.array(CORKE_KM_NM_PER_A) * CORKE_IMAX_A
                               * np.abs(params.GEAR_RATIO), rtol=1e-15)
    # the figures the docstring and docs/hardware.md state
    assert np.round(bound, 1).tolist() == [125.5, 215.6, 111.7, 22.7, 22.8, 18.4]
    # the quoted AKB limits are kept: below the bound on joints 1-3 (friction, gear losses),
    # above it on joints 4 and 6 (7 % and 16 %), as documented
    assert PUMA.torque_limit_nm.tolist() == AKB_TORQUE_LIMITS_NM == PUMA_TORQUE_LIMITS_NM.tolist()
    ratio = PUMA.torque_limit_nm / bound
    assert np.round(100 * (1 - ratio[:3])).tolist() == [22.0, 14.0, 20.0]
    assert np.round(100 * (ratio[[3, 5]] - 1)).tolist() == [7.0, 16.0]
    assert ratio[4] < 1.0


# ------------------------------------------------------------------------- speed limits

def test_speed_limits_are_corkes_and_the_references_use_the_same():
    assert PUMA.speed_limit_rad_s.tolist() == CORKE_SPEED_LIMIT_RAD_S
    assert list(MultiSegment(q0=params.Q_ZERO_RAD, waypoints=[params.Q_GOAL_RAD]).qd_max) \
        == CORKE_SPEED_LIMIT_RAD_S
    assert HARDWARE["ideal"].speed_limit_rad_s is None


def test_speed_limit_fraction_counts_the_samples_above_the_limit_per_joint():
    r = simulate("pd", "nominal", hardware="puma", **FAST)
    m = r.metrics()
    expected = np.mean(np.abs(r.qd) > np.array(CORKE_SPEED_LIMIT_RAD_S)[None, :], axis=0)
    assert m["metrics"]["speed_limit_fraction"] == expected.tolist()
    assert all(x > 0.1 for x in expected[:3]) and not np.any(expected[3:])
    assert m["overall"]["speed_limit_fraction"] == float(np.max(expected))
    rep = r.report()
    assert rep["worst_joint"]["speed_limit_fraction"] == \
        params.JOINT_NAMES[int(np.argmax(expected))]
    sat = m["metrics"]["saturation_fraction"]  # the fast move also saturates
    assert rep["worst_joint"]["saturation_fraction"] == params.JOINT_NAMES[int(np.argmax(sat))]
    slow = simulate("pd", "nominal", hardware="puma", duration_s=2.0, hold_s=0.2).report()
    assert slow["worst_joint"] == {"saturation_fraction": None, "speed_limit_fraction": None}


def test_ideal_hardware_has_no_speed_limit_and_the_run_is_unchanged():
    ideal = simulate("pd", "nominal", **FAST)
    m = ideal.metrics()
    assert m["metrics"]["speed_limit_fraction"] == [0.0] * 6
    assert worst_joint(m, "speed_limit_fraction") is None
    # a profile that only adds the speed limits checks, and changes nothing in the run
    checked = simulate("pd", "nominal", hardware=HardwareProfile(
        name="limits only", speed_limit_rad_s=CORKE_SPEED_LIMIT_RAD_S), **FAST)
    assert np.array_equal(checked.q, ideal.q) and np.array_equal(checked.tau, ideal.tau)
    assert checked.metrics()["overall"]["speed_limit_fraction"] > 0.1


def test_the_lockstep_loop_counts_the_same_samples_as_its_own_log():
    spec = RunSpec("pd", hardware="puma", duration_s=0.6, hold_s=0.2)  # the paper's goal, fast
    cfg, runs = batch_inputs([spec])
    out = simulate_batch(runs, cfg, keep=[0])[0]
    assert out.status == "ok"
    qd = out.result.qd
    expected = np.mean(np.abs(qd) > np.array(CORKE_SPEED_LIMIT_RAD_S)[None, :], axis=0)
    assert out.metrics["metrics"]["speed_limit_fraction"] == expected.tolist()
    assert expected[0] > 0.1


def _row(speed, sat=0.0):
    row = {"status": "ok", "rms_error_rad": 1e-3, "saturation_fraction": sat,
           "torque_chatter_nm": 0.1, "speed_limit_fraction": speed}
    row.update({f"torque_chatter_nm_j{j}": 0.01 for j in range(1, 7)})
    return row


def test_a_run_over_the_speed_limits_breaks_the_constraint_like_saturation():
    cons = Constraints()
    assert cons.speed == 0.01
    ok = check_runs([_row(0.01)], cons, PUMA_TORQUE_LIMITS_NM)
    assert ok["violations"] == [] and ok["violation"] == 0.0
    bad = check_runs([_row(0.0), _row(0.03)], cons, PUMA_TORQUE_LIMITS_NM)
    assert bad["violations"] == ["speed"] and bad["per_run"] == [[], ["speed"]]
    assert bad["violation"] == pytest.approx((0.03 - 0.01) / 0.01, rel=1e-12)
    assert bad["speed_limit_fraction"] == 0.03
    both = check_runs([_row(0.03, sat=0.02)], cons, PUMA_TORQUE_LIMITS_NM)
    assert both["per_run"] == [["saturation", "speed"]]
    # a row stored before the figure existed counts as 0
    old = _row(0.0)
    del old["speed_limit_fraction"]
    assert check_runs([old], cons, PUMA_TORQUE_LIMITS_NM)["violations"] == []
    with pytest.raises(ValueError, match="speed must be a finite number > 0"):
        Constraints(speed=0)


# ------------------------------------------------------------------------- servo period

def test_the_924us_servo_period_is_a_profile_of_its_own():
    fast = HARDWARE["puma-924us"]
    assert fast.servo_period_s == PUMA_SERVO_PERIOD_S == 924e-6
    assert PUMA.servo_period_s is None  # the default profile keeps the 1 ms period
    same = {k: v for k, v in fast.to_dict().items()
            if k not in ("name", "description", "servo_period_s")}
    assert same == {k: v for k, v in PUMA.to_dict().items()
                    if k not in ("name", "description", "servo_period_s")}
    cfg = RunConfig(hardware="puma-924us")
    assert cfg.dt_s == 924e-6 and cfg.ctrl_dt_s == 924e-6
    assert cfg.duration_s == 5412 * 924e-6 and cfg.hold_s == 1083 * 924e-6  # rounded up
    two = RunConfig(hardware="puma-924us", control_every=2)
    assert two.dt_s == 462e-6 and two.ctrl_dt_s == 924e-6
    assert RunConfig(hardware="puma").dt_s == DEFAULT_DT_S
    with pytest.raises(ValueError, match="dt_s = 0.0005 s does not fit hardware 'puma-924us'"):
        RunConfig(hardware="puma-924us", dt_s=0.0005)
    assert RunConfig.from_dict(cfg.to_dict()) == cfg


def test_a_run_on_the_924us_profile_steps_every_924us():
    r = simulate("pd", "nominal", hardware="puma-924us", duration_s=0.3, hold_s=0.1)
    assert r.dt_s == 924e-6
    np.testing.assert_allclose(np.diff(r.time_s), 924e-6, rtol=1e-9)
    counts = r.q_meas / PUMA.resolution_rad[None, :]
    np.testing.assert_allclose(counts, np.round(counts), rtol=0, atol=1e-6)


def test_servo_period_field_is_validated():
    with pytest.raises(ValueError, match="servo_period_s must be > 0"):
        HardwareProfile.from_dict({"servo_period_s": 0})
    with pytest.raises(ValueError, match="servo_period_s must be null or a number"):
        HardwareProfile.from_dict({"servo_period_s": "1ms"})
    with pytest.raises(ValueError, match="speed_limit_rad_s must be > 0"):
        HardwareProfile.from_dict({"speed_limit_rad_s": [1, 2, 3, 4, 5, -6]})


# ------------------------------------------------------------------------- the report

def test_simulate_json_reports_the_per_joint_resolution_and_the_speed_share(capsys):
    code, out, _ = run_cli(capsys, "simulate", "--hardware", "puma", "--json",
                           "--duration", "0.5", "--hold", "0.1")
    assert code == 0
    rep = json.loads(out)
    hw = rep["hardware"]
    assert hw["encoder_counts_per_rev"] == CORKE_COUNTS_PER_MOTOR_REV
    assert [float(f"{np.degrees(x):.3g}") for x in hw["resolution_rad"]] == CORKE_JOINT_LSB_DEG
    assert hw["speed_limit_rad_s"] == CORKE_SPEED_LIMIT_RAD_S
    assert len(rep["metrics"]["speed_limit_fraction"]) == 6
    assert "speed_limit_fraction" in rep["overall"]
    assert set(rep["worst_joint"]) == {"saturation_fraction", "speed_limit_fraction"}


def test_simulate_prints_the_encoder_lsb_and_the_speed_share_on_puma_only(capsys):
    code, out, _ = run_cli(capsys, "simulate", "--hardware", "puma", "--duration", "0.6",
                           "--hold", "0.2", "--qf", "90,90,90,0,0,0")
    assert code == 0
    lines = out.splitlines()
    lsb = next(ln for ln in lines if ln.startswith("encoder LSB [deg]"))
    printed = [float(x) for x in lsb.split()[3:]]  # 4 digits: 0.00575 0.004174 ...
    np.testing.assert_allclose(printed, CORKE_JOINT_LSB_DEG, rtol=2e-3)
    speed = next(ln for ln in lines if ln.startswith("over speed limit [%]"))
    shares = [float(x) for x in speed.split()[4:]]
    assert len(shares) == 7 and all(x > 10 for x in shares[:3]) and shares[3:6] == [0, 0, 0]
    assert "most often over its speed limit: j" in out
    code, out, _ = run_cli(capsys, "simulate", "--duration", "0.6", "--hold", "0.2")
    assert code == 0
    assert "encoder LSB" not in out and "speed limit" not in out and "saturation" not in out
