"""Shared fixtures (the reference data in tests/data, provenance in tests/data/README.md) and
the no-silent-skips rule.

Every test here tests pumactl's own code, so under CI (``CI=true``) a skip is a failure: a
skipped test, or a module skipped at collection (e.g. the render tests when no OpenGL backend
loads), is reported as failed with the skip's reason. Outside CI a skip stays a skip. Either
way the run ends with a line saying how many tests were skipped and why. ``xfail`` is not a
skip and is left alone.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    """``pumactl ARGV`` in this process: ``(exit status, stdout, stderr)``."""
    from pumactl.cli import main

    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


ROOT = Path(__file__).resolve().parents[1]


def fresh_cli(*args: str, cwd: Path = ROOT, timeout: float = 300) -> subprocess.CompletedProcess:
    """``pumactl ARGS`` in a fresh process (``python -m pumactl``, the checkout first on the
    path): nothing an earlier test loaded can help it pass."""
    return subprocess.run([sys.executable, "-m", "pumactl", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def fresh_report(*args: str, timeout: float = 300) -> dict:
    """``pumactl simulate ARGS --json`` in a fresh process: its one JSON document."""
    p = fresh_cli("simulate", *args, "--json", timeout=timeout)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def load_json(name: str) -> dict:
    with open(DATA / name, encoding="utf-8") as fh:
        return json.load(fh)


@pytest.fixture(scope="session")
def rne_states() -> list[dict]:
    """States of rne_reference.json (``public`` list) with numpy arrays."""
    states = []
    for s in load_json("rne_reference.json")["public"]:
        st = dict(s)
        for key in ("q", "qd", "qdd", "inertia_rigid", "fkine_ee"):
            st[key] = np.asarray(s[key], dtype=float)
        st["tau"] = {k: np.asarray(v, dtype=float) for k, v in s["tau"].items()}
        states.append(st)
    return states


@pytest.fixture(scope="session")
def kin_ref() -> dict:
    return load_json("kinematics_reference.json")


@pytest.fixture(scope="session")
def akb_ref() -> dict:
    return load_json("akb_params.json")


# --------------------------------------------------------------------------- skips under CI


def in_ci() -> bool:
    """True when the environment says this is CI (``CI=true``, as most CI services set)."""
    return os.environ.get("CI", "").strip().lower() in {"true", "1", "yes"}


def missing_tool(what: str, install: str) -> None:
    """A system tool a test needs is absent: fail in CI, skip elsewhere, saying what to
    install."""
    message = f"{what} is missing: {install}"
    if in_ci():
        pytest.fail(message)
    pytest.skip(message)


# --------------------------------------------------------------------------- the browser

CHROMIUM = ("/usr/bin/chromium", "/usr/bin/chromium-browser")
CHROMEDRIVER = ("/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver")
BROWSER_INSTALL = "apt-get install -y chromium chromium-driver && pip install selenium"


@pytest.fixture(scope="module")
def browser():
    """Debian's headless Chromium driven by selenium (nothing is downloaded); WebGL stays on
    (software rendering: no ``--use-gl=swiftshader``, which turns it off). Console messages
    are kept for ``get_log("browser")``."""
    import shutil

    chromium = next((p for p in CHROMIUM if Path(p).is_file()), None)
    driver_exe = next((p for p in CHROMEDRIVER if Path(p).is_file()),
                      shutil.which("chromedriver"))
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        missing_tool("selenium", BROWSER_INSTALL)
    if chromium is None or driver_exe is None:
        missing_tool("Debian's chromium / chromium-driver", BROWSER_INSTALL)
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--allow-file-access-from-files", "--autoplay-policy=no-user-gesture-required",
                "--enable-unsafe-swiftshader", "--window-size=1400,1000", "--mute-audio"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=driver_exe), options=opts)
    try:
        yield driver
    finally:
        driver.quit()


def wait_for(driver, script: str, timeout: float = 30.0):
    """The value of ``script`` in the page once it is truthy (or the last one after
    ``timeout`` [s])."""
    import time

    deadline = time.monotonic() + timeout
    value = driver.execute_script(script)
    while not value and time.monotonic() < deadline:
        time.sleep(0.2)
        value = driver.execute_script(script)
    return value


# --------------------------------------------------------------------------- processes


def session_pids(sid: int) -> list[int]:
    """Processes of session ``sid`` (a child started with ``start_new_session=True``)."""
    import subprocess

    out = subprocess.run(["ps", "-eo", "pid=,sid="], capture_output=True, text=True).stdout
    return [int(p) for p, s in (ln.split() for ln in out.splitlines()) if int(s) == sid]


def wait_gone(sid: int, timeout_s: float) -> list[int]:
    """Wait up to ``timeout_s`` for session ``sid`` to end; the processes still alive."""
    import time

    end = time.monotonic() + timeout_s
    while True:
        left = session_pids(sid)
        if not left or time.monotonic() > end:
            return left
        time.sleep(0.2)


def kill_session(sid: int) -> None:
    """SIGKILL whatever is left of session ``sid`` (clean-up after a fault test)."""
    import signal

    for pid in session_pids(sid):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


_SKIPS: list[tuple[str, str]] = []  # (node id, reason) of every skip of this session


def _count_skip(report) -> None:
    reason = getattr(report, "pumactl_skip", None)
    if reason is not None:
        _SKIPS.append((report.nodeid, reason))


def _reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2])
    return str(longrepr)


def _fail_skip(report) -> None:
    reason = _reason(report)
    report.pumactl_skip = reason  # a plain string: it travels with the report to xdist's
    if in_ci():                   # controller, which counts it (_count_skip)
        report.outcome = "failed"
        report.longrepr = (f"skipped under CI=true, which counts as a failure (every test here "
                           f"tests pumactl itself): {reason}")


# --------------------------------------------------------------------------- the fast subset

SLOW_LIST = Path(__file__).parent / "slow_tests.txt"


def slow_ids() -> set[str]:
    """Test ids and whole modules (``tests/test_x.py``) of ``tests/slow_tests.txt`` (made by
    ``scripts/slow_tests.py`` from measured durations); none where there is no list (a copy
    of this file elsewhere, as tests/test_ci_skips.py makes)."""
    if not SLOW_LIST.is_file():
        return set()
    lines = SLOW_LIST.read_text(encoding="utf-8").splitlines()
    return {line.strip() for line in lines if line.strip() and not line.startswith("#")}


def pytest_collection_modifyitems(config, items):
    """Mark the tests of ``tests/slow_tests.txt`` ``slow``: ``-m "not slow"`` is the fast
    subset for working sessions (the whole suite, CI's, runs them all). Group the tests that
    share a module's fixture for pytest-xdist (:func:`xdist_group_of`)."""
    slow = slow_ids()
    for item in items:
        if item.nodeid in slow or item.nodeid.split("::")[0] in slow:
            item.add_marker(pytest.mark.slow)
        group = xdist_group_of(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))


# --------------------------------------------------------------------------- pytest-xdist

SHARED_SCOPES = ("module", "class", "package")


def pytest_configure(config):
    # pytest-xdist declares its mark itself, pyproject.toml too; a copy of this file elsewhere
    # (tests/test_parallel.py) run without the plugin needs it as well
    if not any(line.startswith("xdist_group") for line in config.getini("markers")):
        config.addinivalue_line("markers", "xdist_group(name): pytest-xdist's --dist "
                                "loadgroup runs the tests of one group in one worker")


def xdist_group_of(item) -> str | None:
    """The ``xdist_group`` the README's ``-n 2 --dist loadgroup`` puts ``item`` in: none
    where the test carries its own mark (``xdist_group("ray")``: one Ray at a time on the
    machine), its module's path where it uses a module-, class- or package-scoped fixture
    (a reproduce run, a wheel build, a browser: made once per module, not once per worker
    that gets one of its tests), else none (any worker, test by test).

    A worker is a separate process with its own session, so a session-scoped fixture is
    made once per worker: keep those cheap."""
    if item.get_closest_marker("xdist_group") is not None:
        return None
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    for defs in info.name2fixturedefs.values():
        if defs and defs[-1].scope in SHARED_SCOPES:
            return item.nodeid.split("::")[0]
    return None


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and not hasattr(report, "wasxfail"):
        _fail_skip(report)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    outcome = yield
    report = outcome.get_result()
    if report.skipped:
        _fail_skip(report)


def pytest_runtest_logreport(report):
    """Count the skip where the summary is written: under pytest-xdist the report was made
    (and a skip turned into a failure) in a worker, and its ``pumactl_skip`` came along."""
    _count_skip(report)


def pytest_collectreport(report):
    _count_skip(report)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    where = "CI=true: counted as failures" if in_ci() else "not CI: allowed"
    terminalreporter.write_line(f"skipped tests: {len(_SKIPS)} ({where})")
    for nodeid, reason in _SKIPS:
        terminalreporter.write_line(f"  skipped: {nodeid}: {reason}")
