"""The CLI's tool-space options: --to, --path, --waypoints, --tool, --branch, named poses."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import run_cli

from pumactl import kinematics as kin
from pumactl.model import pose
from pumactl.references import from_dict


def test_path_circle_reports_the_reference_and_the_tool_errors(capsys):
    code, out, err = run_cli(capsys, "simulate", "--path", "circle:r=80,z=150,laps=1",
                             "--duration", "2", "--hold", "0.2", "--json")
    assert code == 0, err
    rep = json.loads(out)
    ref = from_dict(rep["reference"])
    assert ref.kind == "circle" and ref.radius_m == pytest.approx(0.08)
    assert ref.centre_m == pytest.approx((0.5, 0.15, 0.15)) and ref.duration_s == 2.0
    assert rep["q0_rad"] == pytest.approx(ref.q_start.tolist(), abs=0)
    assert 0.0 < rep["tool"]["max_position_error_mm"] < 5.0


def test_to_moves_the_tool_point_in_a_straight_line_from_qn(capsys):
    code, out, err = run_cli(capsys, "simulate", "--to", "450,250,150,180,0,30", "--tool",
                             "0,0,100", "--duration", "1.5", "--hold", "0.2", "--json")
    assert code == 0, err
    rep = json.loads(out)
    ref = from_dict(rep["reference"])
    start, end = np.array(ref.poses)
    assert np.allclose(start, kin.fkine(pose("qn"), (0, 0, 0.1)), atol=1e-12)
    assert np.allclose(end, kin.pose_from_xyz_rpy((0.45, 0.25, 0.15),
                                                  rpy_deg=(180, 0, 30)), atol=1e-12)
    assert rep["tool"]["tool_m"] == pytest.approx([0, 0, 0.1])
    assert np.allclose(kin.fkine(ref.q_end, (0, 0, 0.1)), end, atol=1e-9)


def test_waypoints_from_a_csv_in_degrees(capsys, tmp_path):
    f = tmp_path / "wp.csv"
    f.write_text("j1,j2,j3,j4,j5,j6\n0,-90,90,0,0,0\n# a comment\n30,-45,180,0,45,0\n")
    code, out, err = run_cli(capsys, "simulate", "--waypoints", str(f), "--blend", "0.3",
                             "--q0", "qz", "--hold", "0.1", "--json")
    assert code == 0, err
    rep = json.loads(out)
    ref = from_dict(rep["reference"])
    assert ref.kind == "multi" and ref.blend_s == 0.3
    assert np.allclose(ref.waypoints, np.radians([[0, -90, 90, 0, 0, 0], [30, -45, 180, 0, 45,
                                                                           0]]))
    assert rep["duration_s"] == pytest.approx(math.ceil(ref.duration_s / 1e-3) * 1e-3)


def test_named_poses_in_q0_and_qf(capsys):
    code, out, err = run_cli(capsys, "simulate", "--q0", "qn", "--qf", "qr", "--duration",
                             "0.3", "--hold", "0.1", "--json")
    assert code == 0, err
    rep = json.loads(out)
    assert rep["q0_rad"] == pytest.approx(pose("qn").tolist())
    assert rep["qf_rad"] == pytest.approx(pose("qr").tolist())


@pytest.mark.parametrize(("argv", "match"), [
    (["--to", "2500,100,200"], "--to: cartesian reference: the tool's pose at t = "),
    (["--path", "circle", "--q0", "qr"], "--q0 and --path clash"),
    (["--to", "500,100,200", "--qf", "qr"], "--qf and --to clash"),
    (["--path", "circle:q=3"], "unknown key 'q'"),
    (["--path", "spiral"], "path kind must be one of"),
    (["--path", "circle", "--branch", "xyz"], "branch must name the arm"),
    (["--path", "circle", "--duration", "0.5"], "over its limit"),
    (["--path", "circle", "--to", "500,100,200"],
     "give one of --to, --path, --waypoints and --pose-waypoints, not --to and --path"),
    (["--branch", "lun"], "--branch needs --to, --path, --waypoints or --pose-waypoints"),
    (["--to", "1,2"], "expected X,Y,Z"),
    (["--tool", "0,0"], "expected X,Y,Z"),
    (["--payload-at", "grasp", "--scenario", "payload", "--path", "circle"],
     "--payload-at grasp needs a path that grasps (--path pick-and-place), got --path circle"),
    (["--payload-at", "grasp", "--scenario", "payload"],
     "--payload-at grasp needs a path that grasps (--path pick-and-place), got no --path"),
    (["--payload-at", "grasp", "--path", "pick-and-place", "--scenario", "nominal"],
     "--payload-at grasp needs a payload: scenario 'nominal' has none; give --payload-kg"),
    (["--payload-at", "later"], "argument --payload-at: invalid choice: 'later'"),
])
def test_bad_tool_space_options_are_usage_errors(capsys, argv, match):
    code, _, err = run_cli(capsys, "simulate", *argv)
    assert code == 2
    assert match in err and "Traceback" not in err


def test_a_pick_and_place_holds_its_payload_from_the_grasp_to_the_release(capsys):
    """On a path that grasps the payload is held from the grasp on (the default), unless
    --payload-at always; the scenario says which."""
    reps = {}
    for extra in ([], ["--payload-at", "always"]):
        code, out, err = run_cli(capsys, "simulate", "--path", "pick-and-place",
                                 "--scenario", "nominal", "--payload-kg", "2", "--hold", "0.2",
                                 "--json", *extra)
        assert code == 0, err
        reps[tuple(extra)] = json.loads(out)
    held, always = reps[()], reps[("--payload-at", "always")]
    assert held["payload_held"] == {"mass_kg": 2.0, "pos_m": [0.0, 0.0, 0.1],
                                    "from_s": pytest.approx(2.45), "to_s": pytest.approx(5.85)}
    assert "payload_held" not in always
    # carried from the start, the payload drags the arm off at once; held, only from 2.45 s
    assert held["tool"]["rms_position_error_mm"] < always["tool"]["rms_position_error_mm"]


def test_bench_names_the_payload_held_from_the_grasp_in_its_tool_table(capsys, tmp_path):
    code, out, err = run_cli(capsys, "bench", "--path", "pick-and-place", "--scenarios",
                             "payload", "--payload-kg", "2", "--controllers", "pd", "--hold",
                             "0.1", "--out", str(tmp_path / "b"))
    assert code == 0, err
    tool = out.split("Errors at the tool:", 1)[1]
    assert "| payload, 2 kg held 2.45–5.85 s | PD-CTC |" in tool


def test_a_bad_waypoints_file_names_the_line(capsys, tmp_path):
    f = tmp_path / "wp.csv"
    f.write_text("0,0,0,0,0,0\n1,2,3\n")
    code, _, err = run_cli(capsys, "simulate", "--waypoints", str(f))
    assert code == 2 and f"{f}, line 2: expected 6 finite angles in degrees" in err


def test_simulate_out_writes_the_tool_path_figure(capsys, tmp_path):
    code, out, err = run_cli(capsys, "simulate", "--path", "square:side=100", "--duration",
                             "2", "--hold", "0.1", "--out", str(tmp_path), "--json")
    assert code == 0, err
    files = json.loads(out)["files"]
    png = tmp_path / "tool_path.png"
    assert files["tool_figure"] == str(png) and png.stat().st_size > 10_000


def test_the_video_overlay_states_the_error_at_the_tool():
    from pumactl import render

    q_d = np.array(pose("qn"))
    q = q_d.copy()
    q[0] += 0.001  # j1 off by 1 mrad: the tool moves 2·ρ·sin(0.0005) and turns 0.057°
    tool = (0.0, 0.0, 0.1)
    rows = render._overlay_rows(render.Overlay("PD-CTC", "nominal", tool_m=tool), 1.0, q,
                                q_d, True, False)
    text = " ".join(span[0] for row in rows for side in row for span in side)
    pos, ori = kin.tool_errors(q, q_d, tool)
    assert f"tool {float(pos):6.2f} mm {float(ori):5.2f}°" in text
    rho = np.hypot(*kin.fkine(q_d, tool)[:2, 3])
    assert float(pos) == pytest.approx(2e3 * rho * math.sin(0.0005), rel=1e-9)
