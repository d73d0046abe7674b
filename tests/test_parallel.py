"""The README's test command runs on two pytest-xdist workers (``-n 2 --dist loadgroup``):
tests/conftest.py puts the tests that share a module's fixture in one group, so the fixture is
made once (not once per worker), and leaves a test's own ``xdist_group`` mark alone (the Ray
tests: one Ray at a time). Run here on a throw-away test directory with a copy of the
conftest, as tests/test_ci_skips.py does."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

CONFTEST = Path(__file__).parent / "conftest.py"

SAMPLE = '''
import os
from pathlib import Path

import pytest

LOG = Path(os.environ["PARALLEL_LOG"])


def note(what):
    with open(LOG, "a") as fh:
        fh.write(f"{what} {os.environ.get('PYTEST_XDIST_WORKER', 'main')}\\n")


@pytest.fixture(scope="module")
def expensive():
    note("made")
    return 42


@pytest.mark.parametrize("i", range(6))
def test_shares_the_module_fixture(expensive, i):
    note("shared")
    assert expensive == 42


@pytest.mark.parametrize("i", range(4))
@pytest.mark.xdist_group("ray")
def test_one_at_a_time(expensive, i):
    note("ray")


@pytest.mark.parametrize("i", range(12))
def test_on_its_own(i):
    note("alone")
'''


def _run(tmp_path: Path, *args: str) -> tuple[int, str, list[tuple[str, str]]]:
    shutil.copy(CONFTEST, tmp_path / "conftest.py")
    (tmp_path / "test_sample.py").write_text(SAMPLE)
    log = tmp_path / "log.txt"
    # not CI, and not this worker's PYTEST_XDIST_WORKER (when this suite runs under xdist)
    env = {k: v for k, v in os.environ.items() if k != "CI" and not k.startswith("PYTEST_")}
    env["PARALLEL_LOG"] = str(log)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-o", "addopts=", "-W", "error::pytest.PytestUnknownMarkWarning",
                           *args, str(tmp_path)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    lines = [tuple(ln.split()) for ln in log.read_text().splitlines()] if log.exists() else []
    return proc.returncode, proc.stdout + proc.stderr, lines


def _workers(lines, what: str) -> set[str]:
    return {w for kind, w in lines if kind == what}


def test_two_workers_make_a_module_fixture_once_and_keep_a_group_in_one_worker(tmp_path):
    pytest.importorskip("xdist")  # the test extra's pytest-xdist
    code, out, lines = _run(tmp_path, "-n", "2", "--dist", "loadgroup")
    assert code == 0 and "22 passed" in out, out
    # the six tests of the fixture ran in one worker, the "ray" group (its own mark kept) in
    # one worker: the fixture was made by those workers only, at most once each
    assert len(_workers(lines, "shared")) == 1 and len(_workers(lines, "ray")) == 1, lines
    made = [w for kind, w in lines if kind == "made"]
    assert set(made) == _workers(lines, "shared") | _workers(lines, "ray"), lines
    assert len(made) == len(set(made)), lines
    # both workers were used: the ungrouped tests went wherever a worker was free
    assert {w for _, w in lines} <= {"gw0", "gw1"} and len({w for _, w in lines}) == 2, lines


def test_without_xdist_the_same_tests_run_in_one_process(tmp_path):
    code, out, lines = _run(tmp_path, "-p", "no:xdist")
    assert code == 0 and "22 passed" in out, out  # the mark is declared: no warning-error
    assert {w for _, w in lines} == {"main"}
    assert [kind for kind, _ in lines].count("made") == 1
