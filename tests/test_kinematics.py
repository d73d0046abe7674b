"""Forward and inverse kinematics at the flange and at a tool point (pumactl.kinematics)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from pumactl import kinematics as kin
from pumactl import params
from pumactl.model import load_model, pose

DATA = Path(__file__).parent / "data"
TOOL = np.array([0.01, -0.02, 0.1])


def _random_q(rng: np.random.Generator) -> np.ndarray:
    """Angles inside the joint ranges, kept off the wrist singularity (|q5| > 10°)."""
    lim = params.JOINT_LIMITS_RAD
    q = rng.uniform(lim[:, 0], lim[:, 1])
    q[4] = math.copysign(rng.uniform(0.18, 1.7), rng.uniform(-1, 1))
    return q


def _mujoco_pose(q: np.ndarray, tool: np.ndarray | None = None) -> np.ndarray:
    """The flange (or tool point) pose of the MuJoCo model, relative to its base body."""
    m = load_model(scene=False)
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    site = m.site("flange").id
    t = np.eye(4)
    t[:3, :3] = d.site_xmat[site].reshape(3, 3)
    t[:3, 3] = d.site_xpos[site] - d.xpos[m.body("base").id]
    if tool is not None:
        t[:3, 3] += t[:3, :3] @ tool
    return t


def _errors(target: np.ndarray, pose_: np.ndarray) -> tuple[float, float]:
    dp, rv = kin.pose_error(target, pose_)
    return float(np.linalg.norm(dp)), float(np.linalg.norm(rv))


def test_branches_are_named_as_the_toolbox_names_them():
    """Each of the eight solutions equals the Robotics Toolbox's ikine_a solution of the same
    name (mapped to this model's angles; tests/data/ik_branches_reference.json)."""
    ref = json.loads((DATA / "ik_branches_reference.json").read_text())
    assert len(ref["cases"]) >= 10
    for case in ref["cases"]:
        sols = kin.ik_branches(np.array(case["pose"]))
        assert set(sols) == set(kin.BRANCHES) == set(case["branches"])
        for name, q_ref in case["branches"].items():
            diff = kin._wrap(sols[name] - np.array(q_ref))
            assert np.abs(diff).max() < 1e-9, (name, diff)


def test_the_wrist_letter_convention_is_the_documented_one():
    """docs/tool-space.md ("Which wrist is noflip"): on the Toolbox's own solutions, mapped link
    by link, noflip is q5 < 0 here and flip q5 > 0; the wrist's symmetry (q4 + π, −q5,
    q6 + π) keeps the flange pose and swaps the letter, which is why the letter needs the
    link-by-link map (the arm and elbow letters stay)."""
    ref = json.loads((DATA / "ik_branches_reference.json").read_text())
    for case in ref["cases"]:
        for name, q in case["branches"].items():
            assert (q[4] < 0) == (name[2] == "n"), (name, q[4])
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = _random_q(rng)
        twin = q + np.array([0, 0, 0, np.pi, 0, np.pi])
        twin[4] = -q[4]
        assert np.abs(kin.fkine(twin) - kin.fkine(q)).max() < 1e-12
        a, b = kin.branch_of(q), kin.branch_of(kin._wrap(twin))
        assert a[:2] == b[:2] and {a[2], b[2]} == {"n", "f"}
    doc = " ".join((DATA.parent.parent / "docs" / "tool-space.md").read_text().split())
    assert "noflip is `q5 < 0` here, flip `q5 > 0`" in doc
    assert "`q = (q1ˢ − π, q2ˢ − π, q3ˢ − π, q4ˢ − π, π − q5ˢ, −q6ˢ)`" in doc


def test_pose_from_xyz_rpy_takes_its_angles_by_name_with_their_unit():
    deg = kin.pose_from_xyz_rpy((0.1, 0.2, 0.3), rpy_deg=(180, 0, 30))
    rad = kin.pose_from_xyz_rpy((0.1, 0.2, 0.3), rpy_rad=np.radians([180, 0, 30]))
    assert np.array_equal(deg, rad)
    assert np.array_equal(kin.pose_from_xyz_rpy((0.1, 0.2, 0.3))[:3, :3], np.eye(3))
    with pytest.raises(TypeError, match="by name with their unit, rpy_rad=.*rpy_deg="):
        kin.pose_from_xyz_rpy((0.1, 0.2, 0.3), (180, 0, 30))  # degrees would have been radians
    with pytest.raises(TypeError, match="not both"):
        kin.pose_from_xyz_rpy((0, 0, 0), rpy_rad=(0, 0, 0), rpy_deg=(0, 0, 0))
    with pytest.raises(ValueError, match="rpy_deg must be"):
        kin.pose_from_xyz_rpy((0, 0, 0), rpy_deg=(1, 2))


@pytest.mark.parametrize("tool", [None, TOOL])
def test_every_branch_reaches_the_target_to_1e9(tool):
    """Random reachable poses: all eight branches found, pairwise distinct, and forward
    kinematics of each (numpy D-H and the MuJoCo model) equals the target to 1e-9 m and
    1e-9 rad; the configuration the pose came from is one of them."""
    rng = np.random.default_rng(7)
    for _ in range(40):
        q = _random_q(rng)
        target = kin.fkine(q, tool)
        sols = kin.ik_branches(target, tool)
        assert len(sols) == 8
        qs = np.array(list(sols.values()))
        gaps = [np.abs(kin._wrap(a - b)).max() for i, a in enumerate(qs) for b in qs[i + 1:]]
        assert min(gaps) > 1e-6
        for name, qb in sols.items():
            for reached in (kin.fkine(qb, tool), _mujoco_pose(qb, tool)):
                ep, eo = _errors(target, reached)
                assert ep < 1e-9 and eo < 1e-9, (name, ep, eo)
        assert min(np.abs(kin._wrap(qs - q)).max(axis=1)) < 1e-9
        assert kin.branch_of(q) in kin.BRANCHES


def test_ikine_a_respects_the_joint_limits_and_names_the_joint():
    rng = np.random.default_rng(3)
    lim = params.JOINT_LIMITS_RAD
    found_outside = False
    for _ in range(30):
        target = kin.fkine(_random_q(rng))
        for name in kin.BRANCHES:
            raw = kin.ikine_a(target, name, limits=False)
            try:
                q = kin.ikine_a(target, name)
            except kin.IKError as exc:
                found_outside = True
                assert f"branch {name!r}" in str(exc) and "outside its range" in str(exc)
                assert "mm" in str(exc)
                continue
            assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])
            assert np.abs(kin._wrap(q - raw)).max() < 1e-12  # moved by whole turns only
    assert found_outside


def test_joint6_is_moved_by_whole_turns_into_its_range():
    """q6's range is ±266°: a solution at −170° may also be +190°; both are inside."""
    q = np.array([0.3, -0.8, 1.2, 0.2, 0.6, math.radians(-170)])
    assert np.abs(kin.ikine_a(kin.fkine(q), kin.branch_of(q)) - q).max() < 1e-9


@pytest.mark.parametrize(("xyz", "why"), [
    ((1.0, 0.0, 0.3), "from the shoulder in the arm plane"),
    ((0.05, 0.05, 0.3), "from the joint-1 axis, less than the shoulder offset"),
    ((0.0, 0.0, 1.2), "out of reach"),
])
def test_unreachable_poses_are_refused_by_name(xyz, why):
    target = kin.pose_from_xyz_rpy(xyz, rpy_rad=(math.pi, 0.0, 0.0))
    with pytest.raises(kin.IKError, match="out of reach") as info:
        kin.ikine_a(target)
    assert why in str(info.value)
    assert f"x, y, z = {xyz[0] * 1e3:.1f}, {xyz[1] * 1e3:.1f}, {xyz[2] * 1e3:.1f} mm" in str(
        info.value)
    with pytest.raises(kin.IKError, match="no joint angles inside the limits reach it"):
        kin.ikine_lm(target, restarts=2)


def test_wrist_singular_pose_is_solved_with_q4_fixed():
    """At q5 = 0 only q4 + q6 is determined: q4 = 0 (noflip) or π (flip), FK still exact."""
    q = np.array([0.2, -0.5, 0.9, 0.4, 0.0, 0.3])
    target = kin.fkine(q)
    for name, qb in kin.ik_branches(target).items():
        ep, eo = _errors(target, kin.fkine(qb))
        assert ep < 1e-9 and eo < 1e-9, name
    sol = kin.ik_branches(target)
    assert {sol["lun"][3], sol["luf"][3]} <= {0.0, math.pi}


@pytest.mark.parametrize("tool", [None, TOOL])
def test_ikine_lm_reaches_random_poses_inside_the_limits(tool):
    rng = np.random.default_rng(11)
    lim = params.JOINT_LIMITS_RAD
    for _ in range(6):
        q = _random_q(rng)
        target = kin.fkine(q, tool)
        res = kin.ikine_lm(target, q + rng.normal(0.0, 0.2, 6).clip(-0.3, 0.3), tool_m=tool)
        ep, eo = _errors(target, _mujoco_pose(res.q, tool))
        assert ep < 1e-9 and eo < 1e-9
        assert np.all(res.q >= lim[:, 0]) and np.all(res.q <= lim[:, 1])


def test_ikine_lm_stops_at_a_limit_it_may_not_cross():
    """Ranges of ±0.3 rad about a configuration with q5 = 130°, but j5 held to ±100°: no
    solution lies inside (the other branches are far outside), so LM refuses rather than
    return the clipped best effort."""
    q = np.array([0.2, -0.6, 1.0, 0.3, math.radians(130.0), 0.2])
    narrow = np.stack([q - 0.3, q + 0.3], axis=1)
    narrow[4] = [-math.radians(100.0), math.radians(100.0)]
    for s in kin.ik_branches(kin.fkine(q)).values():
        assert not np.all(kin.within_limits(s, narrow))
    with pytest.raises(kin.IKError, match="no joint angles inside the limits"):
        kin.ikine_lm(kin.fkine(q), q_init=np.clip(q, narrow[:, 0], narrow[:, 1]),
                     limits=narrow, restarts=3)


def test_parse_branch_letters_and_words():
    assert kin.parse_branch("lun") == "lun"
    assert kin.parse_branch("nul") == "lun"
    assert kin.parse_branch("right-down-flip") == "rdf"
    assert kin.parse_branch("Left, up, noflip") == "lun"
    for bad in ("lu", "llun", "left-up", "xyz", "left-up-noflip-flip"):
        with pytest.raises(ValueError, match="branch must name the arm"):
            kin.parse_branch(bad)


def test_rpy_is_rz_ry_rx():
    r, p, y = 0.3, -0.4, 1.1
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    t = kin.pose_from_xyz_rpy((0.1, 0.2, 0.3), rpy_rad=(r, p, y))
    assert np.allclose(t[:3, :3], rz @ ry @ rx, atol=1e-15)
    xyz, rpy = kin.xyz_rpy(t)
    assert np.allclose(xyz, [0.1, 0.2, 0.3]) and np.allclose(rpy, [r, p, y], atol=1e-12)
    with pytest.raises(ValueError, match="rpy_rad must be"):
        kin.pose_from_xyz_rpy((0, 0, 0), rpy_rad=(1, 2))
    with pytest.raises(ValueError, match="rigid transform"):
        kin.ikine_a(np.diag([1.0, 1.0, 2.0, 1.0]))


def test_tool_errors_of_a_joint1_rotation():
    """q_d = q with j1 turned by δ: the tool moves on a circle about the z axis, so the
    position error is 2·ρ·sin(δ/2) (ρ its distance from the axis) and the orientation
    error is δ."""
    rng = np.random.default_rng(5)
    q = np.array([_random_q(rng) for _ in range(5)])
    delta = np.array([0.001, 0.01, 0.1, 0.5, 1.0])
    q_d = q.copy()
    q_d[:, 0] += delta
    pos_mm, ori_deg = kin.tool_errors(q, q_d, TOOL)
    rho = np.hypot(*kin.fkine(q, TOOL)[:, :2, 3].T)
    assert np.allclose(pos_mm, 2e3 * rho * np.sin(delta / 2), rtol=1e-12)
    assert np.allclose(ori_deg, np.degrees(delta), rtol=1e-10)
    p0, o0 = kin.tool_errors(q, q)
    assert np.all(p0 == 0.0) and np.all(o0 < 1e-12)


def test_named_poses():
    """qz, qr, qs, qn as the Toolbox's AKB file (qn from the standard file); all inside the
    joint ranges; qn points the flange straight down and is non-singular."""
    deg = math.pi / 180
    assert np.array_equal(pose("qz"), np.zeros(6))
    assert np.allclose(pose("qr"), np.array([0, -90, 90, 0, 0, 0]) * deg)
    assert np.allclose(pose("qs"), np.array([0, 0, 90, 0, 0, 0]) * deg)
    assert np.allclose(pose("qn"), np.array([0, -45, 180, 0, 45, 0]) * deg)
    for name in ("qz", "qr", "qs", "qn", "qf"):
        assert np.all(kin.within_limits(pose(name))), name
    t = kin.fkine(pose("qn"))
    assert np.allclose(t[:3, 2], [0, 0, -1], atol=1e-12)
    assert abs(math.sin(pose("qn")[4])) > 0.5
    # qs: stretched horizontally along x (the wrist centre at shoulder height, far out)
    ts = kin.fkine(pose("qs"))
    assert abs(ts[2, 3]) < 0.03 and ts[0, 3] > 0.8
