"""The options every simulating command shares: pose in degrees, payload, disturbance scale,
gains, --params, --hardware, --decimate, run metadata; negative lists; one error style."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import run_cli

from pumactl.simulate import SimResult, simulate

SHORT = ["--duration", "0.3", "--hold", "0.1"]


def test_poses_are_degrees_and_negative_lists_need_no_equals_sign(capsys):
    code, out, err = run_cli(capsys, "simulate", "--q0", "-10,0,5,0,0,0", "--qf",
                          "45,-60,30,0,20,10", "--json", *SHORT)
    assert code == 0, err
    rep = json.loads(out)
    np.testing.assert_allclose(rep["q0_rad"], np.radians([-10, 0, 5, 0, 0, 0]))
    np.testing.assert_allclose(rep["qf_rad"], np.radians([45, -60, 30, 0, 20, 10]))
    direct = simulate("pd", "nominal", duration_s=0.3, hold_s=0.1,
                      q0=np.radians([-10, 0, 5, 0, 0, 0]), qf=np.radians([45, -60, 30, 0, 20, 10]))
    assert rep["overall"] == direct.metrics()["overall"]


def test_sweep_takes_negative_mass_errors_without_equals(capsys, tmp_path):
    code, out, err = run_cli(capsys, "sweep", "--controllers", "pd", "--payload-kg", "0",
                          "--disturbance-scale", "0", "--mass-error", "-0.2,0.2", "--backend",
                          "serial", "--out", str(tmp_path), "--json", *SHORT)
    assert code == 0, err
    assert json.loads(out)["rows"] == 2


def test_payload_and_disturbance_options_change_the_plant(capsys):
    code, out, _ = run_cli(capsys, "simulate", "--scenario", "nominal", "--payload-kg", "6",
                        "--json", "--duration", "1", "--hold", "0.2")
    loaded = json.loads(out)["overall"]
    ref = simulate("pd", "payload", duration_s=1.0, hold_s=0.2).metrics()["overall"]
    assert code == 0 and loaded == ref  # 6 kg at the paper's position = the payload scenario
    code, out, _ = run_cli(capsys, "simulate", "--scenario", "nominal", "--disturbance-scale",
                        "0.1", "--json", "--duration", "1", "--hold", "0.2")
    ref = simulate("pd", "disturbance", duration_s=1.0, hold_s=0.2).metrics()["overall"]
    assert code == 0 and json.loads(out)["overall"] == ref
    code, out, _ = run_cli(capsys, "simulate", "--scenario", "payload", "--payload-pos",
                        "0,0,0.2", "--json", "--duration", "1", "--hold", "0.2")
    moved = json.loads(out)["overall"]
    assert code == 0 and moved["rms_error_rad"] > ref["rms_error_rad"]


def test_bench_and_video_accept_the_scenario_and_gain_options(capsys, tmp_path):
    code, out, err = run_cli(capsys, "bench", "--controllers", "pd,pid", "--scenarios", "nominal",
                          "--payload-kg", "2", "--kp", "200", "--hardware", "puma",
                          "--out", str(tmp_path), "--json", *SHORT)
    assert code == 0, err
    rows = json.loads(out)["rows"]
    assert all(r["params"]["kp"] == [200.0] * 6 for r in rows)
    assert all(r["hardware"]["name"] == "puma" for r in rows)


@pytest.mark.parametrize("argv, match", [
    (["--payload-kg", "-1"], "--payload-kg must be in [0, 50] kg"),
    (["--payload-kg", "nan"], "--payload-kg must be in [0, 50] kg"),
    (["--payload-pos", "0,0"], "argument --payload-pos: expected 3 finite numbers"),
    (["--scenario", "nominal", "--payload-pos", "0,0,0.1"], "needs a payload"),
    (["--disturbance-scale", "9"], "--disturbance-scale must be in [0, 5]"),
    (["--q0", "1,2,3"], "argument --q0: expected 6 finite comma-separated angles"),
    (["--qf", "1,2,3,4,5,inf"], "argument --qf: expected 6 finite"),
    (["--decimate", "0", "--out", "x"], "--decimate must be an integer >= 1"),
    (["--decimate", "3"], "--decimate needs --out DIR"),
    (["--kp", "1,2"], "argument --kp: expected 1 or 6 comma-separated numbers"),
    (["--control-every", "9999"], "not shorter than the run"),
])
def test_each_bad_option_is_one_line_exit_2_with_one_prefix_style(capsys, argv, match):
    code, out, err = run_cli(capsys, "simulate", *argv, *SHORT)
    assert code == 2 and out == ""
    line = err.strip()
    assert len(line.splitlines()) == 1 and match in line, line
    assert line.startswith("pumactl simulate: error: ")


def test_simulate_out_writes_metadata_and_decimates_the_log(capsys, tmp_path):
    code, _, err = run_cli(capsys, "simulate", "--controller", "pid", "--hardware", "puma",
                        "--out", str(tmp_path), "--decimate", "10", *SHORT)
    assert code == 0, err
    meta = json.loads((tmp_path / "run.json").read_text())
    assert meta["controller"] == "pid" and meta["hardware"]["name"] == "puma"
    assert meta["params"]["ki"] == [200.0] * 6 and meta["decimate"] == 10
    assert meta["provenance"]["versions"]["mujoco"] and meta["provenance"]["python"]
    r = SimResult.load_npz(tmp_path / "run.npz")
    assert len(r.time_s) == 41 and r.time_s[-1] == pytest.approx(0.4)
    np.testing.assert_allclose(np.diff(r.time_s), 0.01)
    lines = (tmp_path / "run.csv").read_text().splitlines()
    assert len(lines) == 42 and lines[0].startswith("time_s,q_rad_j1")


def test_decimate_keeps_the_last_sample_and_validates():
    r = simulate("pd", "nominal", duration_s=0.3, hold_s=0.0)
    d = r.decimate(7)
    assert d.time_s[0] == 0.0 and d.time_s[-1] == r.time_s[-1]
    np.testing.assert_array_equal(d.q[1], r.q[7])
    with pytest.raises(ValueError, match="k must be an integer >= 1"):
        r.decimate(0)


def test_to_dataframe_has_the_csv_columns():
    pytest.importorskip("pandas", reason="pandas is in the test extra")
    r = simulate("pd", "disturbance", duration_s=0.2, hold_s=0.0)
    df = r.to_dataframe()
    assert df.index.name == "time_s" and len(df) == len(r.time_s)
    assert list(df.columns[:2]) == ["q_rad_j1", "q_rad_j2"]
    np.testing.assert_array_equal(df["tau_nm_j5"].to_numpy(), r.tau[:, 4])
    assert math.isclose(df.index[-1], 0.2)


def test_sweep_runs_on_the_hardware_with_the_given_parameters(capsys, tmp_path):
    import csv

    best = tmp_path / "best.json"
    best.write_text(json.dumps({"controller": "pid", "params": {"ki": 50.0}}))
    code, _, err = run_cli(capsys, "sweep", "--controllers", "pd,pid", "--payload-kg", "2",
                        "--disturbance-scale", "0.1", "--hardware", "puma", "--params",
                        str(best), "--backend", "serial", "--out", str(tmp_path / "s"),
                        "--json", *SHORT)
    assert code == 0, err
    with open(tmp_path / "s" / "sweep.csv", newline="") as fh:
        rows = {r["controller"]: r for r in csv.DictReader(fh)}
    assert rows["pd"]["hardware"] == rows["pid"]["hardware"] == "puma"
    assert rows["pd"]["params"] == "" and json.loads(rows["pid"]["params"]) == {"ki": 50.0}
    from pumactl.sweep import RunSpec, run_one

    spec = RunSpec("pid", payload_kg=2.0, disturbance_scale=0.1, duration_s=0.3, hold_s=0.1,
                   hardware="puma", params={"ki": 50.0})
    assert float(rows["pid"]["rms_error_rad"]) == run_one(spec)["rms_error_rad"]


def test_random_sweeps_draw_scatter_plots_not_heat_maps(capsys, tmp_path):
    code, out, err = run_cli(capsys, "sweep", "--controllers", "pd", "--random", "5",
                          "--backend", "serial", "--out", str(tmp_path), "--json", *SHORT)
    assert code == 0, err
    files = json.loads(out)["heatmaps"]
    assert [p.rsplit("/", 1)[-1] for p in files] == \
        ["scatter_rms_error_rad_payload_kg_disturbance_scale_pd.png"]
    assert not list(tmp_path.glob("heatmap_*"))


def test_heat_map_titles_say_mean_only_when_other_axes_vary(tmp_path, monkeypatch):
    from pumactl import plots, sweep

    titles = []
    monkeypatch.setattr(plots, "plot_heatmap",
                        lambda *a, title, **k: titles.append(title) or a[3])
    two = sweep.grid("pd", payload_kg=[0, 2], disturbance_scale=[0, 0.1], duration_s=0.3,
                     hold_s=0.1)
    sweep.run_sweep(two, tmp_path / "a.csv", backend="serial", progress=False)
    sweep.write_heatmaps(tmp_path / "a.csv", tmp_path)
    three = sweep.grid("pd", payload_kg=[0, 2], disturbance_scale=[0, 0.1],
                       mass_error=[-0.1, 0.1], duration_s=0.3, hold_s=0.1)
    sweep.run_sweep(three, tmp_path / "b.csv", backend="serial", progress=False)
    sweep.write_heatmaps(tmp_path / "b.csv", tmp_path, overwrite=True)
    assert "mean over" not in titles[0] and "(mean over other axes)" in titles[1]


@pytest.mark.parametrize("argv, match", [
    (["--hardware", "moon"], "--hardware: unknown hardware profile 'moon'"),
    (["--qf", "1,2"], "argument --qf: expected 6 finite"),
    (["--payload-kg", "99"], "--payload-kg must be in [0, 50] kg"),
])
def test_view_refuses_bad_new_options_before_opening_a_window(capsys, argv, match):
    code, out, err = run_cli(capsys, "view", *argv)
    assert code == 2 and len(err.strip().splitlines()) == 1 and match in err, err


def test_a_tune_or_bench_logging_to_a_file_gets_progress_lines_not_silence(monkeypatch):
    """stderr not a terminal (a log, CI): tqdm draws nothing there, so the run bar writes a
    line at most every PROGRESS_LOG_EVERY_S and one at the end, with its unit and label;
    --json (disable) writes nothing."""
    import io as _io

    from pumactl import io as pio
    from pumactl.cli import output

    err = _io.StringIO()
    monkeypatch.setattr("sys.stderr", err)
    clock = iter([0.0, 1.0, 6.0, 6.5, 13.0, 14.0])
    monkeypatch.setattr(pio.time, "monotonic", lambda: next(clock))
    assert pio.PROGRESS_LOG_EVERY_S == 5.0
    bar = output.run_bar("tune", 40, unit="trial")        # start at t = 0
    bar.update_to(8, "best 0.1 deg")                      # t = 1: too soon, no line
    bar.update_to(16, "best 0.09 deg")                    # t = 6: a line
    bar.update_to(24, "best 0.08 deg")                    # t = 6.5: too soon
    bar.update_to(30, "best 0.07 deg")                    # t = 13: a line
    bar.close()                                           # t = 14: the last state, once
    assert err.getvalue().splitlines() == [
        "tune: 16/40 trials (40 %), 6 s, best 0.09 deg",
        "tune: 30/40 trials (75 %), 13 s, best 0.07 deg"]
    err.truncate(0), err.seek(0)
    clock = iter([0.0, 1.0, 2.0, 3.0])
    bar = output.run_bar("bench", 3)
    bar.update_to(3)                                      # the end: a line at once
    bar.close()                                           # nothing new: no second line
    assert err.getvalue().splitlines() == ["bench: 3/3 runs (100 %), 1 s"]
    err.truncate(0), err.seek(0)
    clock = iter([0.0, 100.0, 200.0])
    bar = output.run_bar("tune", 3, disable=True)         # --json: silent
    bar.update_to(3)
    bar.close()
    assert err.getvalue() == ""
    clock = iter([0.0, 100.0])
    bar = output.run_bar("tune", 3)                       # refused before a trial ran:
    bar.close()                                           # no "0/3" line before the error
    assert err.getvalue() == ""
