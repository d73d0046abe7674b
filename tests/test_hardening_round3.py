"""Regression tests for the defects of issue 21 (the third attack, on main at 77ccd54).

Each test reproduces one defect as the attack found it and fails there. Where the defect
depends on what the process has loaded before (a plugin, an environment variable, the stdout
encoding), the test runs ``python -m pumactl`` in a fresh process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli as cli

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--duration", "0.02", "--hold", "0"]

LAWS = (ROOT / "tests" / "data" / "attack_laws.py").read_text()
"""Misbehaving user laws (copied into a test's folder as ``laws.py``)."""


def fresh(cwd: Path, *argv: str, env: dict | None = None, timeout: float = 120,
          prefix: list[str] | None = None) -> subprocess.CompletedProcess:
    """``python -m pumactl ARGV`` in a new process in ``cwd`` (pumactl from this checkout),
    optionally under a ``prefix`` command (a memory limit)."""
    import shutil

    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    e.update(env or {})
    pre = prefix if prefix and shutil.which(prefix[0]) else []
    return subprocess.run([*pre, sys.executable, "-m", "pumactl", *argv], cwd=cwd, env=e,
                          capture_output=True, text=True, timeout=timeout)


def one_line(proc: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()
             and not ln.startswith("pumactl: warning")]
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1, proc.stderr
    return lines[0]


@pytest.fixture()
def plugin_dir(tmp_path: Path) -> Path:
    (tmp_path / "laws.py").write_text(LAWS)
    return tmp_path


# --------------------------------------------------------------------------------------------
# 1. a --params file never imports the module it names


@pytest.mark.parametrize("name", ["evilmod:X", "this:X"])
def test_a_params_file_naming_a_module_imports_nothing(tmp_path, name):
    (tmp_path / "evilmod.py").write_text("open('IMPORTED', 'w').write('ran')\n"
                                         "print('evil code ran')\n")
    (tmp_path / "best.json").write_text(json.dumps({"controller": name, "params": {}}))
    proc = fresh(tmp_path, "simulate", "--controller", "pd", "--params", "best.json", *TINY)
    assert proc.returncode == 2
    assert "was made for controller" in one_line(proc)
    assert not (tmp_path / "IMPORTED").exists()
    assert proc.stdout == ""  # not the Zen of Python, not the module's print


# --------------------------------------------------------------------------------------------
# 3. plugins in sweep, in a fresh process


@pytest.mark.parametrize("random", [False, True])
def test_a_plugin_in_sweep_works_in_a_fresh_process(tmp_path, random):
    import shutil

    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    extra = ["--random", "2"] if random else []
    proc = fresh(tmp_path, "sweep", "--controllers", "pd,examples.my_pd:MyPD", "--payload-kg",
                 "0,2", "--disturbance-scale", "0.1", *TINY, "--backend", "serial",
                 "--out", "x", "--json", *extra)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert any(p.endswith("_examples.my_pd-MyPD.png") for p in doc["heatmaps"])  # no colon


@pytest.mark.parametrize("command", [
    ["tune", "--controller", "examples.my_pd:MyPD", "--trials", "1", "--scenarios",
     "nominal", "--duration", "0.05", "--hold", "0", "--backend", "serial", "--out", "t"],
    ["bench", "--controllers", "pd,examples.my_pd:MyPD", "--scenarios", "nominal", *TINY,
     "--out", "b"],
    ["simulate", "--controller", "examples.my_pd:MyPD", *TINY, "--out", "s"],
])
def test_a_plugin_works_on_every_command_line_path_in_a_fresh_process(tmp_path, command):
    import shutil

    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    proc = fresh(tmp_path, *command, "--json")
    assert proc.returncode == 0, proc.stderr
    strict(proc.stdout)


# --------------------------------------------------------------------------------------------
# 8. non-regular files and non-finite data


@pytest.mark.parametrize("option", ["--params", "--hardware"])
def test_a_fifo_is_refused_without_blocking(tmp_path, option):
    """(A fresh process with a time limit: the old code blocks for ever on open.)"""
    os.mkfifo(tmp_path / "p.json")
    proc = fresh(tmp_path, "simulate", option, "p.json", *TINY, timeout=60)
    assert proc.returncode == 2
    line = one_line(proc)
    assert "FIFO" in line and "not a regular file" in line


@pytest.mark.parametrize("dev", ["/dev/zero", "/dev/null"])
def test_params_from_a_device_is_refused(tmp_path, dev):
    """(A fresh process with a time limit: the old code reads /dev/zero until memory ends.)"""
    proc = fresh(tmp_path, "simulate", "--params", dev, *TINY, timeout=60,
                 prefix=["prlimit", "--as=4000000000"])
    assert proc.returncode == 2
    line = one_line(proc)
    assert "not a regular file" in line and dev in line


def test_json_nested_too_deeply_is_bad_input(tmp_path, capsys):
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    code, _, err = cli(capsys, "simulate", "--params", str(tmp_path / "deep.json"), *TINY)
    assert code == 2 and "nested too deeply" in err
    code, _, err = cli(capsys, "simulate", "--hardware", str(tmp_path / "deep.json"), *TINY)
    assert code == 2 and "nested too deeply" in err


# --------------------------------------------------------------------------------------------
# 9. --json is one strict JSON document


def strict(text: str):
    def refuse(name):
        raise AssertionError(f"{name} in --json output")
    return json.loads(text, parse_constant=refuse)


def test_json_stays_one_document_when_a_plugin_prints_and_reports_nan(plugin_dir):
    proc = fresh(plugin_dir, "simulate", "--controller", "laws:Chatty", *TINY, "--json")
    assert proc.returncode == 0, proc.stderr
    doc = strict(proc.stdout)
    assert doc["params"]["odd"] is None and doc["params"]["kp"] == 100.0
    assert "a plugin printing to stdout" in proc.stderr


def test_json_has_no_infinity_for_an_unbounded_integral(capsys):
    code, out, _ = cli(capsys, "simulate", "--controller", "fpid", "--ki", "0", *TINY,
                       "--json")
    assert code == 0
    strict(out)


def test_json_text_writes_null_for_non_finite_numbers():
    from pumactl.io import json_text

    assert json.loads(json_text({"a": float("inf"), "b": [np.nan, np.float64(2.0)],
                                 "c": np.array([1.0, -np.inf])})) == \
        {"a": None, "b": [None, 2.0], "c": [1.0, None]}


# --------------------------------------------------------------------------------------------
# 10. exit codes


@pytest.mark.parametrize("law", ["laws:Raises", "laws:WrongShape"])
def test_a_law_that_fails_during_the_run_is_a_failed_run(plugin_dir, law):
    proc = fresh(plugin_dir, "simulate", "--controller", law, *TINY)
    assert proc.returncode == 1
    line = one_line(proc)
    assert "failed: LawError" in line and law in line


def test_a_copied_plugin_law_keeps_its_own_state(plugin_dir, monkeypatch):
    import copy

    from pumactl.controllers.registry import REGISTRY, make_law

    monkeypatch.chdir(plugin_dir)
    monkeypatch.syspath_prepend(str(plugin_dir))
    try:
        law = make_law("laws:Chatty", kp=2.0)
        twin = copy.deepcopy(law)
        twin.kp = 5.0
        out = np.zeros(6)
        law.compute(np.ones(6), np.zeros(6), 0.001, out)
        assert np.all(out == 2.0)  # the wrapper calls the law's own method, not the copy's
        twin.compute(np.ones(6), np.zeros(6), 0.001, out)
        assert np.all(out == 5.0)
    finally:
        REGISTRY.pop("laws:Chatty", None)
        sys.modules.pop("laws", None)


@pytest.mark.parametrize("command", [
    ["simulate", *TINY], ["bench", "--controllers", "pd", "--scenarios", "nominal", *TINY],
    ["sweep", "--payload-kg", "0", "--disturbance-scale", "0", *TINY],
    ["tune", "--controller", "pd", "--trials", "1", *TINY], ["surface"],
    ["study", "--quick", *TINY],
])
def test_out_through_a_regular_file_is_bad_usage_before_any_run(tmp_path, capsys, command):
    (tmp_path / "f").write_text("a file")
    code, _, err = cli(capsys, *command, "--out", str(tmp_path / "f" / "sub"))
    assert code == 2, err
    assert "is not a directory" in err and len(err.strip().splitlines()) == 1


def test_an_ascii_stdout_keeps_the_table_and_exit_0(tmp_path):
    proc = fresh(tmp_path, "simulate", *TINY, env={"PYTHONIOENCODING": "ascii"})
    assert proc.returncode == 0, proc.stderr
    assert "RMS torque [N\\xb7m]" in proc.stdout


def test_a_bogus_mujoco_gl_does_not_stop_a_simulation(tmp_path):
    proc = fresh(tmp_path, "simulate", *TINY, env={"MUJOCO_GL": "bogus"})
    assert proc.returncode == 0, proc.stderr
    video = fresh(tmp_path, "video", *TINY, "--out", "v.mp4", env={"MUJOCO_GL": "bogus"})
    assert video.returncode in (1, 2) and "MUJOCO_GL='bogus'" in one_line(video)


INTERRUPT_ON_IMPORT = """
import sys


class Interrupt:  # Ctrl-C while the command loads its first heavy module
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":
            raise KeyboardInterrupt


sys.meta_path.insert(0, Interrupt())
from pumactl.cli import main

sys.exit(main(["simulate", "--duration", "0.02", "--hold", "0"]))
"""


def test_ctrl_c_while_loading_is_one_line_and_exit_130(tmp_path):
    """The imports of ``_main`` run inside its ``try`` (a fresh process: numpy unloaded)."""
    e = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", INTERRUPT_ON_IMPORT], cwd=tmp_path, env=e,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip() == "pumactl simulate: interrupted"


# --------------------------------------------------------------------------------------------
# 11. accepted, should be refused


@pytest.mark.parametrize("content, match", [
    ({"kp": True}, "not a boolean or a string"),
    ({"kp": "100"}, "not a boolean or a string"),
    ({"kp": [100, 100, 100, 100, 100, True]}, "not a boolean or a string"),
])
def test_params_of_the_wrong_type_are_refused(tmp_path, capsys, content, match):
    (tmp_path / "p.json").write_text(json.dumps(content))
    code, _, err = cli(capsys, "simulate", "--params", str(tmp_path / "p.json"), *TINY)
    assert code == 2 and match in err


@pytest.mark.parametrize("fields, match", [
    ({"torque_limit_nm": True}, "not booleans or strings"),
    ({"q_noise_rad": "0.1"}, "not booleans or strings"),
    ({"delay_periods": 1e20}, "at most 10000"),
    ({"delay_periods": 1e12}, "at most 10000"),
    ({"delay_periods": 100_000}, "at most 10000"),
    ({"encoder_counts_per_rev": 1e308}, "at most 2^32"),
])
def test_hardware_fields_out_of_bounds_are_refused(tmp_path, capsys, fields, match):
    (tmp_path / "hw.json").write_text(json.dumps(fields))
    code, _, err = cli(capsys, "simulate", "--hardware", str(tmp_path / "hw.json"), *TINY)
    assert code == 2 and match in err, err


def test_a_delay_as_long_as_the_run_is_refused(tmp_path, capsys):
    (tmp_path / "hw.json").write_text(json.dumps({"delay_periods": 20}))
    code, _, err = cli(capsys, "simulate", "--hardware", str(tmp_path / "hw.json"), *TINY)
    assert code == 2 and "no computed torque would reach the plant" in err


def test_control_every_equal_to_the_run_is_refused(capsys):
    code, _, err = cli(capsys, "simulate", "--duration", "0.6", "--hold", "0",
                       "--control-every", "600")
    assert code == 2 and "--control-every 600 is not shorter than the run" in err


# --------------------------------------------------------------------------------------------
# 4, 5 and issue 20 item 5: a sweep draws its own rows, resumes its maps, one colour scale,
# an index.html, a sane ETA


def sweep_argv(out: Path, controllers: str, duration: str, *extra: str) -> list[str]:
    return ["sweep", "--controllers", controllers, "--payload-kg", "0,6",
            "--disturbance-scale", "0,0.1", "--duration", duration, "--hold", "0",
            "--backend", "serial", "--out", str(out), "--json", *extra]


def test_heat_maps_draw_the_current_sweeps_rows_only(tmp_path, capsys, monkeypatch):
    from pumactl.sweep import heatmaps

    drawn: dict[str, np.ndarray] = {}

    def spy(xs, ys, z, path, **kw):
        drawn[Path(path).name] = np.asarray(z)
        return real(xs, ys, z, path, **kw)

    import pumactl.plots

    real = pumactl.plots.plot_heatmap
    monkeypatch.setattr(pumactl.plots, "plot_heatmap", spy)
    assert cli(capsys, *sweep_argv(tmp_path, "pd,pid", "0.05"))[0] == 0
    drawn.clear()
    code, out, err = cli(capsys, *sweep_argv(tmp_path, "pd", "0.1", "--overwrite"))
    assert code == 0, err
    assert list(drawn) == ["heatmap_rms_error_rad_payload_kg_disturbance_scale_pd.png"]
    rows = [r for r in heatmaps.read_results(tmp_path / "sweep.csv")
            if r["controller"] == "pd" and r["duration_s"] == 0.1]
    _, _, z = heatmaps.heatmap(rows, "pd")
    factor, _ = heatmaps.metric_display("rms_error_rad")
    np.testing.assert_array_equal(next(iter(drawn.values())), z * factor)  # 0.1 s rows only


def test_a_sweep_killed_while_drawing_resumes_without_overwrite(tmp_path, capsys,
                                                                 monkeypatch):
    import pumactl.plots

    real = pumactl.plots.plot_heatmap
    calls = []

    def dies_after_one(*a, **kw):
        if calls:
            raise KeyboardInterrupt  # the second map: the sweep is stopped while drawing
        calls.append(1)
        return real(*a, **kw)

    monkeypatch.setattr(pumactl.plots, "plot_heatmap", dies_after_one)
    assert cli(capsys, *sweep_argv(tmp_path, "pd,pid", "0.05"))[0] == 130
    monkeypatch.setattr(pumactl.plots, "plot_heatmap", real)
    code, out, err = cli(capsys, *sweep_argv(tmp_path, "pd,pid", "0.05"))
    assert code == 0, err
    assert len(json.loads(out)["heatmaps"]) == 2


def test_a_sweep_of_another_controller_draws_beside_an_earlier_map(tmp_path, capsys):
    assert cli(capsys, *sweep_argv(tmp_path, "pd", "0.05"))[0] == 0
    code, out, err = cli(capsys, *sweep_argv(tmp_path, "pid", "0.05"))
    assert code == 0, err
    (png,) = json.loads(out)["heatmaps"]
    assert png.endswith("_pid.png")


def test_a_map_changed_since_it_was_drawn_is_not_replaced(tmp_path, capsys):
    assert cli(capsys, *sweep_argv(tmp_path, "pd", "0.05"))[0] == 0
    (png,) = tmp_path.glob("heatmap_*.png")
    png.write_bytes(b"mine")
    code, _, err = cli(capsys, *sweep_argv(tmp_path, "pd", "0.05"))
    assert code == 2 and "changed since this sweep drew it" in err
    assert png.read_bytes() == b"mine"


def test_heat_maps_share_one_colour_scale_and_the_sweep_writes_index_html(tmp_path, capsys,
                                                                          monkeypatch):
    import pumactl.plots

    real = pumactl.plots.plot_heatmap
    seen = []

    def spy(xs, ys, z, path, **kw):
        seen.append((np.nanmin(z), np.nanmax(z), kw["limits"]))
        return real(xs, ys, z, path, **kw)

    monkeypatch.setattr(pumactl.plots, "plot_heatmap", spy)
    code, out, err = cli(capsys, *sweep_argv(tmp_path, "pd,flc", "0.3"))
    assert code == 0, err
    (lo1, hi1, lim1), (lo2, hi2, lim2) = seen
    assert lim1 == lim2 == (min(lo1, lo2), max(hi1, hi2))
    assert (lo1, hi1) != (lo2, hi2)  # two different ranges, one scale
    page = Path(json.loads(out)["html"])
    assert page == tmp_path / "index.html"
    text = page.read_text()
    for name in ("heatmap_rms_error_rad_payload_kg_disturbance_scale_pd.png",
                 "heatmap_rms_error_rad_payload_kg_disturbance_scale_flc.png", "sweep.csv"):
        assert f'href="{name}"' in text


def test_the_batch_bar_is_not_drawn_at_a_batchs_first_row(tmp_path, monkeypatch):
    """The ETA is not the sweep divided by the first row's rate ("1/108 [00:08<16:01]")."""
    from pumactl.sweep import backends, grid

    drawn = []

    class Bar:
        def __init__(self, *a, **kw):
            self.n = 0

        def update(self, k):
            self.n += k
            drawn.append(self.n)

        def set_postfix(self, *a, **kw):
            pass

        def set_postfix_str(self, *a, **kw):
            drawn.append(("progress", self.n))

        def write(self, *a, **kw):
            pass

        def close(self):
            drawn.append(("close", self.n))

    import tqdm

    monkeypatch.setattr(tqdm, "tqdm", Bar)
    if hasattr(backends, "tqdm"):  # imported at the top of backends
        monkeypatch.setattr(backends, "tqdm", Bar)
    specs = grid(["pd"], payload_kg=[0.0, 2.0, 4.0], duration_s=0.05, hold_s=0.0)
    backends.run_sweep(specs, tmp_path / "s.csv", backend="batch", progress=True)
    assert not [d for d in drawn if isinstance(d, int)]  # rows counted, not drawn one by one
    assert drawn[-1] == ("close", 3)


# --------------------------------------------------------------------------------------------
# 12. smaller


def test_a_250_byte_file_name_is_written(tmp_path):
    from pumactl.io import atomic_write_text

    path = tmp_path / ("n" * 245 + ".json")
    assert len(path.name) == 250
    atomic_write_text(path, "{}")
    assert path.read_text() == "{}" and sorted(tmp_path.iterdir()) == [path]


def test_stale_partials_of_a_killed_writer_are_swept_on_the_next_write(tmp_path):
    from pumactl.io import atomic_write_text

    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()  # a pid that is gone
    stale = tmp_path / f".run.{child.pid}-0123456789.partial.csv"
    stale.write_text("left by SIGKILL")
    alive = tmp_path / f".run.{os.getpid()}-abcdefabcd.partial.csv"
    alive.write_text("ours, still being written")
    user = tmp_path / ".run.partial.csv"
    user.write_text("not our name")
    atomic_write_text(tmp_path / "run.csv", "x")
    assert not stale.exists() and alive.exists() and user.exists()


def test_a_plugin_label_with_a_newline_keeps_the_results_table_whole(plugin_dir):
    proc = fresh(plugin_dir, "bench", "--controllers", "pd,laws:Chatty", "--scenarios",
                 "nominal", *TINY, "--out", "b")
    assert proc.returncode == 0, proc.stderr
    table = (plugin_dir / "b" / "results.md").read_text().splitlines()
    import re

    assert len(table) == 4  # header, rule, two rows: no line broken
    assert all(len(re.split(r"(?<!\\)\|", line)) == 10 for line in table)  # 8 cells each
    assert "two lines \\| pipe" in table[3]


# --------------------------------------------------------------------------------------------
# 7. one tune per folder


def test_a_tune_folder_in_use_is_not_overwritten(tmp_path, capsys):
    from pumactl.io import locked_dir

    out = tmp_path / "t"
    out.mkdir()
    (out / "tune_settings.json").write_text('{"seed": 0}')
    (out / "study.log").write_bytes(b"the running tune's record")
    with locked_dir(out, "tune"):  # as a tune that is running holds it
        code, _, err = cli(capsys, "tune", "--controller", "pd", "--trials", "1", "--seed",
                           "1", "--overwrite", "--out", str(out), *TINY)
    assert code == 2 and "another tune is running" in err
    assert (out / "study.log").read_bytes() == b"the running tune's record"


# --------------------------------------------------------------------------------------------
# 8 and 12: damaged replays


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory) -> Path:
    from pumactl.simulate import simulate

    out = tmp_path_factory.mktemp("run") / "run.npz"
    simulate("pd", duration_s=0.02, hold_s=0.0).save_npz(out)
    return out


def damaged(saved_run: Path, tmp_path: Path, **changes) -> Path:
    with np.load(saved_run, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize("what, match", [
    ("nan", "q holds non-finite values"), ("shape", "q must have shape"),
])
def test_a_damaged_replay_is_refused_before_the_viewer(saved_run, tmp_path, what, match):
    """(A fresh process with a time limit: NaN angles made the old framing loop for ever.)"""
    with np.load(saved_run, allow_pickle=False) as z:
        q = z["q"].copy()
    q = np.where(np.arange(q.shape[0])[:, None] == 3, np.nan, q) if what == "nan" else q[:, :3]
    bad = damaged(saved_run, tmp_path, q=q)
    proc = fresh(tmp_path, "view", "--replay", str(bad), "--once", timeout=60)
    assert proc.returncode == 2
    assert match in one_line(proc)


def test_framing_non_finite_points_is_an_error_not_a_hang():
    pytest.importorskip("pumactl.render")
    from pumactl import render

    pts = np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 1.0]])
    with pytest.raises(ValueError, match="non-finite"):
        render._fit(pts, 45.0, -20.0, 45.0, 640, 480, (0, 0, 640, 480), 0.8)


# --------------------------------------------------------------------------------------------
# 12. study and tune outputs, corrupt records, video checks before the run

TUNE = ["tune", "--controller", "pd", "--scenarios", "nominal", "--duration", "0.05",
        "--hold", "0", "--backend", "serial", "--batch", "1"]


def test_a_corrupt_study_record_is_named_and_overwrite_recovers(tmp_path, capsys):
    out = tmp_path / "t"
    assert cli(capsys, *TUNE, "--trials", "1", "--out", str(out))[0] == 0
    (out / "study.log").write_bytes(b"this is not an Optuna journal\n" * 100)
    code, _, err = cli(capsys, *TUNE, "--trials", "1", "--out", str(out))
    assert code == 2 and "study.log is not a readable Optuna study" in err
    code, _, err = cli(capsys, *TUNE, "--trials", "1", "--out", str(out), "--overwrite")
    assert code == 0, err


def test_tune_does_not_silently_replace_a_result_of_another_budget(tmp_path, capsys):
    out = tmp_path / "t"
    assert cli(capsys, *TUNE, "--trials", "2", "--out", str(out))[0] == 0
    before = (out / "best_params.json").read_bytes()
    code, _, err = cli(capsys, *TUNE, "--trials", "1", "--out", str(out))
    assert code == 2 and "holds the best of 2 trials" in err
    assert (out / "best_params.json").read_bytes() == before
    assert cli(capsys, *TUNE, "--trials", "1", "--out", str(out), "--overwrite")[0] == 0
    assert json.loads((out / "best_params.json").read_text())["trials"] == 1


def test_study_has_the_overwrite_it_advises_and_keeps_another_budgets_result(tmp_path,
                                                                             capsys):
    out = tmp_path / "s"
    out.mkdir()
    (out / "study.json").write_text(json.dumps({"settings": {
        "trials": 16, "test_size": 60, "seed": 0, "duration_s": 5.0, "hold_s": 1.0}}))
    code, _, err = cli(capsys, "study", "--trials", "8", "--out", str(out))
    assert code == 2 and "holds a study with other settings" in err and "--overwrite" in err
    parser_help = subprocess.run([sys.executable, "-m", "pumactl", "study", "--help"],
                                 capture_output=True, text=True,
                                 env=dict(os.environ, PYTHONPATH=str(ROOT))).stdout
    assert "--overwrite" in parser_help


def test_a_video_that_cannot_be_written_fails_before_the_run(tmp_path, capsys, monkeypatch):
    import pumactl.render
    import pumactl.sim.serial
    from pumactl._gl import RenderError

    ran = []
    monkeypatch.setattr(pumactl.sim.serial, "simulate", lambda *a, **k: ran.append(1))

    def no_ffmpeg():
        raise RenderError("no ffmpeg: install it")

    monkeypatch.setattr(pumactl.render, "ffmpeg_exe", no_ffmpeg)
    code, _, err = cli(capsys, "simulate", *TINY, "--out", str(tmp_path / "o"), "--video")
    assert code == 2 and "cannot write a video here: no ffmpeg" in err and not ran
    assert not list((tmp_path / "o").iterdir())  # no run.* to clean up before a rerun
    code, _, err = cli(capsys, "video", *TINY, "--out", str(tmp_path / "v.mp4"))
    assert code == 2 and "no ffmpeg" in err and not ran


def test_a_duration_whose_step_count_overflows_is_bad_usage(capsys):
    """(Found by the attack's inputs after the fixes: ``round(inf)`` was an OverflowError.)"""
    code, _, err = cli(capsys, "simulate", "--duration=9.110597139420633e+307", "--hold=0.02",
                       "--control-every=2")
    assert code == 2 and "more than 1,000,000,000 steps" in err
