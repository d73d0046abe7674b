"""Regression tests for the defects of issue 12 (the package attacked as a hostile user would).

Each test reproduces one defect as the attack found it at commit 76487a5 and fails there.
Signals during video encoding and ``-`` output folders (items 5, 6) are tested with the
renderer (tests/test_render.py).
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import kill_session, session_pids, wait_gone
from conftest import run_cli as cli

from pumactl import sweep
from pumactl.scenarios import Disturbance, Scenario
from pumactl.simulate import SimulationDiverged, simulate
from pumactl.sweep import COLUMNS, RunSpec, grid, read_results, run_sweep

TINY = {"duration_s": 0.05, "hold_s": 0.0}


@pytest.fixture(scope="module")
def table(tmp_path_factory) -> tuple[list[RunSpec], Path, bytes]:
    """A finished 4-run serial sweep: its specs, its CSV and the CSV's bytes."""
    specs = grid(["pd", "pid"], payload_kg=[0.0, 6.0], **TINY)
    path = tmp_path_factory.mktemp("table") / "sweep.csv"
    run_sweep(specs, path, backend="serial", progress=False)
    return specs, path, path.read_bytes()


def lines_of(data: bytes) -> list[bytes]:
    return data.split(b"\n")[:-1]


def fresh_copy(table, tmp_path: Path, data: bytes | None = None) -> Path:
    path = tmp_path / "sweep.csv"
    path.write_bytes(table[2] if data is None else data)
    return path


def strip_wall(rows):
    return sorted(({k: v for k, v in r.items() if k != "wall_s"} for r in rows),
                  key=lambda r: r["key"])


# --------------------------------------------------------------------------------------------
# 1. path traversal from sweep.csv


def test_a_controller_column_with_a_path_writes_nothing_outside_out(table, tmp_path, capsys):
    specs, _, data = table
    out = tmp_path / "out"
    out.mkdir()
    header, first, *rest = lines_of(data)
    rec = next(csv.reader([first.decode()]))
    rec[0] = "x/../../victim/photo"
    rec[COLUMNS.index("key")] = "0123456789abcdef"
    evil = ",".join(rec).encode()
    (out / "sweep.csv").write_bytes(b"\n".join([header, first, *rest, evil]) + b"\n")
    code, _, err = cli(capsys, "sweep", "--controllers", "pd", "--payload-kg", "0",
                       "--disturbance-scale", "0", "--duration", "0.05", "--hold", "0",
                       "--backend", "serial", "--out", str(out), "--json")
    assert code == 0, err
    assert not (tmp_path / "victim").exists()
    outside = [p for p in tmp_path.rglob("*") if out not in p.parents and p != out]
    assert outside == []
    assert all(r["controller"] in ("pd", "pid") for r in read_results(out / "sweep.csv"))


def test_heatmap_path_is_built_from_registry_names_only(tmp_path):
    with pytest.raises(ValueError, match="controller"):
        sweep.heatmap_path(tmp_path, "../x")
    with pytest.raises(ValueError, match="metric"):
        sweep.heatmap_path(tmp_path, "pd", metric="rms/../../x")
    assert sweep.heatmap_path(tmp_path, "pd").parent == tmp_path


# --------------------------------------------------------------------------------------------
# 2. resume on a corrupted table


def corrupt_and_resume(table, tmp_path, data: bytes) -> tuple[list[dict], Path]:
    specs = table[0]
    path = fresh_copy(table, tmp_path, data)
    with pytest.warns(RuntimeWarning):
        rows = run_sweep(specs, path, backend="serial", progress=False)
    return rows, path


def assert_table_is_whole(table, path: Path) -> None:
    specs, ref_path, _ = table
    raw_keys = [r["key"] for r in csv.DictReader(open(path, newline="", encoding="utf-8"))]
    assert len(raw_keys) == len(set(raw_keys)) == len(specs)
    assert strip_wall(read_results(path)) == strip_wall(read_results(ref_path))


@pytest.mark.parametrize("tail", ["short", "long"])
def test_a_stray_quote_is_quarantined_and_the_run_redone(table, tmp_path, tail):
    header, *rows = lines_of(table[2])
    rows[1] = rows[1][:30] + b'"' + rows[1][30:]
    if tail == "long":  # the old reader swallowed everything after the quote
        rows += [b"x" * 200_000]
    data = b"\n".join([header, *rows]) + b"\n"
    _, path = corrupt_and_resume(table, tmp_path, data)
    assert_table_is_whole(table, path)
    rejected = path.with_name("sweep.csv.rejected").read_bytes()
    assert b'"' in rejected
    size = path.stat().st_size
    run_sweep(table[0], path, backend="serial", progress=False)  # converges: nothing added
    assert path.stat().st_size == size


def test_non_utf8_bytes_spoil_only_their_line(table, tmp_path):
    header, *rows = lines_of(table[2])
    rows[2] = rows[2][:10] + b"\xff\xfe" + rows[2][10:]
    _, path = corrupt_and_resume(table, tmp_path, b"\n".join([header, *rows]) + b"\n")
    assert_table_is_whole(table, path)


def test_crlf_line_ends_are_read_as_the_same_table(table, tmp_path):
    path = fresh_copy(table, tmp_path, table[2].replace(b"\n", b"\r\n"))
    assert strip_wall(read_results(path)) == strip_wall(read_results(table[1]))
    rows = run_sweep(table[0], path, backend="serial", progress=False)
    assert len(rows) == len(table[0])


@pytest.mark.parametrize("how", ["empty", "cut"])
def test_an_ok_row_with_empty_or_cut_metrics_is_not_accepted(table, tmp_path, how):
    header, *rows = lines_of(table[2])
    rec = next(csv.reader([rows[0].decode()]))
    if how == "empty":
        rec[COLUMNS.index("rms_error_rad")] = ""
        rows[0] = ",".join(rec).encode()
    else:  # the line cut after a comma, newline kept
        rows[0] = rows[0][: rows[0].rindex(b",", 0, len(rows[0]) // 2) + 1]
    path = fresh_copy(table, tmp_path, b"\n".join([header, *rows]) + b"\n")
    with pytest.warns(RuntimeWarning, match="line 2"):
        assert len(read_results(path)) == len(table[0]) - 1
    _, path = corrupt_and_resume(table, tmp_path, path.read_bytes())
    assert_table_is_whole(table, path)


def test_a_foreign_table_is_refused_naming_the_line_and_what_to_do(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "sweep.csv").write_bytes(b"\xff\xfe garbage\n1,2,3\n")
    code, _, err = cli(capsys, "sweep", "--controllers", "pd", "--payload-kg", "0",
                       "--disturbance-scale", "0", "--duration", "0.05", "--hold", "0",
                       "--backend", "serial", "--out", str(out), "--json")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "sweep.csv:1:" in err and "choose another --out" in err
    assert (out / "sweep.csv").read_bytes() == b"\xff\xfe garbage\n1,2,3\n"


# --------------------------------------------------------------------------------------------
# 3. pool processes after the sweep is killed (see also tests/test_faults.py)


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_pool_workers_exit_when_the_sweep_is_killed(tmp_path, sig):
    argv = [sys.executable, "-m", "pumactl", "sweep", "--controllers", "pd,pid,flc",
            "--payload-kg", "0,2,4,6", "--disturbance-scale", "0,0.1", "--duration", "1",
            "--hold", "0", "--backend", "process", "--workers", "2", "--out",
            str(tmp_path / "out"), "--json"]
    # stderr to a file: a pipe would stay open as long as any leaked worker lives
    err_file = open(tmp_path / "stderr.txt", "wb")  # noqa: SIM115
    proc = subprocess.Popen(argv, cwd=tmp_path, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=err_file)
    try:
        csv_path = tmp_path / "out" / "sweep.csv"
        end = time.monotonic() + 60
        while time.monotonic() < end and not (
                csv_path.exists() and csv_path.read_bytes().count(b"\n") >= 2):
            time.sleep(0.1)  # the pool is up and a row is written
        assert len(session_pids(proc.pid)) >= 3  # sweep, forkserver/tracker, workers
        os.kill(proc.pid, sig)
        code = proc.wait(timeout=30)
        err = (tmp_path / "stderr.txt").read_text()
        left = wait_gone(proc.pid, 5.0)
        assert left == [], f"still alive 5 s after {sig.name}: {left}"
        if sig == signal.SIGTERM:
            assert code == 143 and err.strip().splitlines()[-1] == "pumactl sweep: terminated"
    finally:
        kill_session(proc.pid)
        proc.wait(timeout=10)
        err_file.close()


def test_worker_watch_sees_a_zombie_parent_as_dead():
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    end = time.monotonic() + 10
    while time.monotonic() < end:  # exited but not reaped: a zombie
        with open(f"/proc/{child.pid}/stat", "rb") as fh:
            if b") Z" in fh.read():
                break
        time.sleep(0.05)
    assert not sweep.backends._pid_alive(child.pid)
    child.wait()
    assert not sweep.backends._pid_alive(child.pid)
    assert sweep.backends._pid_alive(os.getpid())


# --------------------------------------------------------------------------------------------
# 4. run length and memory


@pytest.mark.parametrize("argv", [["--duration", "1e5"], ["--dt", "1e-9"],
                                  ["--duration", "1e9"]])
def test_a_run_too_big_for_memory_is_refused_before_it_starts(capsys, argv):
    code, _, err = cli(capsys, "simulate", "--hold", "0", *argv)
    assert code == 2 and len(err.strip().splitlines()) == 1
    # the memory estimate (GB) or, beyond 10**9 steps, RunConfig's step cap
    assert ("GB" in err or "steps" in err) and "--duration" in err
    if argv == ["--duration", "1e5"]:  # 10**8 steps: under the cap, over the memory
        assert "GB" in err


def test_a_sweep_whose_runs_do_not_fit_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr("pumactl.sim.guards.available_memory_bytes", lambda: 100_000_000)
    specs = [RunSpec("pd", duration_s=600.0, hold_s=600.0)]
    with pytest.raises(ValueError, match="longest run"):
        run_sweep(specs, tmp_path / "s.csv", backend="serial", progress=False)
    assert not (tmp_path / "s.csv").exists()


def test_a_huge_random_sample_is_refused_at_once_with_a_hint(capsys, tmp_path):
    code, _, err = cli(capsys, "sweep", "--random", "20000000", "--out", str(tmp_path))
    assert code == 2 and "grow N in steps" in err
    assert list(tmp_path.iterdir()) == []


def test_save_csv_writes_in_chunks_the_same_text(tmp_path, monkeypatch):
    r = simulate("pd", duration_s=0.05, hold_s=0.01)
    monkeypatch.setattr("pumactl.sim.result.CSV_CHUNK_ROWS", 7)
    r.save_csv(tmp_path / "a.csv")
    rows = list(csv.reader(open(tmp_path / "a.csv", newline="")))
    assert len(rows) == len(r.time_s) + 1
    assert [float(x) for x in rows[-1][1:7]] == r.q[-1].tolist()
    assert [float(x) for x in rows[8][:1]] == [r.time_s[7]]


# --------------------------------------------------------------------------------------------
# 7. file modes


def test_output_files_respect_the_umask_and_keep_a_replaced_files_mode(tmp_path):
    from pumactl.io import atomic_write_bytes

    old = os.umask(0o022)
    try:
        p = atomic_write_bytes(tmp_path / "a.json", b"{}")
        assert stat.S_IMODE(p.stat().st_mode) == 0o644
        os.chmod(p, 0o640)
        atomic_write_bytes(p, b"[]")  # --overwrite
        assert stat.S_IMODE(p.stat().st_mode) == 0o640
        os.umask(0o077)
        assert stat.S_IMODE(atomic_write_bytes(tmp_path / "b", b"").stat().st_mode) == 0o600
    finally:
        os.umask(old)


# --------------------------------------------------------------------------------------------
# 8. heat maps are not overwritten without --overwrite


def test_sweep_does_not_overwrite_heat_maps_without_overwrite(tmp_path, capsys):
    argv = ["sweep", "--controllers", "pd", "--payload-kg", "0,6", "--disturbance-scale",
            "0,0.1", "--duration", "0.05", "--hold", "0", "--backend", "serial", "--out",
            str(tmp_path), "--json"]
    code, out, err = cli(capsys, *argv)
    assert code == 0, err
    (png,) = json.loads(out)["heatmaps"]
    Path(png).write_bytes(b"mine")
    code, _, err = cli(capsys, *argv)
    assert code == 2 and "--overwrite" in err and Path(png).read_bytes() == b"mine"
    assert cli(capsys, *argv, "--overwrite")[0] == 0
    assert Path(png).read_bytes()[:4] == b"\x89PNG"


# --------------------------------------------------------------------------------------------
# 9. divergence: MuJoCo's warnings through Python


def test_divergence_prints_one_line_and_writes_no_mujoco_log(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pumactl", "simulate", "--duration", "0.5",
                           "--hold", "0", "--kv", "1e6"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 1
    assert proc.stdout == "" and len(proc.stderr.strip().splitlines()) == 1
    assert "WARNING" not in proc.stderr and list(tmp_path.iterdir()) == []


def test_a_mujoco_warning_names_the_joint_mujoco_named():
    with pytest.raises(SimulationDiverged) as info:
        simulate("pd", duration_s=0.5, hold_s=0.0, gains={"kp": 1e300})
    msg = str(info.value)
    assert "CTRL at actuator 0 (joint j1)" in msg
    assert "largest velocity on joint j2" not in msg


def test_the_previous_mujoco_warning_handler_is_restored():
    import mujoco

    seen = []
    mujoco.set_mju_user_warning(seen.append)
    try:
        with pytest.raises(SimulationDiverged):
            simulate("pd", duration_s=0.2, hold_s=0.0, gains={"kp": 1e300})
        assert seen == []  # routed into the run's error, not to the outer handler
        assert mujoco.get_mju_user_warning() is not None
    finally:
        mujoco.set_mju_user_warning(None)


# --------------------------------------------------------------------------------------------
# 10. Ray


def test_address_without_the_ray_backend_is_a_usage_error(tmp_path, capsys):
    code, _, err = cli(capsys, "sweep", "--backend", "process", "--address", "auto",
                       "--out", str(tmp_path))
    assert code == 2 and "--address" in err
    with pytest.raises(ValueError, match="address"):
        run_sweep([RunSpec("pd", **TINY)], tmp_path / "x.csv", backend="serial",
                  address="auto")


def test_an_unreachable_ray_address_fails_fast_in_one_line(tmp_path, capsys, monkeypatch):
    pytest.importorskip("ray")
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")
    t0 = time.monotonic()
    code, _, err = cli(capsys, "sweep", "--backend", "ray", "--controllers", "pd",
                       "--payload-kg", "0", "--disturbance-scale", "0", "--duration", "0.05",
                       "--hold", "0", "--out", str(tmp_path))
    assert time.monotonic() - t0 < 60
    assert code == 1 and len(err.strip().splitlines()) == 1 and "RAY_ADDRESS" in err
    assert not (tmp_path / "sweep.csv").exists()


def test_ray_client_address_without_grpc_says_what_to_install(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "grpc" else real(name, *a))
    with pytest.raises(ImportError, match=r"ray\[client\]"):
        run_sweep([RunSpec("pd", **TINY)], tmp_path / "x.csv", backend="ray",
                  address="ray://127.0.0.1:1")


def test_the_ray_extra_includes_the_client():
    text = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    assert 'ray = ["ray[client]' in text


# --------------------------------------------------------------------------------------------
# 11. smaller items


def test_sweep_out_that_is_a_file_is_exit_2(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("x")
    code, _, err = cli(capsys, "sweep", "--out", str(f))
    assert code == 2 and "directory" in err and f.read_text() == "x"


def test_perf_out_directory_is_refused_before_the_benchmark(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("pumactl.perf.run_perf", lambda **kw: pytest.fail("ran the benchmark"))
    code, _, err = cli(capsys, "perf", "--quick", "--out", str(tmp_path), "--overwrite")
    assert code == 2 and "directory" in err


def test_video_fps_below_one_frame_per_second_is_refused(tmp_path, capsys):
    code, _, err = cli(capsys, "video", "--fps", "1e-6", "--out", str(tmp_path / "v.mp4"))
    assert code == 2 and "--fps" in err


def test_control_every_longer_than_the_run_is_refused(capsys):
    code, _, err = cli(capsys, "simulate", "--duration", "0.05", "--hold", "0",
                       "--control-every", "1000")
    assert code == 2 and "--control-every" in err
    with pytest.raises(ValueError, match="control_every"):
        simulate("pd", duration_s=0.05, hold_s=0.0, control_every=51)


def test_resume_warnings_are_one_line(tmp_path, table, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "sweep.csv").write_bytes(table[2][:-20])  # cut last line
    code, _, err = cli(capsys, "sweep", "--controllers", "pd", "--payload-kg", "0",
                       "--disturbance-scale", "0", "--duration", "0.05", "--hold", "0",
                       "--backend", "serial", "--out", str(out), "--json")
    assert code == 0
    warn = [ln for ln in err.splitlines() if "incomplete last line" in ln]
    assert len(warn) == 1 and warn[0].startswith("pumactl: warning: ")
    assert not any(ln.startswith("  ") for ln in err.splitlines())


class WrongShape(Disturbance):
    def torques(self, time_s):
        return np.zeros((3, 2))


@pytest.mark.parametrize("kwargs, name", [
    ({"gains": [1, 2]}, "gains"),
    ({"duration_s": "5"}, "duration_s"),
    ({"hold_s": True}, "hold_s"),
    ({"scenario": Scenario("s", "d", disturbance=WrongShape())}, "disturbance"),
])
def test_api_misuse_is_a_value_error_naming_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        simulate("pd", **{"duration_s": 0.05, "hold_s": 0.0, **kwargs})


@pytest.mark.parametrize("kwargs, name", [
    ({"disturbance": "abc"}, "disturbance"), ({"payload": 3.0}, "payload"),
    ({"name": 1}, "name"), ({"plant_friction": "yes"}, "plant_friction"),
])
def test_a_scenario_of_wrong_types_is_a_value_error(kwargs, name):
    with pytest.raises(ValueError, match=name):
        Scenario(**{"name": "s", "description": "d", **kwargs})


def test_rows_with_nonfinite_numbers_are_never_read_back(table, tmp_path):
    header, first, *rest = lines_of(table[2])
    rec = next(csv.reader([first.decode()]))
    rec[COLUMNS.index("payload_kg")] = "nan"
    path = fresh_copy(table, tmp_path, b"\n".join([header, ",".join(rec).encode(), *rest])
                      + b"\n")
    with pytest.warns(RuntimeWarning, match="payload_kg"):
        rows = read_results(path)
    assert all(math.isfinite(r["payload_kg"]) for r in rows) and len(rows) == 3


def test_reading_a_table_never_imports_a_law_named_in_it(table, tmp_path, monkeypatch):
    """A ``package.module:Class`` controller in the data is checked, not imported."""
    from pumactl.sweep.spec import spec_key

    (tmp_path / "evilmod.py").write_text(
        "import pathlib\npathlib.Path(__file__).with_name('IMPORTED').write_text('x')\n"
        "class Law:\n    pass\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    header, first, *rest = lines_of(table[2])
    rec = next(csv.reader([first.decode()]))
    values = {f: v for f, v in zip(sweep.SPEC_FIELDS, rec, strict=False)}
    spec = RunSpec(**{f: sweep.store._parse(f, v) for f, v in values.items()})
    rec[0] = "evilmod:Law"
    rec[COLUMNS.index("key")] = spec_key({**spec.to_dict(), "controller": "evilmod:Law"})
    path = fresh_copy(table, tmp_path, b"\n".join([header, first, *rest,
                                                   ",".join(rec).encode()]) + b"\n")
    rows = read_results(path)
    assert [r["controller"] for r in rows].count("evilmod:Law") == 1  # kept: a valid row
    run_sweep(table[0], path, backend="serial", progress=False)  # resumed around it
    assert len(read_results(path)) == len(table[0]) + 1
    assert not (tmp_path / "IMPORTED").exists()
    assert "evilmod" not in sys.modules


def test_the_verdict_calls_equal_errors_a_tie_not_1x_the_better_ctc():
    from pumactl.reproduce import CONTROLLERS, verdict

    def row(c, s, rms):
        return {"controller": c, "scenario": s, "overall": {"rms_error_rad": rms},
                "metrics": {"rms_error_rad": [rms] * 6}}

    scenarios = ("nominal", "disturbance", "payload", "disturbance+payload")
    tied = [row(c, s, 1e-6 * (1 + 1e-4 * i)) for i, c in enumerate(CONTROLLERS)
            for s in scenarios]
    text = verdict(tied)
    assert "1× the better CTC" not in text and "(a tie)" in text
    assert "cannot be judged" in text
    apart = [row(c, s, {"pd": 1.0, "pid": 0.5, "flc": 2.0}[c]) for c in CONTROLLERS
             for s in scenarios]
    assert "4× the better CTC" in verdict(apart) and "does not hold" in verdict(apart)


def test_video_creates_the_folders_of_its_out_before_the_run(tmp_path, capsys, monkeypatch):
    def stop(*args, **kwargs):
        raise ValueError("stopped before the run")

    monkeypatch.setattr("pumactl.sim.serial.simulate", stop)
    out = tmp_path / "nodir" / "x" / "v.mp4"
    code, _, err = cli(capsys, "video", "--out", str(out), "--duration", "0.05", "--hold", "0")
    assert code == 2 and "stopped before the run" in err
    assert out.parent.is_dir() and not out.exists()
