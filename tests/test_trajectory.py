"""jtraj (Corke's quintic) and the allocation-free QuinticTrajectory evaluator."""

from __future__ import annotations

import json
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from pumactl import params
from pumactl.trajectory import QuinticTrajectory, jtraj

DATA = Path(__file__).parent / "data"
KIN = json.loads((DATA / "kinematics_reference.json").read_text())
RNE = json.loads((DATA / "rne_reference.json").read_text())

Q0 = np.zeros(6)
QF = params.Q_GOAL_PAPER_RAD
DQ = QF - Q0
S_PEAK_ACC = 0.5 - np.sqrt(3.0) / 6.0  # where 60s − 180s² + 120s³ peaks on [0, 1]


def test_jtraj_integer_n_samples_normalised_time_with_boundary_values() -> None:
    q, qd, qdd = jtraj(Q0, QF, 11)
    assert q.shape == qd.shape == qdd.shape == (11, 6)
    np.testing.assert_array_equal(q[0], Q0)
    np.testing.assert_allclose(q[-1], QF, rtol=0, atol=1e-14)
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-14)
    np.testing.assert_allclose(qdd[[0, -1]], 0.0, atol=1e-13)
    s = np.linspace(0, 1, 11)[:, None]
    np.testing.assert_allclose(q, Q0 + DQ * (6 * s**5 - 15 * s**4 + 10 * s**3), atol=1e-15)


def test_jtraj_reproduces_the_reference_samples_of_the_paper_move() -> None:
    q, qd, qdd = jtraj(Q0, QF, 11)
    seen = 0
    for s in RNE["public"]:
        if s["kind"] != "paper_jtraj_n11":
            continue
        k = int(s["id"].removeprefix("jtraj"))
        assert s["s_normalised"] == pytest.approx(k / 10)
        np.testing.assert_allclose(q[k], s["q"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(qd[k], s["qd"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(qdd[k], s["qdd"], rtol=0, atol=1e-12)
        seen += 1
    assert seen >= 2


def test_jtraj_peak_velocity_and_acceleration_ratios_in_normalised_time() -> None:
    ref = KIN["jtraj"]
    _, qd, qdd = jtraj(Q0, QF, np.array([0.0, S_PEAK_ACC, 0.5, 1.0]))
    np.testing.assert_allclose(qd[2] / DQ, ref["peak_qd_over_dq"], rtol=1e-14)
    np.testing.assert_allclose(qdd[1] / DQ, ref["peak_qdd_over_dq"], rtol=1e-13)
    assert ref["peak_qd_over_dq"] == 1.875
    assert ref["peak_qdd_over_dq"] == pytest.approx(5.7735, abs=1e-4)
    # and they are the maxima over a dense grid
    _, qd_d, qdd_d = jtraj(Q0, QF, 2001)
    j = np.argmax(np.abs(DQ))
    assert np.max(qd_d[:, j] / DQ[j]) == pytest.approx(1.875, abs=1e-12)
    assert np.max(qdd_d[:, j] / DQ[j]) == pytest.approx(10 / np.sqrt(3), abs=1e-5)


@pytest.mark.parametrize("duration", [0.5, 2.0, 7.3])
def test_jtraj_real_time_velocity_scales_as_1_over_t_and_acceleration_as_1_over_t2(
    duration: float,
) -> None:
    n = 21
    qn, qdn, qddn = jtraj(Q0, QF, n)
    q, qd, qdd = jtraj(Q0, QF, np.linspace(0.0, duration, n))
    np.testing.assert_allclose(q, qn, rtol=0, atol=1e-14)
    np.testing.assert_allclose(qd, qdn / duration, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(qdd, qddn / duration**2, rtol=1e-12, atol=1e-13)


def test_jtraj_boundary_velocities_are_honoured_in_both_time_forms() -> None:
    v0 = np.array([0.1, -0.2, 0.3, 0.0, 0.5, -0.6])
    v1 = np.array([-0.3, 0.1, 0.0, 0.2, -0.4, 0.7])
    for t, scale in [(11, 1.0), (np.linspace(0, 3.0, 11), 1.0)]:
        q, qd, _ = jtraj(Q0, QF, t, qd0=v0 * scale, qd1=v1 * scale)
        np.testing.assert_allclose(q[[0, -1]], [Q0, QF], atol=1e-14)
        np.testing.assert_allclose(qd[0], v0, atol=1e-14)
        np.testing.assert_allclose(qd[-1], v1, atol=1e-13)


def test_jtraj_accepts_any_joint_count_when_lengths_agree() -> None:
    q, qd, qdd = jtraj([0.0, 1.0], [1.0, -1.0], 5)
    assert q.shape == (5, 2)


def test_quintic_sample_equals_jtraj_at_the_same_times() -> None:
    duration = 2.5
    times = np.linspace(0.0, duration, 37)
    ref = jtraj(Q0, QF, times)
    traj = QuinticTrajectory(Q0, QF, duration)
    q, qd, qdd = np.empty(6), np.empty(6), np.empty(6)
    for k, t in enumerate(times):
        traj.sample(float(t), q, qd, qdd)
        np.testing.assert_allclose(q, ref[0][k], rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(qd, ref[1][k], rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(qdd, ref[2][k], rtol=1e-12, atol=1e-12)
    many = traj.sample_many(times)
    for got, want in zip(many, ref, strict=True):
        assert got.shape == (37, 6)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_quintic_holds_qf_at_rest_after_the_duration() -> None:
    traj = QuinticTrajectory(Q0, QF, 1.0)
    q, qd, qdd = np.full(6, np.nan), np.full(6, np.nan), np.full(6, np.nan)
    traj.sample(5.0, q, qd, qdd)
    np.testing.assert_array_equal(q, QF)
    np.testing.assert_array_equal(qd, 0.0)
    np.testing.assert_array_equal(qdd, 0.0)
    qm, qdm, qddm = traj.sample_many([0.5, 1.0, 1.5, 100.0])
    np.testing.assert_allclose(qm[1:], np.broadcast_to(QF, (3, 6)), atol=1e-15)
    np.testing.assert_array_equal(qdm[1:], 0.0)
    np.testing.assert_array_equal(qddm[1:], 0.0)


def test_quintic_sample_writes_in_place_without_allocating_arrays() -> None:
    traj = QuinticTrajectory(Q0, QF, 2.0)
    q, qd, qdd = np.empty(6), np.empty(6), np.empty(6)
    ids = (id(q), id(qd), id(qdd))
    traj.sample(0.1, q, qd, qdd)  # warm up
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        for k in range(2000):
            traj.sample(k * 1e-3, q, qd, qdd)
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    grown = sum(st.size_diff for st in after.compare_to(before, "filename"))
    assert grown < 4096, f"sample() retained {grown} bytes over 2000 calls"
    assert (id(q), id(qd), id(qdd)) == ids
    assert traj.sample(0.3, q, qd, qdd) is None


def test_quintic_rejects_negative_or_non_finite_time() -> None:
    traj = QuinticTrajectory(Q0, QF, 1.0)
    buf = np.empty(6), np.empty(6), np.empty(6)
    for t in (-1e-9, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="^t must be a finite time >= 0"):
            traj.sample(t, *buf)
    with pytest.raises(ValueError, match="^times must be >= 0"):
        traj.sample_many([0.0, -0.5])
    with pytest.raises(ValueError, match="^times must be finite"):
        traj.sample_many([0.0, np.nan])
    with pytest.raises(ValueError, match="^times must be a scalar or 1-D"):
        traj.sample_many(np.zeros((2, 2)))


def test_quintic_exposes_read_only_endpoints_and_duration() -> None:
    traj = QuinticTrajectory(Q0, QF, 3.0)
    assert traj.duration_s == 3.0
    np.testing.assert_array_equal(traj.qf, QF)
    with pytest.raises(ValueError):
        traj.q0[0] = 1.0
    assert "duration_s=3.0" in repr(traj)


@pytest.mark.parametrize(
    ("args", "arg"),
    [
        ((Q0, np.zeros(5), 1.0), "qf"),
        ((np.zeros((2, 3)), QF, 1.0), "q0"),
        ((Q0, [np.nan] * 6, 1.0), "qf"),
        ((Q0, QF, 0.0), "duration_s"),
        ((Q0, QF, -2.0), "duration_s"),
        ((Q0, QF, float("inf")), "duration_s"),
    ],
)
def test_quintic_constructor_rejects_bad_arguments_naming_them(args: tuple, arg: str) -> None:
    with pytest.raises(ValueError, match=rf"^{arg} must"):
        QuinticTrajectory(*args)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"t": 1}, r"^t as a sample count must be an integer >= 2"),
        ({"t": 0}, r"^t as a sample count must be an integer >= 2"),
        ({"t": True}, r"^t must be an integer sample count"),
        ({"t": 11.0}, r"^t must be an integer sample count >= 2 or a 1-D array"),
        ({"t": [1.0]}, r"^t as an array of times must be 1-D with at least 2"),
        ({"t": [0.0, 0.5, 0.5, 1.0]}, r"^t must be strictly increasing"),
        ({"t": [0.0, 2.0, 1.0]}, r"^t must be strictly increasing"),
        ({"t": [0.0, np.inf]}, r"^t must be finite"),
        ({"t": [-1.0, 1.0]}, r"^t must start at a time >= 0"),
        ({"t": [0.0, 0.0]}, r"^t must be strictly increasing"),
        ({"t": np.zeros((2, 2))}, r"^t as an array of times must be 1-D"),
        ({"qf": np.zeros(4)}, r"^qf must have shape \(6,\)"),
        ({"q0": 0.0}, r"^q0 must be a non-empty 1-D array"),
        ({"qd0": np.zeros(3)}, r"^qd0 must have shape \(6,\)"),
        ({"qd1": [np.nan] * 6}, r"^qd1 must be finite"),
    ],
)
def test_jtraj_rejects_bad_arguments_naming_them(kwargs: dict, match: str) -> None:
    call = {"q0": Q0, "qf": QF, "t": 11} | kwargs
    with pytest.raises(ValueError, match=match):
        jtraj(call["q0"], call["qf"], call["t"], qd0=call.get("qd0"), qd1=call.get("qd1"))


def test_jtraj_accepts_numpy_integer_sample_count() -> None:
    q, _, _ = jtraj(Q0, QF, np.int64(5))
    assert q.shape == (5, 6)
