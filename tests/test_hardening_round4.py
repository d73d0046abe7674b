"""Regression tests for the defects of issue 30 (the fourth attack, on main at 95cac65).

Each test reproduces one item as the attack found it and fails on 95cac65. The command-line
items run ``python -m pumactl`` in a fresh process (a plugin, an environment variable, a FIFO
that blocks for ever: nothing of this process's state may hide or cause the defect).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_for

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--duration", "0.02", "--hold", "0"]
PAPER_FIS = ROOT / "tests" / "data" / "paper_flc.fis"
HOSTILE_COLOUR = '#123456"><img src=x onerror="window.__pwned=1">'


def fresh(cwd: Path, *argv: str, env: dict | None = None, timeout: float = 120,
          prefix: list[str] | None = None, code: str | None = None
          ) -> subprocess.CompletedProcess:
    """``python -m pumactl ARGV`` (or ``python -c CODE``) in a new process in ``cwd``,
    pumactl from this checkout, optionally under a ``prefix`` command (a memory limit)."""
    import shutil

    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    e.update(env or {})
    pre = prefix if prefix and shutil.which(prefix[0]) else []
    head = ["-c", code] if code is not None else ["-m", "pumactl"]
    return subprocess.run([*pre, sys.executable, *head, *argv], cwd=cwd, env=e,
                          capture_output=True, text=True, timeout=timeout)


def one_line(proc: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()
             and not ln.startswith("pumactl: warning")]
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1, proc.stderr
    return lines[0]


def plugin(tmp_path: Path, **attrs: str) -> Path:
    """``laws.py`` in ``tmp_path`` with a PD law ``Law`` carrying ``attrs`` (label, colour)."""
    lines = "".join(f"    {k} = {v!r}\n" for k, v in attrs.items())
    (tmp_path / "laws.py").write_text(
        "import numpy as np\n"
        "from pumactl.controllers.base import OuterLoopLaw\n\n\n"
        "class Law(OuterLoopLaw):\n" + lines +
        "    def compute(self, e, de, dt, out):\n"
        "        np.multiply(100.0, e, out=out)\n"
        "        out += 20.0 * de\n"
        "        return out\n\n"
        "    def params(self):\n"
        "        return {}\n")
    return tmp_path


# --------------------------------------------------------------------------------------------
# 1. a plugin's colour cannot carry a script into the report


@pytest.mark.parametrize("value", [HOSTILE_COLOUR, "url(x)", "notacolour", "#12345", 7])
def test_a_colour_that_is_no_colour_is_refused_naming_it(value):
    from pumactl._validate import css_colour

    with pytest.raises(ValueError, match=r"law colour must be a colour: '#rrggbb'"):
        css_colour("law colour", value)


def test_a_colour_is_hex_or_a_css_name():
    from pumactl._validate import css_colour

    assert css_colour("c", "#0072B2") == "#0072B2"
    assert css_colour("c", "Teal") == "teal"
    assert css_colour("c", "rebeccapurple") == "rebeccapurple"


def test_a_plugin_with_a_script_for_a_colour_is_refused_before_any_run(tmp_path):
    """(95cac65: exit 0, the colour written raw into the replay's data.)"""
    plugin(tmp_path, colour=HOSTILE_COLOUR)
    proc = fresh(tmp_path, "simulate", "--controller", "laws:Law", *TINY, "--out", "o")
    assert proc.returncode == 2
    line = one_line(proc)
    assert "laws:Law" in line and "must be a colour" in line
    assert not (tmp_path / "o").exists()


def test_hostile_strings_in_the_replay_data_stay_text_in_chromium(tmp_path, browser,
                                                                   monkeypatch):
    """The page builds its readout, labels, run boxes and scenario list from the data with
    createElement/textContent (95cac65: innerHTML, and the colour unescaped): data that got
    past every check still injects no element and runs no script."""
    from pumactl import replay, report_html

    t = np.linspace(0.0, 0.2, 21)
    q = np.zeros((21, 6))
    runs = [{"time_s": t, "q": q + 0.01 * k, "q_d": q, "controller": "pd"} for k in (1, 2)]
    hostile = '"><img src=x onerror="window.__pwned=1">'
    record = replay.record

    def poisoned(*args, **kw):
        data = record(*args, **kw)
        for r in data["runs"]:
            r["colour"] = HOSTILE_COLOUR
            r["label"] = "<b id=injected>" + hostile
            r["scenario"] = hostile
        data["scenario"] = hostile
        return data

    monkeypatch.setattr(replay, "record", poisoned)
    replay.write_replay(tmp_path, runs, fps=30)
    page = report_html.write_report(tmp_path, "replay", [report_html.Section(
        "Replay", replay.replay_html())], info={})
    browser.get(page.as_uri())
    assert wait_for(browser, "return window.pumactlReplay && window.pumactlReplay.ready"), \
        browser.get_log("browser")
    time.sleep(0.5)  # an injected <img src=x> would have failed to load and run its handler
    found = browser.execute_script(
        "return {img: document.querySelectorAll('img').length,"
        " b: document.querySelectorAll('#injected').length,"
        " pwned: window.__pwned === 1,"
        " cell: document.getElementById('replay-row-0').cells[0].textContent,"
        " swatch: document.querySelector('.replay-swatch').getAttribute('style'),"
        " option: document.querySelector('#replay-scenario option').textContent}")
    assert found["img"] == 0 and found["b"] == 0 and not found["pwned"], found
    assert found["cell"].startswith("<b id=injected>")  # shown as text
    assert found["option"] == hostile
    assert "img" not in (found["swatch"] or "")  # an invalid colour is dropped by the CSS parser


# --------------------------------------------------------------------------------------------
# 12. plugin labels and colours checked before any run


@pytest.mark.parametrize("attrs, words", [
    ({"label": "[click](javascript:alert(1))"}, "plain text"),
    ({"label": "bad url(http://x/y.png)"}, "plain text"),
    ({"label": "x" * 61}, "1 to 60 printable"),
    ({"colour": "not-a-colour"}, "must be a colour"),
])
def test_bench_refuses_a_bad_label_or_colour_before_writing_anything(tmp_path, attrs, words):
    """(95cac65: bench wrote its data, then exit 2 with no index.html; a rerun then needed
    --overwrite.)"""
    plugin(tmp_path, **attrs)
    proc = fresh(tmp_path, "bench", "--controllers", "pd,laws:Law", "--scenarios", "nominal",
                 *TINY, "--out", "b")
    assert proc.returncode == 2
    line = one_line(proc)
    assert "laws:Law" in line and words in line
    assert not (tmp_path / "b").exists()


def test_a_plain_label_is_kept_on_one_line():
    from pumactl._validate import display_label

    assert display_label("l", "two\nlines | pipe") == "two lines | pipe"
    assert display_label("l", "PD (tuned), 2·Kp") == "PD (tuned), 2·Kp"


# --------------------------------------------------------------------------------------------
# 3. named pipes and devices are refused without blocking, on one line


def _fifo(tmp_path: Path, name: str) -> Path:
    path = tmp_path / name
    os.mkfifo(path)
    return path


@pytest.mark.parametrize("how", ["fis", "waypoints", "params-fis"])
def test_a_fifo_as_an_input_file_is_refused_without_blocking(tmp_path, how):
    """(A fresh process with a time limit: 95cac65 blocks for ever in open().)"""
    if how == "fis":
        _fifo(tmp_path, "p.fis")
        argv = ["--controller", "flc", "--fis", "p.fis"]
    elif how == "waypoints":
        _fifo(tmp_path, "w.csv")
        argv = ["--waypoints", "w.csv"]
    else:
        _fifo(tmp_path, "p.fis")
        (tmp_path / "best.json").write_text(json.dumps(
            {"controller": "flc", "params": {"fis": str(tmp_path / "p.fis")}}))
        argv = ["--controller", "flc", "--params", "best.json"]
    proc = fresh(tmp_path, "simulate", *argv, *TINY, timeout=60)
    assert proc.returncode == 2
    line = one_line(proc)
    assert "FIFO" in line and "not a regular file" in line


@pytest.mark.parametrize("option", ["--fis", "--waypoints"])
def test_dev_zero_as_an_input_file_is_refused(tmp_path, option):
    """(A fresh process under a memory limit: 95cac65 reads /dev/zero until MemoryError.)"""
    extra = ["--controller", "flc"] if option == "--fis" else []
    proc = fresh(tmp_path, "simulate", *extra, option, "/dev/zero", *TINY, timeout=60,
                 prefix=["prlimit", "--as=4000000000"])
    assert proc.returncode == 2
    line = one_line(proc)
    assert "/dev/zero" in line and "a device, not a regular file" in line


def test_a_large_file_is_refused_by_its_size_before_it_is_read(tmp_path):
    from pumactl.controllers.fuzzy.fis import MAX_FIS_BYTES, FisError, load_fis

    big = tmp_path / "big.fis"
    with open(big, "wb") as fh:
        fh.truncate(MAX_FIS_BYTES + 1)  # sparse: no data is written
    with pytest.raises(FisError, match=rf"is {MAX_FIS_BYTES + 1:,} bytes; at most"):
        load_fis(big)


# --------------------------------------------------------------------------------------------
# 4. the rule base is bounded up front


def _fis_with_rules(n: int, declared: int | None = None) -> str:
    head, rules = PAPER_FIS.read_text().split("[Rules]")
    lines = [ln for ln in rules.strip().splitlines() if ln.strip()]
    body = "\n".join(lines[i % len(lines)].replace("(1)", "(0.5)") for i in range(n))
    import re

    return (re.sub(r"NumRules=\d+", f"NumRules={declared if declared is not None else n}",
                   head) + "[Rules]\n" + body + "\n")


def test_a_fis_with_too_many_rules_is_refused_up_front(tmp_path):
    """(95cac65 accepted a 100 000-rule file: 0.84 s per control step.)"""
    from pumactl.controllers.fuzzy.fis import MAX_FIS_RULES, FisError, load_fis

    ok = tmp_path / "ok.fis"
    ok.write_text(_fis_with_rules(MAX_FIS_RULES))
    assert len(load_fis(ok).rules) == MAX_FIS_RULES
    over = tmp_path / "over.fis"
    over.write_text(_fis_with_rules(MAX_FIS_RULES + 1))
    with pytest.raises(FisError, match=rf"NumRules={MAX_FIS_RULES + 1}; at most "
                                       rf"{MAX_FIS_RULES} rules"):
        load_fis(over)
    huge = tmp_path / "huge.fis"
    huge.write_text(_fis_with_rules(60_000))  # declared and held: refused by the count
    t0 = time.perf_counter()
    with pytest.raises(FisError, match=r"NumRules=60000; at most"):
        load_fis(huge)
    assert time.perf_counter() - t0 < 5.0


def test_a_fis_with_too_many_sets_is_refused(tmp_path):
    from pumactl.controllers.fuzzy.fis import MAX_FIS_MFS, FisError, load_fis

    text = PAPER_FIS.read_text().replace("NumMFs=7", f"NumMFs={MAX_FIS_MFS + 1}", 1)
    path = tmp_path / "sets.fis"
    path.write_text(text)
    with pytest.raises(FisError, match=rf"NumMFs={MAX_FIS_MFS + 1}; at most {MAX_FIS_MFS}"):
        load_fis(path)


def test_too_many_rules_on_the_command_line_is_one_line(tmp_path):
    from pumactl.controllers.fuzzy.fis import MAX_FIS_RULES

    (tmp_path / "many.fis").write_text(_fis_with_rules(MAX_FIS_RULES + 1))
    proc = fresh(tmp_path, "simulate", "--controller", "flc", "--fis", "many.fis", *TINY)
    assert proc.returncode == 2
    assert f"at most {MAX_FIS_RULES} rules" in one_line(proc)


# --------------------------------------------------------------------------------------------
# 8. a heat map never averages runs of different settings


def _rows(durations: list[float]) -> list[dict]:
    from pumactl.sweep.spec import COLUMNS, RunSpec

    rows = []
    for d in durations:
        for p in (0.0, 5.0):
            for s in (0.0, 0.1):
                spec = RunSpec("pd", payload_kg=p, disturbance_scale=s, duration_s=d)
                row = {c: getattr(spec, c, 0.0) for c in COLUMNS}
                row.update(status="ok", key=spec.key(), message="",
                           rms_error_rad=1e-3 * d * (1 + p + s))
                rows.append(row)
    return rows


def test_a_heat_map_refuses_rows_of_two_durations():
    """(95cac65 averaged the 0.5 s and the 1.0 s runs into one cell.)"""
    from pumactl.sweep import heatmap

    with pytest.raises(ValueError, match=r"mix runs of different duration_s \(0.5, 1.0\)"):
        heatmap(_rows([0.5, 1.0]), "pd")
    xs, ys, z = heatmap(_rows([0.5]), "pd")
    assert z[1, 1] == pytest.approx(1e-3 * 0.5 * 6.1)  # one run per cell, not a mean
    # the duration as an axis: each cell is one duration's run
    xs, ys, z = heatmap(_rows([0.5, 1.0]), "pd", x="duration_s", y="payload_kg")
    assert xs.tolist() == [0.5, 1.0]


# --------------------------------------------------------------------------------------------
# 10. no third-party noise on stderr


def test_an_unwritable_mplconfigdir_prints_nothing(tmp_path):
    """(95cac65: matplotlib's two-line warning about a temporary cache directory.)"""
    (tmp_path / "a_file").write_text("")
    code = ("from pumactl import plots\n"
            "import numpy as np\n"
            "plots.plot_heatmap(np.array([0., 1.]), np.array([0., 1.]), np.eye(2),"
            " 'h.png', xlabel='x', ylabel='y', title='t', cbar_label='c')\n")
    proc = fresh(tmp_path, code=code, env={"MPLCONFIGDIR": str(tmp_path / "a_file" / "sub")})
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert (tmp_path / "h.png").stat().st_size > 1000


# --------------------------------------------------------------------------------------------
# 14. a message quotes the path, never another file's content


def test_a_params_fis_naming_another_file_quotes_only_its_path(tmp_path):
    """(95cac65 quoted the first line of whatever file the parameter file named.)"""
    secret = tmp_path / "secret.txt"
    secret.write_text("root:SECRET-TOKEN-1234:0:0\nmore\n")
    (tmp_path / "best.json").write_text(json.dumps(
        {"controller": "flc", "params": {"fis": str(secret)}}))
    proc = fresh(tmp_path, "simulate", "--controller", "flc", "--params", "best.json", *TINY)
    assert proc.returncode == 2
    line = one_line(proc)
    assert str(secret) in line and "is not a .fis file" in line
    assert "SECRET-TOKEN" not in proc.stderr and ":0:0" not in proc.stderr


# --------------------------------------------------------------------------------------------
# 15. waypoints in range, replay files checked


def test_waypoints_outside_the_joint_range_are_refused(tmp_path):
    """(95cac65 accepted 400 deg on joint 2; --to refuses poses outside the range.)"""
    (tmp_path / "w.csv").write_text("0,-45,180,0,45,0\n0,400,0,0,0,0\n")
    proc = fresh(tmp_path, "simulate", "--waypoints", "w.csv", *TINY)
    assert proc.returncode == 2
    line = one_line(proc)
    assert "line 2" in line and "= 400 deg lies outside its range" in line


def _saved(tmp_path: Path):
    from pumactl.sim.serial import simulate

    r = simulate("pd", "nominal", duration_s=0.01, hold_s=0.0)
    return r, r.save_npz(tmp_path / "run.npz")


def _rewrite(path: Path, **changes) -> None:
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    for k, v in changes.items():
        if k in arrays:
            arrays[k] = v
        else:
            meta[k] = v
    np.savez_compressed(path, **arrays, meta=np.array(json.dumps(meta)))


def test_a_replay_file_with_a_bad_dt_or_time_running_backwards_is_refused(tmp_path):
    from pumactl.sim.result import SimResult

    r, path = _saved(tmp_path)
    assert SimResult.load_npz(path).dt_s == r.dt_s
    _rewrite(path, dt_s="abc")
    with pytest.raises(ValueError, match=r"dt_s must be a real number, got 'abc'"):
        SimResult.load_npz(path)
    r, path = _saved(tmp_path)
    _rewrite(path, time_s=r.time_s[::-1].copy())
    with pytest.raises(ValueError, match=r"time_s must increase strictly"):
        SimResult.load_npz(path)
    fifo = _fifo(tmp_path, "run2.npz")
    with pytest.raises(ValueError, match=r"FIFO, not a regular file"):
        SimResult.load_npz(fifo)


def test_view_replay_refuses_a_bad_dt_on_one_line(tmp_path):
    r, path = _saved(tmp_path)
    _rewrite(path, dt_s=-0.001)
    proc = fresh(tmp_path, "view", "--replay", str(path), "--once")
    assert proc.returncode == 2
    assert "dt_s must be > 0" in one_line(proc)


def test_a_sweep_with_a_bad_fis_is_refused_before_its_table_is_made(tmp_path):
    """(95cac65: the refused sweep left sweep.csv behind.)"""
    from pumactl.sweep import RunSpec, run_sweep

    (tmp_path / "g.fis").write_text("garbage\n")
    spec = RunSpec("flc", duration_s=0.02, hold_s=0.0,
                   params=json.dumps({"fis": str(tmp_path / "g.fis")}))
    with pytest.raises(ValueError, match=r"controller 'flc'.*g.fis:1: is not a .fis file"):
        run_sweep([spec], tmp_path / "sweep.csv", backend="serial", progress=False)
    assert list(tmp_path.iterdir()) == [tmp_path / "g.fis"]


# --------------------------------------------------------------------------------------------
# 6. a law cannot end the command with success

_EXITS = '''
import sys

import numpy as np
from pumactl.controllers.base import OuterLoopLaw
from pumactl.controllers.torque import TorqueLaw


class InCompute(OuterLoopLaw):
    def compute(self, e, de, dt, out):
        sys.exit(0)

    def params(self):
        return {}


class InInit(InCompute):
    def __init__(self):
        sys.exit(0)


class InTorque(TorqueLaw):
    def torque(self, t, q, qd, ref, model, out):
        raise SystemExit

    def params(self):
        return {}

    def reset(self, model):
        pass
'''


@pytest.mark.parametrize("law, where", [("InCompute", "compute()"), ("InInit", "__init__()"),
                                        ("InTorque", "torque()")])
def test_a_law_calling_sys_exit_fails_the_command(tmp_path, law, where):
    """(95cac65: exit 0 with no output.)"""
    (tmp_path / "exits.py").write_text(_EXITS)
    proc = fresh(tmp_path, "simulate", "--controller", f"exits:{law}", *TINY, "--json")
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    line = one_line(proc)
    assert f"{where} called sys.exit(" in line and "cannot end the command" in line
    assert proc.stdout == ""


def test_a_module_calling_sys_exit_on_import_is_refused(tmp_path):
    (tmp_path / "quits.py").write_text("import sys\nsys.exit(0)\n")
    proc = fresh(tmp_path, "simulate", "--controller", "quits:Law", *TINY)
    assert proc.returncode == 2
    assert "importing module 'quits' called sys.exit(0)" in one_line(proc)


# --------------------------------------------------------------------------------------------
# 13. a pool worker's stdout is not the sweep's


def test_a_process_sweep_worker_printing_leaves_stdout_empty(tmp_path):
    """(95cac65: a plugin's print and a write to descriptor 1 in a worker reached stdout.)"""
    (tmp_path / "loud.py").write_text(
        "import os\n\nimport numpy as np\nfrom pumactl.controllers.base import OuterLoopLaw\n\n\n"
        "class Loud(OuterLoopLaw):\n"
        "    def compute(self, e, de, dt, out):\n"
        "        print('PRINTED-IN-WORKER', flush=True)\n"
        "        os.write(1, b'FD1-IN-WORKER\\n')\n"
        "        np.multiply(100.0, e, out=out)\n"
        "        return out\n\n"
        "    def params(self):\n"
        "        return {}\n")
    code = ("from pumactl.sweep import RunSpec, run_sweep\n"
            "rows = run_sweep([RunSpec('loud:Loud', duration_s=0.002, hold_s=0.0)], 's.csv',"
            " backend='process', workers=1, progress=False)\n"
            "assert rows[0]['status'] == 'ok', rows\n")
    proc = fresh(tmp_path, code=code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    assert "PRINTED-IN-WORKER" in proc.stderr and "FD1-IN-WORKER" in proc.stderr


# --------------------------------------------------------------------------------------------
# 7. one rule for a gain on the command line and in a --params file


@pytest.mark.parametrize("value, code", [(0, 0), (-1, 2)])
def test_ki_zero_is_one_rule_for_the_flag_and_the_params_file(tmp_path, value, code):
    """(95cac65: --ki 0 ran, {"ki": 0} in a --params file was refused as out of range.)"""
    (tmp_path / "ki.json").write_text(json.dumps({"controller": "pid", "params": {"ki": value}}))
    by_flag = fresh(tmp_path, "simulate", "--controller", "pid", f"--ki={value}", *TINY,
                    "--json")
    by_file = fresh(tmp_path, "simulate", "--controller", "pid", "--params", "ki.json", *TINY,
                    "--json")
    assert by_flag.returncode == by_file.returncode == code, (by_flag.stderr, by_file.stderr)
    if code == 0:
        assert json.loads(by_flag.stdout)["params"] == json.loads(by_file.stdout)["params"]
        assert json.loads(by_file.stdout)["params"]["ki"] == [0.0] * 6
    else:
        assert one_line(by_flag).split("error: ")[1] == one_line(by_file).split("error: ")[1]


# --------------------------------------------------------------------------------------------
# 2. one writer per --out, for every command that writes


WRITERS = {
    "simulate": ["simulate", *TINY, "--out", "o"],
    "bench": ["bench", "--controllers", "pd", "--scenarios", "nominal", *TINY, "--out", "o"],
    "surface": ["surface", "--out", "o"],
    "reproduce": ["reproduce", *TINY, "--no-video", "--out", "o"],
    "sweep": ["sweep", "--controllers", "pd", "--payload", "0", "--disturbance", "0", *TINY,
              "--backend", "serial", "--out", "o"],
    "tune": ["tune", "--controller", "pd", "--trials", "2", *TINY, "--backend", "serial",
             "--out", "o"],
    "study": ["study", "--controllers", "pd,pid", "--trials", "2", "--test-size", "1", *TINY,
              "--backend", "serial", "--out", "o"],
    "perf": ["perf", "--quick", "--out", "o/perf.json"],
    "video": ["video", *TINY, "--width", "64", "--height", "48", "--out", "o/a.mp4"],
}


@pytest.mark.parametrize("command", list(WRITERS))
def test_a_second_writer_on_one_out_is_refused_before_any_work(tmp_path, command):
    """A first writer holds --out (here this test, holding the lock every writer takes):
    every writing command refuses on one line with exit 2 and writes nothing (95cac65:
    bench, surface, reproduce, perf and video ran and replaced the first one's files; study
    exited 1 when its first tune found its folder locked)."""
    from pumactl.io import locked_dir

    if command == "video":
        from pumactl import _gl

        try:
            _gl.ensure_gl_backend()
        except _gl.RenderError as exc:  # a machine without EGL or OSMesa
            pytest.skip(f"no OpenGL backend: {exc}")
    out = tmp_path / "o"
    out.mkdir()
    with locked_dir(out, "first writer"):
        proc = fresh(tmp_path, *WRITERS[command], timeout=600)
    assert proc.returncode == 2, proc.stderr
    line = one_line(proc)
    assert "is running in" in line and "choose another --out" in line
    assert list(out.iterdir()) == []


# --------------------------------------------------------------------------------------------
# 11. wording: a singular start says why


def test_a_move_from_a_singular_wrist_says_why(tmp_path):
    """(95cac65: "--to: Singular matrix".)"""
    proc = fresh(tmp_path, "simulate", "--q0", "0,0,0,0,0,0", "--to", "400,100,300", *TINY)
    assert proc.returncode == 2
    line = one_line(proc)
    assert "--to:" in line and "Jacobian is singular at q = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] deg" \
        in line and "wrist singularity (q5 = 0.0 deg)" in line


# --------------------------------------------------------------------------------------------
# 5, 9. Ctrl-C: exit 130 within seconds whatever a plugin does; one line, no traceback.
# The signal is delivered at a chosen point: the law sends it to its own process (or, as the
# terminal does, to every process of the command) from inside compute().

_CTRL_C = '''
import os
import signal
import sys
import time

import numpy as np
from pumactl.controllers.base import OuterLoopLaw


class _Base(OuterLoopLaw):
    def params(self):
        return {}


class Swallows(_Base):
    """Ctrl-C, then the law catches every KeyboardInterrupt and never returns."""
    def compute(self, e, de, dt, out):
        sent = False
        while True:
            try:
                if not sent:
                    sent = True
                    os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
            except BaseException:
                pass


class SwallowsOnce(_Base):
    """Ctrl-C, caught by the law, which then lets the run finish."""
    tunable = [("kp", 1.0, 1000.0)]

    def __init__(self, kp=100.0):
        self.kp = kp

    def compute(self, e, de, dt, out):
        if not getattr(self, "done", False):
            self.done = True
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(1.0)
            except KeyboardInterrupt:
                pass
        np.multiply(100.0, e, out=out)
        return out


class Twice(_Base):
    """Two Ctrl-C while the law catches every KeyboardInterrupt and never returns."""
    def compute(self, e, de, dt, out):
        sent = 0
        while True:
            try:
                if sent < 2:
                    sent += 1
                    if sent == 2:
                        with open("second.txt", "w") as fh:
                            fh.write(repr(time.time()))
                    os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)
            except BaseException:
                pass


class Terminal(_Base):
    """Ctrl-C at a pool worker waiting for work, then as a terminal sends it: to every process
    of the command (whose leader is the sweep), from the other worker."""
    def compute(self, e, de, dt, out):
        try:
            fd = os.open("sent", os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:  # the other worker: a plain run, then it waits for work
            if not os.path.exists("other.pid"):
                with open("other.pid.tmp", "w") as fh:
                    fh.write(str(os.getpid()))
                os.replace("other.pid.tmp", "other.pid")
            np.multiply(100.0, e, out=out)
            return out
        os.close(fd)
        end = time.monotonic() + 60
        while not os.path.exists("other.pid") and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(1.0)  # its run is done: it waits on the pool's queue
        with open("other.pid") as fh:
            os.kill(int(fh.read()), signal.SIGINT)
        time.sleep(1.5)  # long enough for a worker's traceback
        os.killpg(os.getpgid(0), signal.SIGINT)
        time.sleep(30)
        return out
'''


def _ctrl_c(tmp_path: Path, *argv: str, timeout_s: float = 120.0):
    """``python -m pumactl ARGV`` in a new session in ``tmp_path`` (holding ``ctrlc.py``): its
    exit code, stderr, the wall time to its end and the processes of its session left."""
    from conftest import kill_session, wait_gone

    (tmp_path / "ctrlc.py").write_text(_CTRL_C)
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    with open(tmp_path / "stderr.txt", "wb") as err:
        proc = subprocess.Popen([sys.executable, "-m", "pumactl", *argv], cwd=tmp_path,
                                env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                                stderr=err)
        try:
            proc.wait(timeout=timeout_s)
            ended = time.time()
            left = wait_gone(proc.pid, 10.0)
        finally:
            kill_session(proc.pid)
            proc.wait(timeout=10)
    return proc.returncode, (tmp_path / "stderr.txt").read_text(), ended, left


def _grace_s() -> float:
    from pumactl.cli import app

    return getattr(app, "INTERRUPT_GRACE_S", 5.0)


def test_ctrl_c_ends_the_command_even_if_the_law_swallows_it(tmp_path):
    """(95cac65: the law caught the KeyboardInterrupt and the command ran on for ever.)"""
    code, err, _, left = _ctrl_c(tmp_path, "simulate", "--controller", "ctrlc:Swallows", *TINY,
                                 timeout_s=60 + _grace_s())
    assert code == 130 and err.strip() == "pumactl simulate: interrupted", err
    assert left == []


def test_ctrl_c_a_law_caught_still_ends_the_command_with_130(tmp_path):
    """(95cac65: the run went on to exit 0 with no message.)"""
    code, err, _, _ = _ctrl_c(tmp_path, "simulate", "--controller", "ctrlc:SwallowsOnce", *TINY)
    assert code == 130 and err.strip() == "pumactl simulate: interrupted", err


@pytest.mark.parametrize("command", [
    ["tune", "--controller", "ctrlc:SwallowsOnce", "--trials", "2", "--sampler", "cmaes"],
    ["study", "--controllers", "pd,ctrlc:SwallowsOnce", "--trials", "2", "--test-size", "1"],
])
def test_ctrl_c_in_a_tune_or_a_study_ends_it_with_130(tmp_path, command):
    """(95cac65: a CMA-ES tune and a study SIGINTed went on to exit 0.)"""
    code, err, _, left = _ctrl_c(tmp_path, *command, *TINY, "--backend", "serial",
                                 "--out", "o")
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip()]
    assert code == 130 and lines[-1] == f"pumactl {command[0]}: interrupted", err
    assert "Traceback" not in err and left == []


def test_a_second_ctrl_c_stops_at_once(tmp_path):
    code, err, ended, _ = _ctrl_c(tmp_path, "simulate", "--controller", "ctrlc:Twice", *TINY)
    assert code == 130 and err.strip() == "pumactl simulate: interrupted", err
    second = float((tmp_path / "second.txt").read_text())
    assert ended - second < _grace_s() - 1.0  # not the watchdog: the second signal


def test_ctrl_c_in_a_process_sweep_is_one_line_without_worker_tracebacks(tmp_path):
    """(95cac65: each pool worker printed a KeyboardInterrupt traceback.)"""
    code, err, _, left = _ctrl_c(tmp_path, "sweep", "--controllers", "ctrlc:Terminal",
                                 "--payload", "0,1", "--disturbance", "0", *TINY,
                                 "--backend", "process", "--workers", "2", "--out", "o")
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("sweep [")]
    assert code == 130 and lines == ["pumactl sweep: interrupted"], err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert left == []


_WRAPPED_IMPORT = '''
import os
import signal
import time

try:  # as pybind11 does: an exception in a module's init becomes an ImportError
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.3)
except BaseException as exc:
    raise ImportError("initialization failed") from exc
'''

_IMPORT_DRIVER = '''
import sys

from pumactl import cli
from pumactl.cli import parser

real = parser.build_parser


def build_parser():
    import slow_ext  # noqa: F401  (Ctrl-C comes while it imports)
    return real()


parser.build_parser = build_parser
sys.exit(cli.main(["simulate", "--duration", "0.02", "--hold", "0"]))
'''


def test_ctrl_c_during_an_import_is_one_line_and_130(tmp_path):
    """(95cac65: raised inside the import, the KeyboardInterrupt became the extension's
    ImportError: exit 2, "error: initialization failed".)"""
    (tmp_path / "slow_ext.py").write_text(_WRAPPED_IMPORT)
    proc = fresh(tmp_path, code=_IMPORT_DRIVER, timeout=60)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip() == "pumactl simulate: interrupted"


_LOUD = '''
import os

import numpy as np
from pumactl.controllers.base import OuterLoopLaw


class Loud(OuterLoopLaw):
    def compute(self, e, de, dt, out):
        print("PRINTED-BY-LAW", flush=True)
        os.write(1, b"FD1-BY-LAW\\n")
        np.multiply(100.0, e, out=out)
        out += 20.0 * de
        return out

    def params(self):
        return {}
'''


@pytest.mark.parametrize("command", [
    ["simulate", "--controller", "loud:Loud"],
    ["sweep", "--controllers", "loud:Loud", "--payload", "0,1", "--disturbance", "0",
     "--backend", "process", "--workers", "2", "--out", "o"],
])
def test_json_stdout_is_one_document_whatever_a_law_writes(tmp_path, command):
    """(95cac65: a write to descriptor 1, and a print in a process-backend sweep worker,
    reached stdout under --json.)"""
    (tmp_path / "loud.py").write_text(_LOUD)
    proc = fresh(tmp_path, *command, *TINY, "--json")
    assert proc.returncode == 0, proc.stderr
    json.loads(proc.stdout)  # the whole of stdout is one JSON document
    assert "FD1-BY-LAW" in proc.stderr and "PRINTED-BY-LAW" in proc.stderr


def test_a_killed_pool_worker_leaves_no_leaked_semaphore_warning(tmp_path):
    """A SIGTERMed study kills its pool's workers (as here); 95cac65's workers held tqdm's
    multiprocessing lock, a named semaphore the resource tracker then reported as leaked."""
    (tmp_path / "jobs.py").write_text(
        "import time\n\n\ndef bar_then_wait(x):\n"
        "    from tqdm import tqdm\n\n"
        "    tqdm(total=1, disable=True).close()\n"
        "    open('started', 'w').close()\n"
        "    time.sleep(60)\n")
    code = ("import os, sys, time\n"
            "sys.path.insert(0, os.getcwd())\n"
            "from concurrent.futures import ProcessPoolExecutor\n"
            "import jobs\n"
            "from pumactl.sweep.backends import _kill_workers, pool_context, worker_init\n"
            "ex = ProcessPoolExecutor(1, mp_context=pool_context(None), "
            "initializer=worker_init, initargs=(os.getpid(),))\n"
            "ex.submit(jobs.bar_then_wait, 0)\n"
            "end = time.monotonic() + 60\n"
            "while not os.path.exists('started') and time.monotonic() < end:\n"
            "    time.sleep(0.05)\n"
            "_kill_workers(ex)\n"
            "ex.shutdown(wait=True, cancel_futures=True)\n")
    proc = fresh(tmp_path, code=code)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "started").exists()
    assert "leaked" not in proc.stderr and proc.stderr == "", proc.stderr


def test_a_pool_worker_given_ctrl_c_prints_nothing_and_waits_for_its_parent(tmp_path):
    """Ctrl-C reaches every process of the command; 95cac65's idle pool workers died of it
    with a KeyboardInterrupt traceback each. Now the parent alone handles it."""
    code = ("import os, signal, sys, time\n"
            "from concurrent.futures import ProcessPoolExecutor\n"
            "from pumactl.sweep.backends import pool_context, worker_init\n"
            "ex = ProcessPoolExecutor(1, mp_context=pool_context(None), "
            "initializer=worker_init, initargs=(os.getpid(),))\n"
            "pid = ex.submit(os.getpid).result()\n"
            "os.kill(pid, signal.SIGINT)\n"
            "time.sleep(1.5)\n"
            "assert [p.is_alive() for p in ex._processes.values()] == [True]\n"
            "assert ex.submit(os.getpid).result() == pid\n"
            "ex.shutdown(wait=True)\n")
    proc = fresh(tmp_path, code=code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""


def test_a_fifo_among_a_tunes_own_files_does_not_block_its_resume(tmp_path):
    """(A fresh process with a time limit: 95cac65 blocked reading tune_settings.json.)"""
    (tmp_path / "o").mkdir()
    _fifo(tmp_path / "o", "tune_settings.json")
    proc = fresh(tmp_path, "tune", "--controller", "pd", "--trials", "2", *TINY,
                 "--backend", "serial", "--out", "o", timeout=120)
    assert proc.returncode == 2
    assert "holds a tune with other settings" in one_line(proc)


def test_a_refused_sweep_leaves_no_files(tmp_path):
    """(95cac65: `sweep --fis garbage` left sweep.csv and sweep.json behind.)"""
    (tmp_path / "g.fis").write_text("garbage\n")
    proc = fresh(tmp_path, "sweep", "--controllers", "flc", "--fis", "g.fis", "--payload", "0",
                 "--disturbance", "0", *TINY, "--backend", "serial", "--out", "o")
    assert proc.returncode == 2
    assert "g.fis:1: is not a .fis file" in one_line(proc)
    assert not (tmp_path / "o").exists()
