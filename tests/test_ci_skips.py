"""The no-silent-skips rule of tests/conftest.py, run on a throw-away test directory."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

CONFTEST = Path(__file__).parent / "conftest.py"

SAMPLE = '''
import pytest

def test_passes():
    pass

def test_skips():
    pytest.skip("no widget here")

@pytest.mark.skipif(True, reason="marked off")
def test_marked():
    pass

@pytest.mark.xfail(reason="a known bug, not a skip")
def test_xfails():
    assert False
'''


def _run(tmp_path: Path, ci: str | None, module_skip: bool = False, workers: int = 0):
    """pytest on the sample in ``tmp_path``, in ``workers`` pytest-xdist workers (0: none)."""
    if workers:
        pytest.importorskip("xdist")  # the test extra's pytest-xdist
    shutil.copy(CONFTEST, tmp_path / "conftest.py")
    (tmp_path / "test_sample.py").write_text(SAMPLE)
    if module_skip:
        (tmp_path / "test_gone.py").write_text(
            "import pytest\npytest.skip('no OpenGL backend', allow_module_level=True)\n")
    env = {k: v for k, v in os.environ.items() if k != "CI" and not k.startswith("PYTEST_")}
    if ci is not None:
        env["CI"] = ci
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-o", "addopts=", *(["-n", str(workers)] if workers else []),
                           str(tmp_path)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stdout


# pytest-xdist (the README's -n 2): the workers make the reports, the controller counts them
XDIST = [0, pytest.param(2, id="xdist")]


@pytest.mark.parametrize("workers", XDIST)
def test_outside_ci_skips_are_allowed_and_counted(tmp_path, workers):
    code, out = _run(tmp_path, None, workers=workers)
    assert code == 0, out
    assert "skipped tests: 2 (not CI: allowed)" in out
    assert "no widget here" in out and "marked off" in out
    assert "1 passed, 2 skipped, 1 xfailed" in out


@pytest.mark.parametrize("value,workers", [("true", 0), ("1", 0), ("true", 2)])
def test_under_ci_a_skip_is_a_failure_naming_its_reason(tmp_path, value, workers):
    code, out = _run(tmp_path, value, workers=workers)
    assert code == 1, out
    # a skip in the call is a failure, a skip in setup (skipif) an error: both fail the run
    assert "1 failed, 1 passed, 1 xfailed, 1 error" in out
    assert "skipped tests: 2 (CI=true: counted as failures)" in out
    assert "FAILED" in out and "no widget here" in out


@pytest.mark.parametrize("workers", XDIST)
def test_under_ci_a_module_skipped_at_collection_fails_the_run(tmp_path, workers):
    code, out = _run(tmp_path, "true", module_skip=True, workers=workers)
    assert code != 0, out
    assert "no OpenGL backend" in out and "counts as a failure" in out


def test_ci_false_is_not_ci(tmp_path):
    code, out = _run(tmp_path, "false")
    assert code == 0 and "not CI: allowed" in out
