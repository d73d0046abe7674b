"""The ``pumactl`` command: JSON output, files, exit codes and one-line errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest
from conftest import run_cli as run

from pumactl.metrics import METRIC_KEYS

SHORT = ["--duration", "0.5", "--hold", "0.1"]


def test_simulate_json_prints_exactly_one_object_with_the_documented_keys(capsys):
    code, out, err = run(capsys, "simulate", "--controller", "pid", "--scenario",
                         "disturbance", "--json", *SHORT)
    assert code == 0
    report = json.loads(out)  # the whole of stdout is one JSON object
    for key in ("controller", "scenario", "duration_s", "hold_s", "dt_s", "params", "joints",
                "metrics", "overall"):
        assert key in report
    assert report["controller"] == "pid" and report["scenario"] == "disturbance"
    assert report["duration_s"] == 0.5 and report["hold_s"] == 0.1 and report["dt_s"] == 0.001
    assert report["joints"] == ["j1", "j2", "j3", "j4", "j5", "j6"]
    assert set(report["params"]) >= {"kp", "kv", "ki"} and report["hardware"]["name"] == "ideal"
    for key in METRIC_KEYS:
        assert len(report["metrics"][key]) == 6
        assert isinstance(report["overall"][key], float)
    assert report["overall"]["max_abs_error_rad"] > 0


def test_python_dash_m_pumactl_runs_the_command():
    proc = subprocess.run(
        [sys.executable, "-m", "pumactl", "simulate", "--json", *SHORT],
        capture_output=True, text=True, check=False, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["controller"] == "pd"


def test_simulate_prints_a_metrics_table_without_json(capsys):
    code, out, _ = run(capsys, "simulate", *SHORT)
    assert code == 0
    assert "RMS error [deg]" in out and "overall" in out


def test_simulate_gains_reach_the_controller(capsys):
    code, out, _ = run(capsys, "simulate", "--json", "--kp", "50", "--kv",
                       "1,2,3,4,5,6", *SHORT)
    assert code == 0
    params = json.loads(out)["params"]
    assert params["kp"] == [50.0] * 6 and params["kv"] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]


def test_simulate_writes_log_files_and_refuses_to_overwrite(tmp_path, capsys):
    out_dir = tmp_path / "run"
    code, _, _ = run(capsys, "simulate", "--out", str(out_dir), *SHORT)
    assert code == 0
    for name in ("run.npz", "run.csv", "index.html", "replay/replay-data.js"):
        assert (out_dir / name).stat().st_size > 0
    page = (out_dir / "index.html").read_text()  # the run's page with its 3D replay
    assert 'src="replay/three.min.js"' in page and 'src="tracking.png"' in page
    before = (out_dir / "run.csv").read_bytes()
    code, _, err = run(capsys, "simulate", "--out", str(out_dir), "--scenario", "payload",
                       *SHORT)
    assert code == 2 and "--overwrite" in err and len(err.strip().splitlines()) == 1
    assert (out_dir / "run.csv").read_bytes() == before
    code, _, _ = run(capsys, "simulate", "--out", str(out_dir), "--overwrite", *SHORT)
    assert code == 0


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--controller", "lqr"],
        ["simulate", "--scenario", "windy"],
        ["simulate", "--duration", "0"],
        ["simulate", "--duration", "nan"],
        ["simulate", "--hold", "-1"],
        ["simulate", "--dt", "-0.001"],
        ["simulate", "--dt", "0.0007"],
        ["simulate", "--control-every", "0"],
        ["simulate", "--kp", "1,2"],
        ["simulate", "--kp", "fast"],
        ["simulate", "--kv", "-3"],
        ["simulate", "--ki", "5"],
        ["simulate", "--video"],
        ["simulate", "--no-such-option"],
        ["no-such-command"],
        [],
    ],
)
def test_usage_errors_exit_2_with_one_line(capsys, argv):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert out == ""
    if argv:
        assert len(err.strip().splitlines()) == 1, err
        assert "Traceback" not in err


def test_a_really_diverging_run_exits_1_and_ends_stderr_with_the_divergence(tmp_path):
    # No mock: a gain of 1e9 s⁻² at 1 ms is far outside the stable range, so the run blows
    # up within a few steps. Only the exit status and stderr's last line are pinned (MuJoCo's
    # own warnings may come before it); the run happens in tmp_path because MuJoCo may
    # write MUJOCO_LOG.TXT into the working directory.
    proc = subprocess.run(
        [sys.executable, "-m", "pumactl", "simulate", "--controller", "pd", "--scenario",
         "nominal", "--kp", "1e9", "--duration", "0.5", "--hold", "0"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("pumactl simulate: failed: ") and "diverged" in last, proc.stderr
    assert re.search(r"t = \d+\.\d+ s", last) and re.search(r"\bj[1-6]\b", last), last
    assert "Traceback" not in proc.stderr
    assert proc.stdout.strip() == ""


@pytest.mark.parametrize("command", ["simulate", "reproduce"])
def test_an_interrupted_run_exits_130_with_one_line(capsys, monkeypatch, tmp_path, command):
    from pumactl import reproduce as rp
    from pumactl.sim import serial as sim

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sim, "simulate", interrupted)
    monkeypatch.setattr(rp, "reproduce", interrupted)
    argv = [command, *SHORT] if command == "simulate" else \
        [command, "--out", str(tmp_path / "p"), "--duration", "0.3", "--hold", "0.1"]
    code, _, err = run(capsys, *argv)
    assert code == 130
    assert err.strip().splitlines() == [f"pumactl {command}: interrupted"]


def test_bench_writes_three_result_files_with_one_row_per_pair(tmp_path, capsys):
    out_dir = tmp_path / "bench"
    code, out, _ = run(capsys, "bench", "--controllers", "pd,flc", "--scenarios",
                       "nominal,payload,friction", "--out", str(out_dir), "--json", *SHORT)
    assert code == 0
    report = json.loads(out)
    pairs = {(r["controller"], r["scenario"]) for r in report["rows"]}
    assert pairs == {(c, s) for c in ("pd", "flc") for s in ("nominal", "payload", "friction")}
    lines = (out_dir / "results.csv").read_text().strip().splitlines()
    assert len(lines) == 1 + 6 and lines[0].startswith("controller,scenario")
    assert len(json.loads((out_dir / "results.json").read_text())) == 6
    md = (out_dir / "results.md").read_text().strip().splitlines()
    assert len(md) == 2 + 6
    assert (out_dir / "rms_error_bars.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, _, err = run(capsys, "bench", "--out", str(out_dir), *SHORT)
    assert code == 2 and "--overwrite" in err


def test_video_command_writes_a_decodable_mp4(tmp_path, capsys):
    import imageio_ffmpeg
    import numpy as np

    path = tmp_path / "run.mp4"
    code, _, err = run(capsys, "video", "--controller", "flc", "--scenario", "payload",
                       "--duration", "0.3", "--hold", "0.1", "--width", "160", "--height",
                       "120", "--out", str(path), "--no-shadows")
    assert code == 0, err
    frames = imageio_ffmpeg.read_frames(str(path))
    meta = next(frames)
    assert tuple(meta["size"]) == (160, 120)
    pixels = [np.frombuffer(f, np.uint8) for f in frames]
    assert len(pixels) == 13  # floor(0.4 s * 30 fps) + 1
    assert pixels[-1].std() > 10


def test_video_names_its_file_after_what_it_shows_and_says_what_it_does(tmp_path, capsys,
                                                                       monkeypatch):
    monkeypatch.chdir(tmp_path)
    short = ("--duration", "0.2", "--hold", "0.1", "--width", "96", "--height", "72",
             "--no-shadows")
    code, out, err = run(capsys, "video", "--compare", "--scenario", "payload", *short)
    assert code == 0, err
    assert (tmp_path / "out" / "compare_payload.mp4").stat().st_size > 0
    assert out.strip() == f"wrote video: {tmp_path / 'out' / 'compare_payload.mp4'}"
    lines = err.strip().splitlines()  # progress, on stderr, before each slow stage
    assert lines[0] == "pumactl video: simulating PD-CTC, PID-CTC, FLC in payload"
    assert lines[1].startswith("pumactl video: rendering 10 frames of 3 panels (96 × 72 px")
    code, _, _ = run(capsys, "video", "--controller", "flc", *short)
    assert code == 0 and (tmp_path / "out" / "flc_disturbance+payload.mp4").is_file()
    # a second video of another kind does not collide with the first
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "compare_payload.mp4", "flc_disturbance+payload.mp4"]


def test_surface_command_writes_its_figures(tmp_path, capsys):
    code, out, _ = run(capsys, "surface", "--rules", "diagonal", "--out", str(tmp_path))
    assert code == 0
    for name in ("flc_surface.png", "membership_functions.png", "table1_rules.png",
                 "flc_surface_slices.png"):
        assert (tmp_path / name).is_file()


@pytest.mark.parametrize(
    "argv",
    [
        ["bench", "--controllers", "pd,lqr"],
        ["bench", "--scenarios", ""],
        ["bench", "--duration", "-2"],
        ["reproduce", "--duration", "0"],
        ["reproduce", "--hold", "-1"],
        ["video", "--width", "161"],
        ["video", "--height", "0"],
        ["video", "--fps", "0"],
        ["video", "--out", "clip.gif"],
        ["video", "--scenario", "windy"],
        ["surface", "--rules", "random"],
    ],
)
def test_usage_errors_of_every_command_exit_2_with_one_line(capsys, argv):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def test_video_refuses_to_overwrite(tmp_path, capsys):
    path = tmp_path / "clip.mp4"
    path.write_bytes(b"keep")
    code, _, err = run(capsys, "video", "--out", str(path), *SHORT)
    assert code == 2 and "already exists" in err
    assert path.read_bytes() == b"keep"


def test_sweep_command_writes_rows_and_heatmaps_and_resumes(tmp_path, capsys):
    argv = ["sweep", "--controllers", "pd,pid", "--payload-kg", "0,6", "--disturbance-scale",
            "0,0.3", "--duration", "0.3", "--hold", "0.1", "--backend", "serial",
            "--out", str(tmp_path), "--json"]
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    report = json.loads(out)
    assert report["rows"] == 8 and len(report["heatmaps"]) == 2
    lines = (tmp_path / "sweep.csv").read_text().splitlines()
    assert len(lines) == 9
    # the same sweep again is a resume: nothing redone or duplicated, its own maps redrawn
    # without --overwrite (issue 21 item 5); another sweep's maps are not (test_hardening)
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    assert (tmp_path / "sweep.csv").read_text().splitlines() == lines
    assert json.loads(out)["heatmaps"] == report["heatmaps"]
    code, _, err = run(capsys, *argv[:-3], "--hold", "0", "--out", str(tmp_path), "--json")
    assert code == 2 and "--overwrite" in err  # other settings: its maps would be replaced


@pytest.mark.parametrize(
    "argv",
    [
        ["sweep", "--payload-kg", "20"],
        ["sweep", "--payload-kg", "heavy"],
        ["sweep", "--x", "payload_kg", "--y", "payload_kg"],
        ["sweep", "--metric", "happiness"],
        ["sweep", "--backend", "slurm"],
        ["sweep", "--workers", "0"],
        ["sweep", "--random", "0"],
        ["sweep", "--dt", "0.002"],
    ],
)
def test_sweep_usage_errors_exit_2_with_one_line(tmp_path, capsys, argv):
    code, out, err = run(capsys, *argv, "--out", str(tmp_path))
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def test_perf_refuses_to_overwrite_its_json_report(tmp_path, capsys):
    path = tmp_path / "perf.json"
    path.write_text("{}")
    code, out, err = run(capsys, "perf", "--quick", "--out", str(path))
    assert code == 2 and out == "" and "already exists" in err
    assert path.read_text() == "{}"
