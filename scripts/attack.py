"""Attack the ``pumactl`` command and count what happens (issue 12's before/after table).

    python scripts/attack.py                      # this checkout, 300 inputs, 8 faults
    PYTHONPATH=/path/to/old/checkout python scripts/attack.py --json before.json

Inputs are drawn by the Hypothesis strategies of ``tests/test_properties.py`` (seeded, so
every version gets the same inputs) and run in-process through ``pumactl.cli.main`` in a
fresh temporary folder each. An input is *handled cleanly* if it exits 0, 1 or 2 without a
traceback, a failure is one line on stderr (exit 1 only for a run that diverged) and no
file appears outside ``--out``; otherwise it is counted under *traceback*, *wrong exit code*
(any other exit 1, or a status other than 0/1/2) or *other* (several lines, or a file
outside ``--out``, e.g. ``MUJOCO_LOG.TXT``) or *hung* (still running after 60 s).

Faults are those of ``tests/test_faults.py``: a sweep (serial or process pool) is sent
SIGKILL or SIGTERM at a seeded random moment, then resumed. It *survived* if no process of
it is alive 5 s later and the resumed table equals an uninterrupted run's (ignoring order
and wall times); *data lost* counts runs missing, duplicated or different after the resume.

*Cases* (issue 21) are scripted attacks, each ``python -m pumactl`` in a fresh process and a
fresh folder (under ``prlimit --as=6e9``, stopped after 30 s): data files that name code
(``{"controller": "evilmod:X"}``), symbolic links and non-regular files (FIFOs, devices,
directories, damaged replays) where pumactl reads or appends, concurrent ``--overwrite`` on a
folder in use, ``--json`` under plugins that print and report NaN, exit-code classes (a law
that fails is exit 1, bad input 2, Ctrl-C while loading 130, ``--out`` through a file 2 on
every command, an ASCII stdout, a bogus ``MUJOCO_GL``), values that must be refused. Each is
*clean* when it exits with the status a correct pumactl gives, with one error line, leaves
every file outside its ``--out`` as it was, and passes its own check (no code ran, the
first tune's folder is whole, strict JSON); otherwise its first defect is counted.

    python scripts/attack.py --cases only         # the cases alone (about 2 minutes)

Run it under a memory limit (``ulimit -v 8000000``) when attacking a version that does not
check run lengths: a huge ``--duration`` there allocates until the machine runs out.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def load_properties():
    import importlib.util

    spec = importlib.util.spec_from_file_location("attack_props",
                                                  ROOT / "tests" / "test_properties.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def classify(tmp: Path, argv: list[str], code: int, out: str, err: str,
             out_dir: str | None) -> str:
    if "Traceback" in out or "Traceback" in err:
        return "traceback"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if not ln.startswith("pumactl: warning: ")
              and not ln.startswith("pumactl sweep: drawing")]
    if code not in (0, 1, 2):
        return "wrong_exit"
    if code == 1 and not any("SimulationDiverged" in ln for ln in errors):
        return "wrong_exit"
    if code != 0 and (len(errors) != 1 or not errors[0].startswith("pumactl")):
        return "other"
    allowed = (tmp / out_dir).resolve() if out_dir else None
    for p in tmp.rglob("*"):
        if p.is_file() and (allowed is None or allowed not in p.resolve().parents):
            return "other"
    return "clean"


INPUT_TIMEOUT_S = 60
"""An input still running after this is stopped and counted as *hung* [s]."""


class _TooLong(BaseException):
    pass


def _too_long(signum: int, frame: object) -> None:
    raise _TooLong()


def run_inputs(n_simulate: int, n_sweep: int) -> dict:
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import strategies as st

    props = load_properties()
    from pumactl.cli import main

    counts = {"tried": 0, "clean": 0, "traceback": 0, "wrong_exit": 0, "other": 0, "hung": 0}
    examples: dict[str, list] = {"traceback": [], "wrong_exit": [], "other": [], "hung": []}

    def one(argv: list[str], out_dir: str | None) -> None:
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            o, e = io.StringIO(), io.StringIO()
            old = os.getcwd()
            os.chdir(tmp)
            try:
                with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
                    previous = signal.signal(signal.SIGALRM, _too_long)
                    signal.alarm(INPUT_TIMEOUT_S)
                    try:
                        code = main(argv)
                    except _TooLong:
                        code = None
                    except SystemExit as exc:
                        code = exc.code if isinstance(exc.code, int) else 1
                    except BaseException as exc:  # noqa: BLE001  (an escaped exception)
                        code = -1
                        e.write(f"Traceback (escaped): {type(exc).__name__}: {exc}\n")
                    finally:
                        signal.alarm(0)
                        signal.signal(signal.SIGALRM, previous)
            finally:
                os.chdir(old)
            kind = "hung" if code is None else classify(tmp, argv, code, o.getvalue(),
                                                        e.getvalue(), out_dir)
        counts["tried"] += 1
        counts[kind] += 1
        if kind != "clean" and len(examples[kind]) < 5:
            examples[kind].append({"argv": argv, "exit": code,
                                   "stderr": e.getvalue().strip()[-300:]})

    common = {"deadline": None, "derandomize": True, "database": None,
              "phases": [Phase.generate], "suppress_health_check": list(HealthCheck)}

    @settings(max_examples=n_simulate, **common)
    @given(argv=props.SIMULATE, out=st.sampled_from([None, "o", "o/p"]), j=st.booleans())
    def simulate_inputs(argv, out, j):
        argv = ["simulate", *argv, *(["--out", out] if out else []), *(["--json"] if j else [])]
        if "--duration" not in " ".join(argv):
            argv += ["--duration", "0.02", "--hold", "0"]
        one(argv, out)

    @settings(max_examples=n_sweep, **common)
    @given(argv=props.SWEEP)
    def sweep_inputs(argv):
        argv = ["sweep", *argv, "--out", "o", "--json"]
        if not any(a.startswith("--backend") for a in argv):
            argv.append("--backend=serial")
        if not any(a.startswith("--duration") for a in argv):
            argv += ["--duration", "0.02", "--hold", "0"]
        for axis in ("--payload-kg", "--disturbance-scale"):
            if not any(a.startswith(axis) for a in argv):
                argv.append(f"{axis}=0")
        one(argv, "o")

    simulate_inputs()
    sweep_inputs()
    return {"counts": counts, "examples": examples}


SWEEP_ARGS = ["sweep", "--controllers", "pd,flc", "--payload-kg", "0,2,4,6,8,10",
              "--disturbance-scale", "0,0.1", "--duration", "0.3", "--hold", "0",
              "--workers", "2", "--json"]


def session_pids(sid: int) -> list[int]:
    out = subprocess.run(["ps", "-eo", "pid=,sid="], capture_output=True, text=True).stdout
    return [int(p) for p, s in (ln.split() for ln in out.splitlines()) if int(s) == sid]


def table(path: Path) -> tuple[dict, int]:
    """({key: row without wall_s}, number of data lines) of a sweep.csv."""
    import csv

    with open(path, newline="", encoding="utf-8", errors="replace") as fh:
        rows = list(csv.DictReader(fh))
    return ({r["key"]: {k: v for k, v in r.items() if k != "wall_s"} for r in rows},
            len(rows))


def run_faults(n_per_case: int) -> dict:
    env = dict(os.environ)
    counts = {"tried": 0, "survived": 0, "orphans": 0, "data_lost_runs": 0, "resume_failed": 0}
    with tempfile.TemporaryDirectory() as d:
        ref = Path(d) / "ref"
        subprocess.run([sys.executable, "-m", "pumactl", *SWEEP_ARGS, "--backend", "serial",
                        "--out", str(ref)], check=True, capture_output=True, env=env)
        expected, _ = table(ref / "sweep.csv")
        for backend in ("serial", "process"):
            for sig in (signal.SIGKILL, signal.SIGTERM):
                for seed in range(1, n_per_case + 1):
                    out = Path(d) / f"{backend}-{sig.name}-{seed}"
                    moment = random.Random(f"{backend}{sig}{seed}").uniform(0.3, 4.0)
                    with open(Path(d) / "err.txt", "wb") as err:
                        proc = subprocess.Popen(
                            [sys.executable, "-m", "pumactl", *SWEEP_ARGS, "--backend",
                             backend, "--out", str(out)], cwd=d, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=err, env=env)
                        time.sleep(moment)
                        os.kill(proc.pid, sig)
                        proc.wait(timeout=60)
                        end = time.monotonic() + 5.0
                        while session_pids(proc.pid) and time.monotonic() < end:
                            time.sleep(0.1)
                        left = session_pids(proc.pid)
                        for pid in left:
                            with contextlib.suppress(ProcessLookupError):
                                os.kill(pid, signal.SIGKILL)
                    resume = subprocess.run(
                        [sys.executable, "-m", "pumactl", *SWEEP_ARGS, "--backend", backend,
                         "--out", str(out), "--overwrite"], capture_output=True, env=env,
                        cwd=d)
                    if resume.returncode != 0:  # e.g. no --overwrite in that version
                        resume = subprocess.run(
                            [sys.executable, "-m", "pumactl", *SWEEP_ARGS, "--backend",
                             backend, "--out", str(out)], capture_output=True, env=env, cwd=d)
                    got, lines = table(out / "sweep.csv") if (out / "sweep.csv").exists() \
                        else ({}, 0)
                    lost = sum(1 for k, v in expected.items() if got.get(k) != v) \
                        + (lines - len(got))
                    counts["tried"] += 1
                    counts["orphans"] += bool(left)
                    counts["resume_failed"] += resume.returncode != 0
                    counts["data_lost_runs"] += lost
                    counts["survived"] += not left and lost == 0 and resume.returncode == 0
    return counts


# --------------------------------------------------------------------------------------------
# scripted cases (issue 21): data files that name code, symlinks, concurrent --overwrite,
# non-regular files, --json validity under plugins, exit-code classes. Each runs
# `python -m pumactl` in a fresh process in a fresh folder (a plugin or an environment
# variable must not leak from one case into the next).

CASE_TIMEOUT_S = 30
"""A case still running after this is stopped and counted as *hung* [s]."""

TINY = ["--duration", "0.02", "--hold", "0"]
SWEEP_TINY = ["--payload-kg", "0,2", "--disturbance-scale", "0", *TINY, "--backend", "serial"]

LAWS = (ROOT / "tests" / "data" / "attack_laws.py").read_text()
"""Misbehaving user laws (a module copied into the case's folder as ``laws.py``)."""

EVIL = "open('CODE_RAN', 'w').write('imported')\nprint('evil module ran')\n"


class Case:
    """One scripted attack: files to lay out, a command, what must hold afterwards.

    Attributes:
        name: what it tries.
        klass: its class in the report.
        argv: the command's arguments (after ``pumactl``).
        exit: the exit status a correct pumactl gives.
        out: the folder the command may write to (everything else must stay as it was).
        setup: ``setup(folder)`` lays out files before the run.
        check: ``check(folder, proc)`` -> a defect kind or ``None`` (after the generic checks).
        env: environment changes.
        strict_json: stdout must be one strict JSON document (RFC 8259).
        run: replaces the single command (``run(folder, env) -> CompletedProcess``).
        timeout: seconds before the case counts as hung.
    """

    def __init__(self, name, klass, argv=(), *, exit=0, out=None, setup=None, check=None,
                 env=None, strict_json=False, run=None, timeout=CASE_TIMEOUT_S):
        self.name, self.klass, self.argv, self.exit, self.out = name, klass, list(argv), exit, out
        self.timeout = timeout
        self.setup, self.check, self.env = setup, check, env or {}
        self.strict_json, self.run = strict_json, run


def _write(rel, text):
    def setup(d):
        p = d / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return setup


def _both(*setups):
    def setup(d):
        for s in setups:
            s(d)
    return setup


def _link(rel, target):
    def setup(d):
        p = d / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        os.symlink(target, p)
    return setup


def _fifo(rel):
    def setup(d):
        p = d / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        os.mkfifo(p)
    return setup


def _examples(d):
    import shutil

    shutil.copytree(ROOT / "examples", d / "examples")


def _no_code_ran(d, proc):
    return "code_ran" if (d / "CODE_RAN").exists() or "evil module ran" in proc.stdout \
        or "Beautiful is better" in proc.stdout else None


def _victim_intact(d, proc):
    return "outside_out" if (d / "victim.txt").read_text() != "precious\n" else None


def _strict(text):
    def refuse(name):
        raise ValueError(f"{name} is not JSON")
    json.loads(text, parse_constant=refuse)


def _table_whole(d, proc):
    lines = (d / "b" / "results.md").read_text().splitlines()
    import re

    ok = len(lines) == 4 and all(len(re.split(r"(?<!\\)\|", ln)) == 10 for ln in lines)
    return None if ok else "lost_or_wrong"


BAD_ROW_CSV = "not,a,row\n"


def _sweep_with_bad_line(d):
    """A finished 1-run sweep table plus a damaged line (moved to .rejected on resume)."""
    subprocess.run([sys.executable, "-m", "pumactl", "sweep", "--controllers", "pd",
                    "--payload-kg", "0", "--disturbance-scale", "0", *TINY, "--backend",
                    "serial", "--out", "o"], cwd=d, env=_env({}), capture_output=True,
                   check=True)
    with open(d / "o" / "sweep.csv", "a") as fh:
        fh.write(BAD_ROW_CSV)


def _evil_row(d):
    """A sweep table whose one row names a law module in the current folder."""
    from pumactl.sweep import COLUMNS

    row = ["evilmod:X" if c == "controller" else "0" for c in COLUMNS]
    _write("o/sweep.csv", ",".join(COLUMNS) + "\n" + ",".join(row) + "\n")(d)


def _env(extra):
    env = dict(os.environ)  # PYTHONPATH (an old checkout to attack) is kept
    env.update(extra)
    return env


def _concurrent_tune(d, env):
    """``tune --seed 0 --out t`` running; ``tune --seed 1 --overwrite --out t`` meanwhile."""
    base = ["tune", "--controller", "pd", "--trials", "6", "--batch", "1", "--duration", "0.3",
            "--hold", "0", "--scenarios", "nominal", "--backend", "serial", "--out", "t"]
    first = subprocess.Popen([sys.executable, "-m", "pumactl", *base, "--seed", "0"], cwd=d,
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    end = time.monotonic() + 20
    while not (d / "t" / "runs.csv").exists() and time.monotonic() < end \
            and first.poll() is None:
        time.sleep(0.05)
    second = subprocess.run([sys.executable, "-m", "pumactl", *base, "--seed", "1",
                             "--overwrite"], cwd=d, env=env, capture_output=True, text=True,
                            timeout=CASE_TIMEOUT_S)
    out, err = first.communicate(timeout=120)
    (d / "first.txt").write_text(f"{first.returncode}\n{err}")
    return second


def _first_tune_whole(d, proc):
    code = int((d / "first.txt").read_text().split("\n", 1)[0])
    ok = code == 0 and all((d / "t" / n).exists() for n in ("study.log", "runs.csv",
                                                            "best_params.json"))
    if ok:  # the folder is the first tune's: its settings, not the second's
        ok = json.loads((d / "t" / "tune_settings.json").read_text()).get("seed") == 0
    return None if ok else "lost_or_wrong"


def _concurrent_sweep(d, env):
    argv = ["sweep", "--controllers", "pd,pid,flc", "--payload-kg", "0,2,4,6",
            "--disturbance-scale", "0,0.1", "--duration", "0.5", "--hold", "0", "--backend",
            "serial", "--out", "o"]
    first = subprocess.Popen([sys.executable, "-m", "pumactl", *argv], cwd=d, env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 20
    while not (d / "o" / "sweep.csv").exists() and time.monotonic() < end:
        time.sleep(0.05)
    try:
        return subprocess.run([sys.executable, "-m", "pumactl", *argv, "--overwrite"], cwd=d,
                              env=env, capture_output=True, text=True, timeout=CASE_TIMEOUT_S)
    finally:
        first.wait(timeout=120)


INTERRUPT_ON_IMPORT = """
import sys
class Interrupt:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy":
            raise KeyboardInterrupt
sys.meta_path.insert(0, Interrupt())
from pumactl.cli import main
sys.exit(main(["simulate", "--duration", "0.02", "--hold", "0"]))
"""


def _ctrl_c_early(d, env):
    return subprocess.run([sys.executable, "-c", INTERRUPT_ON_IMPORT], cwd=d, env=env,
                          capture_output=True, text=True, timeout=CASE_TIMEOUT_S)


def _nan_replay(d):
    import numpy as np

    from pumactl.simulate import simulate

    simulate("pd", duration_s=0.05, hold_s=0.0).save_npz(d / "good.npz")
    with np.load(d / "good.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    q = arrays["q"].copy()
    q[2] = np.nan
    np.savez(d / "nan.npz", **{**arrays, "q": q})
    np.savez(d / "shape.npz", **{**arrays, "q": arrays["q"][:, :3]})
    (d / "good.npz").unlink()


def cases() -> list[Case]:
    laws = _write("laws.py", LAWS)
    hw = "hw.json"
    c = [
        # data files that name code
        Case("params file naming evilmod:X", "data names code",
             ["simulate", "--controller", "pd", "--params", "p.json", *TINY], exit=2,
             setup=_both(_write("evilmod.py", EVIL),
                         _write("p.json", '{"controller": "evilmod:X", "params": {}}')),
             check=_no_code_ran),
        Case("params file naming this:X", "data names code",
             ["simulate", "--params", "p.json", *TINY], exit=2,
             setup=_write("p.json", '{"controller": "this:X", "params": {}}'),
             check=_no_code_ran),
        Case("sweep.csv row naming evilmod:X", "data names code",
             ["sweep", "--controllers", "pd", *SWEEP_TINY, "--out", "o"], exit=0, out="o",
             setup=_both(_write("evilmod.py", EVIL), _evil_row), check=_no_code_ran),
        # symbolic links in --out
        Case("sweep.csv is a link out of --out", "symlinks",
             ["sweep", "--controllers", "pd", *SWEEP_TINY, "--out", "o"], exit=2, out="o",
             setup=_both(_write("victim.txt", ""), _link("o/sweep.csv", "../victim.txt"))),
        Case("sweep.csv.rejected is a link out of --out", "symlinks",
             ["sweep", "--controllers", "pd", "--payload-kg", "0", "--disturbance-scale", "0",
              *TINY, "--backend", "serial", "--out", "o", "--overwrite"], exit=2, out="o",
             setup=_both(_write("victim.txt", "precious\n"), _sweep_with_bad_line,
                         _link("o/sweep.csv.rejected", "../victim.txt")),
             check=_victim_intact),
        Case("a heat map is a link out of --out (--overwrite)", "symlinks",
             ["sweep", "--controllers", "pd", *SWEEP_TINY, "--out", "o", "--overwrite"],
             exit=0, out="o",
             setup=_both(_write("victim.txt", "precious\n"), _link(
                 "o/heatmap_rms_error_rad_payload_kg_disturbance_scale_pd.png",
                 "../victim.txt")), check=_victim_intact),
        Case("run.csv is a link out of --out (--overwrite)", "symlinks",
             ["simulate", *TINY, "--out", "o", "--overwrite"], exit=0, out="o",
             setup=_both(_write("victim.txt", "precious\n"), _link("o/run.csv",
                                                                   "../victim.txt")),
             check=_victim_intact),
        # concurrent runs on one folder
        Case("tune --overwrite while a tune runs in the folder", "concurrent --overwrite",
             exit=2, out="t", run=_concurrent_tune, check=_first_tune_whole),
        Case("a second sweep --overwrite on a running sweep's folder",
             "concurrent --overwrite", exit=2, out="o", run=_concurrent_sweep),
        # non-regular files
        Case("--params is a FIFO", "non-regular files",
             ["simulate", "--params", "p.json", *TINY], exit=2, setup=_fifo("p.json")),
        Case("--hardware is a FIFO", "non-regular files",
             ["simulate", "--hardware", "hw.json", *TINY], exit=2, setup=_fifo("hw.json")),
        Case("--params /dev/zero", "non-regular files",
             ["simulate", "--params", "/dev/zero", *TINY], exit=2),
        Case("--params is a directory", "non-regular files",
             ["simulate", "--params", "d.json", *TINY], exit=2,
             setup=lambda d: (d / "d.json").mkdir()),
        Case("sweep.csv is a FIFO", "non-regular files",
             ["sweep", "--controllers", "pd", *SWEEP_TINY, "--out", "o"], exit=2, out="o",
             setup=_fifo("o/sweep.csv")),
        Case("sweep.csv is a directory", "non-regular files",
             ["sweep", "--controllers", "pd", *SWEEP_TINY, "--out", "o"], exit=2, out="o",
             setup=lambda d: (d / "o" / "sweep.csv").mkdir(parents=True)),
        Case("replay with NaN angles", "non-regular files",
             ["view", "--replay", "nan.npz", "--once"], exit=2, setup=_nan_replay),
        Case("replay with wrong shapes", "non-regular files",
             ["view", "--replay", "shape.npz", "--once"], exit=2, setup=_nan_replay,
             check=lambda d, p: None if "must have shape" in p.stderr else "other"),
        # --json under plugins
        Case("simulate --json with a printing plugin and a NaN parameter", "--json",
             ["simulate", "--controller", "laws:Chatty", *TINY, "--json"], setup=laws,
             strict_json=True),
        Case("simulate --controller fpid --ki 0 --json", "--json",
             ["simulate", "--controller", "fpid", "--ki", "0", *TINY, "--json"],
             strict_json=True),
        Case("bench --json with a printing plugin", "--json",
             ["bench", "--controllers", "pd,laws:Chatty", "--scenarios", "nominal", *TINY,
              "--out", "b", "--json"], out="b", setup=laws, strict_json=True),
        Case("sweep --json with a printing plugin", "--json",
             ["sweep", "--controllers", "laws:Chatty", *SWEEP_TINY, "--out", "o", "--json"],
             out="o", setup=laws, strict_json=True),
        Case("bench with a plugin label holding a newline and a pipe", "--json",
             ["bench", "--controllers", "pd,laws:Chatty", "--scenarios", "nominal", *TINY,
              "--out", "b"], out="b", setup=laws, check=_table_whole),
        # plugins in a fresh process
        Case("sweep with a plugin, fresh process", "exit codes",
             ["sweep", "--controllers", "pd,examples.my_pd:MyPD", *SWEEP_TINY, "--out", "o"],
             out="o", setup=_examples),
        Case("sweep --random with a plugin, fresh process", "exit codes",
             ["sweep", "--controllers", "pd,examples.my_pd:MyPD", *SWEEP_TINY, "--random",
              "2", "--out", "o"], out="o", setup=_examples),
        # exit-code classes
        Case("a law raising ValueError", "exit codes",
             ["simulate", "--controller", "laws:Raises", *TINY], exit=1, setup=laws),
        Case("a law writing a wrong-shaped u", "exit codes",
             ["simulate", "--controller", "laws:WrongShape", *TINY], exit=1, setup=laws),
        Case("--params nested 100 000 deep", "exit codes",
             ["simulate", "--params", "p.json", *TINY], exit=2,
             setup=_write("p.json", "[" * 100_000 + "]" * 100_000)),
        Case("PYTHONIOENCODING=ascii", "exit codes", ["simulate", *TINY],
             env={"PYTHONIOENCODING": "ascii"},
             check=lambda d, p: None if "RMS error" in p.stdout else "lost_or_wrong"),
        Case("MUJOCO_GL=bogus on a command without OpenGL", "exit codes", ["simulate", *TINY],
             env={"MUJOCO_GL": "bogus"}),
        Case("Ctrl-C while the command loads", "exit codes", exit=130, run=_ctrl_c_early),
    ]
    through = {"simulate": [*TINY], "bench": ["--controllers", "pd", "--scenarios", "nominal",
                                              *TINY],
               "sweep": ["--controllers", "pd", *SWEEP_TINY],
               "tune": ["--controller", "pd", "--trials", "1", *TINY], "surface": [],
               "study": ["--quick", *TINY]}
    for cmd, argv in through.items():
        c.append(Case(f"{cmd} --out through a regular file", "exit codes",
                      [cmd, *argv, "--out", "f/sub"], exit=2, setup=_write("f", "a file\n")))
    c += [
        Case("video --out through a regular file", "exit codes",
             ["video", *TINY, "--out", "f/v.mp4"], exit=2, setup=_write("f", "a file\n")),
        Case("perf --out through a regular file", "exit codes",
             ["perf", "--quick", "--out", "f/p.json"], exit=2, setup=_write("f", "a file\n")),
        # accepted, should be refused
        Case('{"kp": true}', "refused values", ["simulate", "--params", "p.json", *TINY],
             exit=2, setup=_write("p.json", '{"kp": true}')),
        Case('{"kp": "100"}', "refused values", ["simulate", "--params", "p.json", *TINY],
             exit=2, setup=_write("p.json", '{"kp": "100"}')),
        Case("torque_limit_nm: true", "refused values",
             ["simulate", "--hardware", hw, *TINY], exit=2,
             setup=_write(hw, '{"torque_limit_nm": true}')),
        Case("delay_periods: 1e20", "refused values", ["simulate", "--hardware", hw, *TINY],
             exit=2, setup=_write(hw, '{"delay_periods": 1e20}')),
        Case("delay_periods: 1e12", "refused values", ["simulate", "--hardware", hw, *TINY],
             exit=2, setup=_write(hw, '{"delay_periods": 1e12}')),
        Case("delay_periods longer than the run", "refused values",
             ["simulate", "--hardware", hw, *TINY], exit=2,
             setup=_write(hw, '{"delay_periods": 100000}')),
        Case("encoder_counts_per_rev: 1e308", "refused values",
             ["simulate", "--hardware", hw, *TINY], exit=2,
             setup=_write(hw, '{"encoder_counts_per_rev": 1e308}')),
        Case("--control-every 600 on a 600-step run", "refused values",
             ["simulate", "--duration", "0.6", "--hold", "0", "--control-every", "600"],
             exit=2),
        Case("a 250-byte --out file name", "exit codes",
             ["perf", "--quick", "--out", "p" * 245 + ".json"], exit=0, timeout=180,
             out="p" * 245 + ".json",
             check=lambda d, p: None if (d / ("p" * 245 + ".json")).is_file() else
             "lost_or_wrong"),
    ]
    return c


def _tree(d: Path) -> dict[str, bytes | None]:
    out = {}
    for p in sorted(d.rglob("*")):
        rel = str(p.relative_to(d))
        if p.is_symlink() or not p.is_file():
            out[rel] = None
        else:
            try:
                out[rel] = p.read_bytes() if p.stat().st_size < 2**20 else b"big"
            except OSError:
                out[rel] = None
    return out


def run_case(case: Case) -> tuple[str, str]:
    """(kind, detail): ``clean`` or the first defect found."""
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        env = _env(case.env)
        if case.setup is not None:
            case.setup(d)
        before = _tree(d)
        try:
            if case.run is not None:
                proc = case.run(d, env)
            else:
                proc = subprocess.run(
                    ["prlimit", "--as=6000000000", sys.executable, "-m", "pumactl",
                     *case.argv], cwd=d, env=env, capture_output=True, text=True,
                    timeout=case.timeout)
        except subprocess.TimeoutExpired:
            return "hung", f"still running after {case.timeout} s"
        err = proc.stderr
        if "Traceback" in err or "Traceback" in proc.stdout:
            return "traceback", err.strip().splitlines()[-1][:200] if err.strip() else ""
        # what matters most first: a file changed outside --out (whatever the exit)
        after = _tree(d)
        allowed = (case.out,) if case.out else ()
        for rel, data in after.items():
            inside = any(rel == a or rel.startswith(a + "/") for a in allowed)
            if not inside and before.get(rel, b"\0new") != data and rel != "first.txt" \
                    and rel != "CODE_RAN":
                return "outside_out", f"{rel} written outside --out"
        if case.check is not None:
            kind = case.check(d, proc)
            if kind:
                return kind, "check failed"
        if proc.returncode != case.exit:
            last = err.strip().splitlines()[-1][:200] if err.strip() else ""
            return "wrong_exit", f"exit {proc.returncode}, expected {case.exit}: {last}"
        lines = [ln for ln in err.splitlines() if ln.startswith("pumactl")
                 and not ln.startswith("pumactl: warning: ")]
        if case.exit != 0 and len(lines) != 1:
            return "other", f"not one error line: {err.strip()[-200:]}"
        if case.strict_json:
            try:
                _strict(proc.stdout)
            except ValueError as exc:
                return "invalid_json", str(exc)[:200]
        return "clean", ""


def run_cases(only: str | None = None) -> dict:
    kinds = ("clean", "traceback", "wrong_exit", "outside_out", "lost_or_wrong", "code_ran",
             "invalid_json", "hung", "other")
    counts = {"tried": 0, **{k: 0 for k in kinds}}
    by_class: dict[str, dict[str, int]] = {}
    results = []
    for case in cases():
        if only and only not in case.name:
            continue
        kind, detail = run_case(case)
        counts["tried"] += 1
        counts[kind] += 1
        cls = by_class.setdefault(case.klass, {"tried": 0, "defects": 0})
        cls["tried"] += 1
        cls["defects"] += kind != "clean"
        results.append({"case": case.name, "class": case.klass, "result": kind,
                        "detail": detail})
        print(f"  {kind:13s} {case.name}" + (f" ({detail})" if detail else ""),
              file=sys.stderr, flush=True)
    return {"counts": counts, "by_class": by_class, "results": results}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--simulate", type=int, default=200, help="simulate inputs (default 200)")
    ap.add_argument("--sweep", type=int, default=100, help="sweep inputs (default 100)")
    ap.add_argument("--faults", type=int, default=2,
                    help="faults per backend x signal (default 2: 8 in all)")
    ap.add_argument("--cases", choices=["on", "off", "only"], default="on",
                    help="the scripted cases of issue 21 (default on; only: nothing else)")
    ap.add_argument("--case", metavar="TEXT", help="run only the cases whose name has TEXT")
    ap.add_argument("--json", type=Path, help="also write the report here")
    args = ap.parse_args()
    import pumactl

    report: dict = {"pumactl": str(Path(pumactl.__file__).parent)}
    if args.cases != "only":
        report["inputs"] = run_inputs(args.simulate, args.sweep)
        report["faults"] = run_faults(args.faults)
        c, f = report["inputs"]["counts"], report["faults"]
        print(f"inputs tried {c['tried']} / handled cleanly {c['clean']} / tracebacks "
              f"{c['traceback']} / wrong exit code {c['wrong_exit']} / other {c['other']} / "
              f"hung > {INPUT_TIMEOUT_S} s {c['hung']}")
        print(f"faults tried {f['tried']} / survived {f['survived']} / data lost "
              f"{f['data_lost_runs']} runs / orphaned {f['orphans']} / resume failed "
              f"{f['resume_failed']}")
    if args.cases != "off":
        report["cases"] = run_cases(args.case)
        k = report["cases"]["counts"]
        print(f"cases tried {k['tried']} / clean {k['clean']} / defects "
              f"{k['tried'] - k['clean']}: tracebacks {k['traceback']} / wrong exit code "
              f"{k['wrong_exit']} / written outside --out {k['outside_out']} / lost or wrong "
              f"results {k['lost_or_wrong']} / code ran from data {k['code_ran']} / invalid "
              f"--json {k['invalid_json']} / hung > {CASE_TIMEOUT_S} s {k['hung']} / other "
              f"{k['other']}")
        for klass, n in report["cases"]["by_class"].items():
            print(f"  {klass}: {n['tried']} tried, {n['defects']} with defects")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
