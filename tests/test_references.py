"""References as objects (pumactl.references): joint, multi-segment and Cartesian kinds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from pumactl import kinematics as kin
from pumactl import params
from pumactl import references as refs
from pumactl.config import RunConfig
from pumactl.model import pose
from pumactl.sim.setup import reference

DOWN = (math.pi, 0.0, 0.0)  # roll 180°: the flange's z axis points down


def _fd(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.gradient(x, t, axis=0)


def test_joint_move_on_the_loop_grid_is_the_papers_reference_bit_for_bit():
    cfg = RunConfig()
    ref = refs.JointMove(cfg.q0, cfg.qf, cfg.duration_s)
    got = ref.sample(cfg.time_s)
    want = reference(cfg.q0_rad, cfg.qf_rad, cfg.duration_s, cfg.time_s)
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a, b)
    # off the grid: the same quintic (QuinticTrajectory), and qf held afterwards
    t = np.array([0.0, 1.234, 4.9, 7.0])
    q, qd, qdd = ref.sample(t)
    s = t[:3] / 5.0
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    assert np.allclose(q[:3], cfg.q0_rad + p[:, None] * (cfg.qf_rad - cfg.q0_rad), atol=1e-14)
    assert np.array_equal(q[3], cfg.qf_rad) and not qd[3].any() and not qdd[3].any()


def test_multi_segment_speed_limits_rest_and_derivatives():
    wp = [pose("qr"), pose("qn"), pose("qn"), pose("qs")]  # a repeated point is a dwell
    m = refs.MultiSegment(q0=pose("qz"), waypoints=wp, blend_s=0.4)
    vmax = params.JOINT_SPEED_LIMIT_RAD_S
    tau = 0.4
    seg = m.segment_s
    pts = np.vstack([pose("qz"), wp])
    assert np.allclose(seg, np.maximum(np.max(np.abs(np.diff(pts, axis=0)) / vmax, axis=1),
                                       tau))
    assert m.duration_s == pytest.approx(tau + seg.sum())
    t = np.linspace(0.0, m.duration_s, 40001)
    q, qd, qdd = m.sample(t)
    assert np.array_equal(q[0], pose("qz")) and np.allclose(q[-1], pose("qs"))
    assert not qd[0].any() and not qd[-1].any()
    assert np.all(np.abs(qd) <= vmax + 1e-12)
    # every segment longer than a blend drives its slowest axis at its limit
    centres = tau / 2 + np.r_[0.0, np.cumsum(seg)]
    for i, T in enumerate(seg):
        if T > tau + 1e-9:
            mid = (centres[i] + centres[i + 1]) / 2
            k = int(np.argmin(np.abs(t - mid)))
            assert np.max(np.abs(qd[k]) / vmax) == pytest.approx(1.0, abs=1e-12)
    assert np.abs(_fd(q, t)[1:-1] - qd[1:-1]).max() < 1e-5
    assert np.abs(_fd(qd, t)[2:-2] - qdd[2:-2]).max() < 1e-2
    # via points passed within |Δv|·τ/8
    v = np.vstack([np.zeros(6), np.diff(pts, axis=0) / seg[:, None], np.zeros(6)])
    for i in range(1, len(pts) - 1):
        k = int(np.argmin(np.abs(t - centres[i])))
        assert np.abs(q[k] - pts[i]).max() <= np.abs(v[i + 1] - v[i]).max() * tau / 8 + 1e-4
    # after the end: held at rest
    qa, qda, qdda = m.sample([m.duration_s + 1.0])
    assert np.allclose(qa[0], pose("qs")) and not qda.any() and not qdda.any()


def test_multi_segment_refuses_bad_input_by_name():
    with pytest.raises(ValueError, match="qd_max must be > 0"):
        refs.MultiSegment(q0=pose("qz"), waypoints=[pose("qr")], qd_max=[1, 1, 0, 1, 1, 1])
    with pytest.raises(ValueError, match=r"waypoints must have shape \(m, 6\)"):
        refs.MultiSegment(q0=pose("qz"), waypoints=[[1, 2, 3]])
    with pytest.raises(ValueError, match="blend_s must be > 0"):
        refs.MultiSegment(q0=pose("qz"), waypoints=[pose("qr")], blend_s=0)


def _line() -> refs.CartesianPolyline:
    a = kin.pose_from_xyz_rpy((0.45, 0.05, 0.05), rpy_rad=DOWN)
    b = kin.pose_from_xyz_rpy((0.6, 0.3, 0.2), rpy_rad=(math.pi - 0.3, 0.2, 0.4))
    return refs.CartesianPolyline(poses=[a, b], durations_s=[2.0], tool_m=(0, 0, 0.05))


def test_cartesian_line_is_straight_slerped_and_its_joint_rates_are_exact():
    line = _line()
    t = np.linspace(0.0, 2.0, 4001)
    q, qd, qdd = line.sample(t)
    poses, twist, dtwist = line.task(t)
    reached = kin.fkine(q, line.tool_m)
    dp, rv = kin.pose_error(poses, reached)
    assert np.abs(dp).max() < 1e-9 and np.abs(rv).max() < 1e-9
    a, b = np.array(line.poses)
    s = np.clip(t / 2.0, 0, 1)
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    assert np.allclose(poses[:, :3, 3], a[:3, 3] + p[:, None] * (b[:3, 3] - a[:3, 3]),
                       atol=1e-14)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix([a[:3, :3], b[:3, :3]]))
    assert np.allclose(poses[:, :3, :3], slerp(p).as_matrix(), atol=1e-12)
    # q̇ and q̈ are the derivatives of q, and J·q̇ is the tool's twist
    assert np.abs(_fd(q, t)[1:-1] - qd[1:-1]).max() < 1e-5
    assert np.abs(_fd(qd, t)[1:-1] - qdd[1:-1]).max() < 1e-3
    eps = 1e-6
    dx = kin.pose_error(kin.fkine(q[1000] + eps * qd[1000], line.tool_m), reached[1000])
    assert np.allclose(np.r_[dx] / eps, twist[1000], atol=1e-5)
    assert not qd[0].any() or np.abs(qd[0]).max() < 1e-12
    assert np.abs(qd[-1]).max() < 1e-12 and np.abs(dtwist[-1]).max() < 1e-12


def test_circle_closed_in_its_plane_at_the_quintic_speed():
    c = refs.CartesianCircle(centre_m=(0.5, 0.15, 0.1), radius_m=0.1, plane="xy", move_s=4.0)
    t = np.linspace(0.0, 4.0, 4001)
    q, qd, _ = c.sample(t)
    tip = kin.fkine(q)
    assert np.allclose(np.linalg.norm(tip[:, :3, 3] - [0.5, 0.15, 0.1], axis=1), 0.1,
                       atol=1e-9)
    assert np.allclose(tip[:, 2, 3], 0.1, atol=1e-9)
    assert np.allclose(tip[:, :3, :3], tip[0, :3, :3], atol=1e-9)
    assert np.allclose(tip[:, :3, 2], [0, 0, -1], atol=1e-9)  # flange down throughout
    assert np.allclose(q[0], q[-1], atol=1e-9)  # closed, and no joint turned by 2π
    speed = np.linalg.norm(c.task(t)[1][:, :3], axis=1)
    assert speed.max() == pytest.approx(1.875 * 2 * math.pi * 0.1 / 4.0, rel=1e-6)
    assert kin.branch_of(q[0]) == "luf"


def test_square_is_a_closed_polyline():
    corners = [(0.4, 0.05, 0.0), (0.6, 0.05, 0.0), (0.6, 0.25, 0.0), (0.4, 0.25, 0.0),
               (0.4, 0.05, 0.0)]
    sq = refs.CartesianPolyline(poses=[kin.pose_from_xyz_rpy(p, rpy_rad=DOWN) for p in corners],
                                durations_s=[1.0] * 4, label="square")
    q, qd, _ = sq.sample(np.array([0.0, 1.0, 2.0, 3.0, 4.0]))
    assert np.allclose(kin.fkine(q)[:, :3, 3], corners, atol=1e-9)
    assert np.abs(qd).max() < 1e-12  # at rest at every corner


def test_unreachable_too_fast_and_singular_paths_are_refused():
    with pytest.raises(kin.IKError, match="out of reach"):
        refs.CartesianCircle(centre_m=(0.8, 0.15, 0.1), radius_m=0.2)
    with pytest.raises(kin.IKError, match=r"over its limit .* rad/s"):
        refs.CartesianCircle(centre_m=(0.5, 0.15, 0.1), radius_m=0.1, move_s=0.3)
    # a straight line whose orientation needs q5 through 0 on a fixed wrist branch
    q_a = np.array([0.1, -0.7, 2.6, 0.2, 0.25, 0.1])
    q_b = q_a.copy()
    q_b[4] = -0.25
    with pytest.raises(kin.IKError, match="wrist singularity") as info:
        refs.CartesianPolyline(poses=[kin.fkine(q_a), kin.fkine(q_b)], durations_s=[2.0],
                               branch=kin.branch_of(q_a))
    assert "t = " in str(info.value) and "mm" in str(info.value)


@pytest.mark.parametrize("make", [
    lambda: refs.JointMove(pose("qz"), pose("qf"), 5.0),
    lambda: refs.MultiSegment(q0=pose("qz"), waypoints=[pose("qr"), pose("qn")]),
    _line,
    lambda: refs.CartesianCircle(centre_m=(0.5, 0.15, 0.1), radius_m=0.05, plane="xz"),
])
def test_round_trip_through_plain_data(make):
    ref = make()
    back = refs.from_dict(ref.to_dict())
    assert back == ref and hash(back) == hash(ref)
    t = np.linspace(0.0, ref.duration_s, 7)
    for a, b in zip(ref.sample(t), back.sample(t), strict=True):
        assert np.array_equal(a, b)


def test_from_dict_names_the_valid_kinds():
    with pytest.raises(ValueError, match="reference kind must be one of"):
        refs.from_dict({"kind": "spline"})
    with pytest.raises(ValueError, match="circle reference"):
        refs.from_dict({"kind": "circle", "centre_m": [0.5, 0.1, 0.1], "radius_m": 0.1,
                        "colour": "red"})


# --------------------------------------------------------------------------------------------
# in the loop


def _circle() -> refs.CartesianCircle:
    return refs.CartesianCircle(centre_m=(0.5, 0.15, 0.1), radius_m=0.08, move_s=2.0,
                                tool_m=(0.0, 0.0, 0.05))


def test_simulate_follows_a_reference_and_reports_errors_at_the_tool():
    from pumactl.simulate import simulate

    c = _circle()
    r = simulate("pd", "nominal", reference=c, hold_s=0.5)
    assert r.duration_s == 2.0 and r.hold_s == 0.5
    q_d, qd_d, qdd_d = c.sample(r.time_s)
    assert np.array_equal(r.q_d, q_d) and np.array_equal(r.qd_d, qd_d)
    assert np.array_equal(r.q[0], c.q_start)
    tip = kin.fkine(r.q_d, c.tool_m)[:, :3, 3]
    assert np.allclose(np.linalg.norm(tip - c.centre_m, axis=1), 0.08, atol=1e-9)
    rep = r.report()
    assert rep["reference"] == c.to_dict() and rep["tool"]["tool_m"] == [0.0, 0.0, 0.05]
    pos, ori = kin.tool_errors(r.q, r.q_d, c.tool_m)
    assert rep["tool"]["max_position_error_mm"] == float(pos.max()) > 0.0
    assert rep["tool"]["rms_orientation_error_deg"] == pytest.approx(
        float(np.sqrt(np.mean(ori**2))), rel=1e-15)


def test_lockstep_batch_follows_the_same_reference():
    from pumactl.batch import BatchRun, simulate_batch
    from pumactl.controllers import make_law
    from pumactl.scenarios import get_scenario
    from pumactl.sim.setup import plant_model
    from pumactl.simulate import simulate

    cfg = RunConfig(reference=_circle(), hold_s=0.2)
    scen = get_scenario("nominal")
    run = BatchRun(plant_model(scen, cfg, visual=False), scen.nominal_model(), make_law("pd"))
    out = simulate_batch([run], cfg, keep=[0])[0]
    serial = simulate("pd", scen, cfg)
    assert np.array_equal(out.result.q_d, serial.q_d)
    assert np.max(np.abs(out.result.q - serial.q)) < 1e-9


def test_run_config_takes_the_references_start_length_and_tool():
    c = _circle()
    cfg = RunConfig(reference=c, dt_s=0.003, hold_s=0.6)
    assert cfg.duration_s == pytest.approx(2.001) and cfg.q0 == tuple(c.q_start.tolist())
    assert cfg.tool_m == (0.0, 0.0, 0.05)
    back = RunConfig.from_dict(cfg.to_dict())
    assert back == cfg and back.reference == c
    assert "reference" not in RunConfig().to_dict() and "tool_m" not in RunConfig().to_dict()
    with pytest.raises(ValueError, match="q0 comes from the reference"):
        cfg.replace(q0=pose("qr"))
    with pytest.raises(ValueError, match="differs from the reference's tool point"):
        RunConfig(reference=c, tool_m=(0.0, 0.0, 0.1))
    with pytest.raises(ValueError, match="reference must be a pumactl.references.Reference"):
        RunConfig(reference="circle")


def test_the_live_viewer_follows_a_reference_as_simulate_does():
    from pumactl import viewer
    from pumactl.simulate import simulate

    c = _circle()
    loop = viewer.LiveLoop("pd", "nominal", hold_s=0.1, reference=c)
    assert loop.n_steps == 2100
    loop.step(1500)
    ref = simulate("pd", "nominal", reference=c, hold_s=0.1)
    assert np.array_equal(loop.reference_at(1500)[0], ref.q_d[1500])
    np.testing.assert_allclose(loop.data.qpos[loop.qadr], ref.q[1500], atol=1e-9)
