"""``--to`` with named poses and joint angles, ``--interp joint|line`` and Cartesian via poses
(``--pose-waypoints``), in fresh processes."""

from __future__ import annotations

import functools
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from conftest import fresh_cli, fresh_report

from pumactl import kinematics as kin
from pumactl import references
from pumactl.cli import options
from pumactl.model import pose
from pumactl.references import from_dict

ROOT = Path(__file__).resolve().parents[1]
SHORT = ("--duration", "1.5", "--hold", "0.1")
cli = functools.partial(fresh_cli, timeout=240)
report = functools.partial(fresh_report, timeout=240)


def _wrapped(a, b) -> float:
    d = np.asarray(a) - np.asarray(b)
    return float(np.abs(np.remainder(d + np.pi, 2 * np.pi) - np.pi).max())


def test_to_a_named_pose_is_the_jtraj_to_it():
    rep = report("--to", "qr", *SHORT)
    assert rep["q0_rad"] == pose("qn").tolist() and rep["qf_rad"] == pose("qr").tolist()
    assert "reference" not in rep  # the paper's jtraj(q0, qf), not a Cartesian path
    same = report("--q0", "qn", "--qf", "qr", *SHORT)
    assert rep["metrics"] == same["metrics"]


def test_to_joint_angles_in_a_straight_line_ends_at_them():
    goal = np.radians([5, 40, 175, 3, 48, 5])  # on qn's branch
    rep = report("--to", "q=5,40,175,3,48,5", "--interp", "line", "--duration", "3",
                 "--hold", "0.1")
    ref = from_dict(rep["reference"])
    assert ref.kind == "cartesian" and ref.branch == kin.branch_of(goal)
    assert _wrapped(ref.q_end, goal) < 1e-9
    assert _wrapped(ref.q_start, pose("qn")) < 1e-9


def test_to_a_pose_in_joint_space_goes_to_its_ik_solution_on_q0s_branch():
    target = kin.pose_from_xyz_rpy((0.45, 0.25, 0.15), rpy_deg=[180, 0, 30])
    rep = report("--to", "450,250,150,180,0,30", "--interp", "joint", *SHORT)
    assert "reference" not in rep and rep["q0_rad"] == pose("qn").tolist()
    qf = np.array(rep["qf_rad"])
    np.testing.assert_allclose(kin.fkine(qf), target, rtol=0, atol=1e-12)
    assert kin.branch_of(qf) == kin.branch_of(pose("qn"))
    # each joint on the turn nearest the start: no joint turns more than half a turn
    assert np.abs(qf - pose("qn")).max() < math.pi
    line = report("--to", "450,250,150,180,0,30", *SHORT)  # the default: a straight line
    assert from_dict(line["reference"]).kind == "cartesian"
    assert _wrapped(line["qf_rad"], qf) < 1e-9  # the same goal, another path
    assert line["metrics"] != rep["metrics"]


def test_ik_near_picks_the_turn_of_q6_nearest_the_start():
    q0 = pose("qn").copy()
    q0[5] = math.radians(250.0)  # q6's range is [-266, 266] deg: two turns reach -100 deg
    t = kin.fkine(np.r_[q0[:5], math.radians(-100.0)])
    assert references.ik_near(t, kin.branch_of(q0), q0)[5] == pytest.approx(
        math.radians(260.0), abs=1e-9)
    assert references.ik_near(t, kin.branch_of(q0), pose("qn"))[5] == pytest.approx(
        math.radians(-100.0), abs=1e-9)


def test_interp_choices_are_the_libraries():
    assert options.INTERPOLATIONS == references.INTERPOLATIONS


@pytest.mark.parametrize(("argv", "match"), [
    (["--to", "q=0,-90,90,0,45,0", "--interp", "line"], "a straight line keeps one branch"),
    (["--to", "450,250,150", "--branch", "rdn"], "the start q0 lies on branch"),
    (["--to", "qr", "--branch", "lun"], "--branch applies to a pose"),
    (["--to", "qx"], "a named pose (qz, qr, qs, qn, qf) or q=DEG,..."),
    (["--to", "q=1,2,3"], "expected 6 finite comma-separated angles"),
    (["--path", "circle", "--interp", "joint"], "--interp applies to --to and --pose-waypoints"),
    (["--interp", "joint"], "--interp needs --to, --path, --waypoints or --pose-waypoints"),
])
def test_bad_targets_are_one_line_and_exit_2(argv, match):
    p = cli("simulate", *argv, *SHORT)
    assert p.returncode == 2 and match in p.stderr, p.stderr
    assert "Traceback" not in p.stderr


POSES_MM_DEG = [[450.0, 150.0, 100.0, 180.0, 0.0, 180.0],
                [550.0, 150.0, 100.0, 180.0, 0.0, 180.0],
                [550.0, 250.0, 150.0, 180.0, 0.0, 150.0]]


def _poses() -> list:
    return [kin.pose_from_xyz_rpy(np.array(p[:3]) * 1e-3, rpy_deg=p[3:])
            for p in POSES_MM_DEG]


def test_pose_waypoints_from_a_csv_in_straight_lines(tmp_path):
    f = tmp_path / "poses.csv"
    f.write_text("x,y,z,roll,pitch,yaw\n# mm and degrees\n"
                 + "\n".join(",".join(f"{v:g}" for v in p) for p in POSES_MM_DEG) + "\n")
    rep = report("--pose-waypoints", str(f), "--duration", "3", "--hold", "0.1")
    ref = from_dict(rep["reference"])
    assert ref.kind == "cartesian" and ref.label == "waypoints"
    assert ref.durations_s == (1.0, 1.0, 1.0)
    np.testing.assert_allclose(np.array(ref.poses)[1:], _poses(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.poses[0], kin.fkine(pose("qn")), rtol=0, atol=1e-15)
    assert _wrapped(ref.q_start, pose("qn")) < 1e-9


def test_pose_waypoints_from_json_in_joint_space_keep_the_branch(tmp_path):
    f = tmp_path / "poses.json"
    items = [dict(zip(references.POSE_KEYS, p, strict=True)) for p in POSES_MM_DEG]
    items[1] = POSES_MM_DEG[1][:3]  # no orientation: the one before it
    f.write_text(json.dumps({"poses": items}))
    rep = report("--pose-waypoints", str(f), "--interp", "joint", "--blend", "0.3",
                 "--hold", "0.1")
    ref = from_dict(rep["reference"])
    assert ref.kind == "multi" and ref.blend_s == 0.3
    via = np.array(ref.waypoints)
    np.testing.assert_allclose(kin.fkine(via), _poses(), rtol=0, atol=1e-12)
    branch = kin.branch_of(pose("qn"))
    assert [kin.branch_of(q) for q in via] == [branch] * 3
    steps = np.diff(np.vstack([pose("qn"), via]), axis=0)
    assert np.abs(steps).max() < math.pi  # each joint on the turn nearest the one before


def test_pose_waypoints_files_must_be_regular_and_bounded(tmp_path):
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    big = tmp_path / "big.csv"
    with open(big, "wb") as fh:
        fh.truncate(references.MAX_WAYPOINTS_FILE_BYTES + 1)
    bad = tmp_path / "bad.csv"
    bad.write_text("450,150,100\n450,150\n")
    wp_big = tmp_path / "wp.csv"
    wp_big.write_bytes(b"0,0,0,0,0,0\n" * (references.MAX_WAYPOINTS_FILE_BYTES // 12 + 1))
    for argv, match in (
            (["--pose-waypoints", str(fifo)], "is a FIFO, not a regular file"),
            (["--pose-waypoints", str(tmp_path)], "is a directory, not a regular file"),
            (["--pose-waypoints", str(big)], "at most 4,194,304 are read"),
            (["--pose-waypoints", str(bad)], f"{bad}, line 2: expected 3 or 6 finite numbers"),
            (["--waypoints", str(wp_big)], "at most 4,194,304 are read"),
            (["--waypoints", str(fifo)], "is a FIFO, not a regular file")):
        p = cli("simulate", *argv, *SHORT)
        assert p.returncode == 2 and match in p.stderr, (argv, p.stderr)
        assert "Traceback" not in p.stderr
