"""SIGTERM at the two unlucky moments of a command: during an import, and while the sweep's
pool is starting a worker. Either way: exit 143 and the one line ``... terminated``, no
traceback on stderr (also not from a pool child), no process left (see also
tests/test_faults.py, which hits such moments only by chance).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from conftest import kill_session, wait_gone

from pumactl import cli
from pumactl.cli import EXIT_INTERRUPTED, EXIT_TERMINATED, Terminated


def run_driver(tmp_path: Path, files: dict[str, str], module: str, *args: str,
               timeout_s: float = 60.0) -> tuple[int, str, str, list[int]]:
    """Run ``python -m module *args`` in ``tmp_path`` (holding ``files``) in a new session; its
    exit code, stdout, stderr (a file: a pipe would stay open in a leaked child) and the
    processes of its session still alive 10 s after it ended."""
    for name, text in files.items():
        (tmp_path / name).write_text(textwrap.dedent(text), encoding="utf-8")
    with open(tmp_path / "stderr.txt", "wb") as err:
        proc = subprocess.Popen([sys.executable, "-m", module, *args], cwd=tmp_path,
                                start_new_session=True, stdout=subprocess.PIPE, stderr=err)
        try:
            out, _ = proc.communicate(timeout=timeout_s)
            left = wait_gone(proc.pid, 10.0)  # a pool child may still be starting
        finally:
            kill_session(proc.pid)
            proc.wait(timeout=10)
    return proc.returncode, out.decode(), (tmp_path / "stderr.txt").read_text(), left


# --------------------------------------------------------------------------------------------
# 1. during an import


SLOW_EXT = """
    # stands in for a C extension whose module init runs Python code (mujoco's pybind11
    # modules import others): pybind11 turns any exception raised meanwhile into
    # ImportError("initialization failed")
    import os
    import signal
    import time

    try:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.3)  # Python runs the SIGTERM handler here, inside the import
    except BaseException as exc:
        raise ImportError("initialization failed") from exc
"""

SWEEP_WITH_PATCHED_PARSER = """
    parser.build_parser = build_parser  # where cli.main looks it up
    sys.exit(cli.main(["sweep", "--controllers", "pd", "--payload-kg", "0",
                       "--disturbance-scale", "0", "--duration", "0.05", "--hold", "0",
                       "--backend", "serial", "--out", "out"]))
"""
"""The end of a driver that defines ``build_parser`` (what happens before the command's parser
is built): a tiny serial sweep through ``cli.main`` with it."""

IMPORT_DRIVER = """
    import sys
    import time

    from pumactl import cli
    from pumactl.cli import parser

    real = parser.build_parser


    def build_parser():
        try:  # an optional import, as libraries do: an ImportError is swallowed
            import slow_ext  # noqa: F401
        except ImportError:
            print("import failed", flush=True)
        else:
            print("imported", flush=True)
        time.sleep(10)  # the SIGTERM must still end the command, here
        return real()

""" + SWEEP_WITH_PATCHED_PARSER


def test_sigterm_during_an_import_waits_for_it_then_terminates(tmp_path):
    code, out, err, left = run_driver(
        tmp_path, {"slow_ext.py": SLOW_EXT, "driver.py": IMPORT_DRIVER}, "driver")
    assert out == "imported\n"  # the import was not broken by the SIGTERM ...
    assert (code, err) == (EXIT_TERMINATED, "pumactl sweep: terminated\n")  # ... nor lost
    assert left == []


@pytest.mark.parametrize("wrapper", [ImportError, RuntimeError, ValueError])
def test_a_sigterm_wrapped_by_an_extension_is_still_a_termination(
        monkeypatch, capsys, wrapper):
    def build_parser():
        try:
            raise Terminated()
        except Terminated as exc:  # what pybind11 does with an exception in a module init
            raise wrapper("initialization failed") from exc

    monkeypatch.setattr(cli.parser, "build_parser", build_parser)  # where main looks it up
    assert cli.main(["sweep", "--controllers", "pd"]) == EXIT_TERMINATED
    assert capsys.readouterr().err == "pumactl sweep: terminated\n"


# --------------------------------------------------------------------------------------------
# 2. while the pool starts a worker


POOL_DRIVER = """
    import os
    import signal
    import sys
    import time

    if __name__ == "__mp_main__":
        # this module re-run in each pool child (``prepare``) before the child unpickles
        # its queues: a worker slow to start, as on a loaded machine
        time.sleep(2.0)
    else:
        from multiprocessing import forkserver

        from pumactl import cli

        real = forkserver.read_signed
        sent = []


        def read_signed(fd):
            # the sweep has asked the forkserver for a worker and sent it its queues, and
            # waits for the worker's pid: SIGTERM now
            if not sent:
                sent.append(1)
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.5)  # Python runs the SIGTERM handler here
            return real(fd) if fd is not None else None


        if sys.argv[2] == "spawn":
            forkserver.read_signed = read_signed
        else:  # SIGTERM as the pool starts its manager thread (Thread.start waits for it)
            from concurrent.futures import process

            real_start = process._ExecutorManagerThread.start

            def start(self):
                read_signed(None)
                real_start(self)

            process._ExecutorManagerThread.start = start
        if sys.argv[1] == "cli":
            sys.exit(cli.main(["sweep", "--controllers", "pd,flc", "--payload-kg", "0,2",
                               "--disturbance-scale", "0", "--duration", "0.2", "--hold",
                               "0", "--backend", "process", "--workers", "2", "--out",
                               "out", "--json"]))
        from pumactl.sweep import grid, run_sweep  # SIGTERM: SweepTerminated, exit 143

        run_sweep(grid(["pd", "flc"], payload_kg=[0.0, 2.0], duration_s=0.2, hold_s=0.0),
                  "out.csv", backend="process", workers=2, progress=False)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forkserver, ps -eo sid")
@pytest.mark.parametrize("moment", ["spawn", "manager"])
@pytest.mark.parametrize("entry", ["cli", "run_sweep"])
def test_sigterm_while_the_pool_starts_a_worker_leaves_no_traceback(tmp_path, entry, moment):
    code, out, err, left = run_driver(tmp_path, {"pooldriver.py": POOL_DRIVER}, "pooldriver",
                                      entry, moment)
    # the child being started is the pool's, so the sweep kills it before it can fail on
    # the queues (semaphores) the sweep removes as it exits
    assert "Traceback" not in err, err
    assert code == EXIT_TERMINATED
    assert err == ("pumactl sweep: terminated\n" if entry == "cli" else "")
    assert left == []


# --------------------------------------------------------------------------------------------
# 3. inside a callback Python cannot raise from (a __del__ or a weakref's)


UNRAISABLE_DRIVER = """
    import os
    import signal
    import sys
    import time

    from pumactl import cli
    from pumactl.cli import parser

    real = parser.build_parser


    class Collected:
        def __del__(self):
            # the signal arrives while a finaliser runs: its handler's exception cannot be
            # raised here, so it reaches sys.unraisablehook, which sends it again
            os.kill(os.getpid(), getattr(signal, sys.argv[1]))
            for _ in range(1000):  # Python runs the handler at one of these bytecodes
                pass


    def build_parser():
        Collected()  # collected at once
        time.sleep(10)  # the redelivered signal must end the command, here
        return real()

""" + SWEEP_WITH_PATCHED_PARSER


@pytest.mark.parametrize("sig, code, line", [("SIGTERM", EXIT_TERMINATED, "terminated"),
                                             ("SIGINT", EXIT_INTERRUPTED, "interrupted")])
def test_a_signal_inside_a_finaliser_ends_the_command_without_a_traceback(
        tmp_path, sig, code, line):
    # the hook that sends it again must not itself run the handler: an exception raised in
    # sys.unraisablehook is printed as "Exception ignored in ..." with a traceback
    got, out, err, left = run_driver(tmp_path, {"unraisable.py": UNRAISABLE_DRIVER},
                                     "unraisable", sig)
    assert "Traceback" not in err, err
    assert (got, err) == (code, f"pumactl sweep: {line}\n")
    assert left == []
