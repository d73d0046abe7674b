"""The study on a Ray cluster (:mod:`pumactl.study_ray`): a two-node local cluster
(``ray.cluster_utils.Cluster``, one CPU per node) runs the same study as the local ``batch``
backend, number for number and row for row; a worker killed in a tune task and in a chunk of
test or paper-scenario runs is retried without losing or doubling a row; bad ``--backend``
or ``--address`` and a missing Ray are one-line usage errors (exit 2).

The Ray tests share one cluster per module and carry the ``xdist_group("ray")`` mark: under
pytest-xdist (``--dist loadgroup``) they run in one worker, so two Ray clusters never start at
once on the small machine."""

from __future__ import annotations

import json
import shutil
import socket
import sys
import tempfile
from pathlib import Path

import pytest

from pumactl.cli import main
from pumactl.study import study
from pumactl.sweep import read_results
from pumactl.sweep.backends import RAY_KILL_ONCE_ENV

ray_group = pytest.mark.xdist_group("ray")

# The smallest study that still has what the Ray engine must get right: a law that contains
# another (dob ⊃ pd: dob's tune waits for pd's and starts from its tuned parameters), the
# tight variant, the paper-scenario runs, a random training draw.
KW = dict(trials=2, test_size=2, duration_s=0.2, hold_s=0.1, train="random:4",
          controllers=("pd", "dob"), tune_seeds=1)
TIMING = ("wall_time_s", "profile", "compute_us_per_step", "seconds")  # wall times
TABLES = ("test_runs.csv", "paper_runs.csv")
TUNE_TABLES = ("test_runs.csv", "paper_runs.csv", "runs.csv")
SAME_BYTES = ("trials.csv", "best_params.json", "tune_settings.json")


def sans_timing(x):
    if isinstance(x, dict):
        return {k: sans_timing(v) for k, v in x.items() if k not in TIMING}
    if isinstance(x, list):
        return [sans_timing(v) for v in x]
    return x


def rows_by_key(path: Path) -> dict[str, dict]:
    """A results table's rows by key without their wall time; each key once (asserted)."""
    rows = read_results(path)
    keys = [r["key"] for r in rows]
    assert len(keys) == len(set(keys)), f"{path}: a row written twice"
    return {r["key"]: {k: v for k, v in r.items() if k != "wall_s"} for r in rows}


def assert_same_study(a: Path, b: Path) -> None:
    """The study in ``b`` is the one in ``a``: study.json sans timing, every table's rows
    (by key, any order; the physics-step check's too), each tune's trials, best parameters
    and settings byte for byte."""
    assert sans_timing(json.loads((a / "study.json").read_text())) == \
        sans_timing(json.loads((b / "study.json").read_text()))
    tables = sorted(p.name for p in a.glob("*.csv"))  # test, paper, step-check runs
    assert tables == sorted(p.name for p in b.glob("*.csv")) and set(TABLES) <= set(tables)
    for name in tables:
        assert rows_by_key(a / name) == rows_by_key(b / name), name
    tunes = sorted(p.name for p in a.glob("tune_*"))
    assert tunes == sorted(p.name for p in b.glob("tune_*")) and tunes
    for t in tunes:
        for name in TUNE_TABLES:
            assert rows_by_key(a / t / name) == rows_by_key(b / t / name), f"{t}/{name}"
        for name in SAME_BYTES:
            assert (a / t / name).read_bytes() == (b / t / name).read_bytes(), f"{t}/{name}"
        assert sorted(p.name for p in (a / t).iterdir()) == \
            sorted(p.name for p in (b / t).iterdir())


@pytest.fixture(scope="module")
def local_study(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local") / "study"
    study(out, backend="batch", **KW)
    return out


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A head and one worker node of one CPU and 80 MB of object store each, their session
    files and auth token in this module's temporary folders (see test_sweep.local_ray), and
    :data:`~pumactl.sweep.backends.RAY_KILL_ONCE_ENV` in their workers' environment: the
    first tune task and the first chunk of runs on it kill their worker process. Yields the
    cluster and the folder of the kill markers."""
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    root = Path(tempfile.mkdtemp(prefix="pumactl-rc-"))  # short: Ray's unix sockets
    home = tmp_path_factory.mktemp("ray_home")
    markers = tmp_path_factory.mktemp("killed")
    node = {"num_cpus": 1, "object_store_memory": 80 * 2**20, "include_dashboard": False}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HOME", str(home))
        mp.setenv("RAY_TMPDIR", str(root))
        mp.setenv(RAY_KILL_ONCE_ENV, str(markers))  # the nodes' workers inherit it
        c = Cluster(initialize_head=True, head_node_args=node)
        try:
            c.add_node(**node)
            c.wait_for_nodes()
            mp.delenv(RAY_KILL_ONCE_ENV)  # not in this process
            yield c, markers
        finally:
            if ray.is_initialized():
                ray.shutdown()
            c.shutdown()
            shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="module")
def ray_study(cluster, tmp_path_factory) -> Path:
    """The study of :data:`KW` run on the cluster (the study joins it at its address)."""
    import ray

    out = tmp_path_factory.mktemp("ray") / "study"
    study(out, backend="ray", address=cluster[0].address, **KW)
    assert not ray.is_initialized()  # the study joined the cluster and left it
    return out


@ray_group
def test_a_study_on_a_two_node_ray_cluster_equals_the_local_study(ray_study, local_study):
    assert_same_study(local_study, ray_study)
    data = json.loads((ray_study / "study.json").read_text())
    assert set(data["structures"]["groups"]["controllers"]) == {"pd", "dob"}


@ray_group
def test_a_killed_worker_is_retried_without_losing_or_doubling_a_row(cluster, ray_study,
                                                                     local_study):
    # the first tune task and the first chunk of test runs killed their worker process (a
    # marker each, written just before); their retries ran, the rows came back once
    killed = {p.name: p.read_text() for p in cluster[1].iterdir()}
    assert sorted(killed) == ["chunk", "tune"]
    assert killed["tune"].startswith("tune:") and "tune_" in killed["tune"]
    assert killed["chunk"].startswith("chunk:")
    assert_same_study(local_study, ray_study)  # tables checked for doubled keys too


@ray_group
def test_a_ray_study_resumes_a_partial_one(cluster, local_study, tmp_path):
    # the local study without dob's tune and with one of pd's test rows: the Ray study ships
    # pd's tune files to its task (nothing is simulated again: runs.csv stays as it was),
    # tunes dob afresh and runs only pd's missing test rows
    out = tmp_path / "part"
    shutil.copytree(local_study, out)
    shutil.rmtree(out / "tune_dob_groups")
    table = out / "tune_pd_groups" / "test_runs.csv"
    table.write_text("".join(table.read_text().splitlines(keepends=True)[:2]))
    study(out, backend="ray", address=cluster[0].address, **KW)
    assert_same_study(local_study, out)
    assert (out / "tune_pd_groups" / "runs.csv").read_bytes() == \
        (local_study / "tune_pd_groups" / "runs.csv").read_bytes()


# --------------------------------------------------------------------------------------------
# the command line


def cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


STUDY = ("study", "--trials", "2", "--test-size", "2", "--duration", "0.2", "--hold", "0.1",
         "--controllers", "pd,flc", "--tune-seeds", "1", "--train", "random:4")


def assert_usage(code: int, err: str, *words: str) -> None:
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err, (w, err)


def test_an_unknown_backend_is_a_usage_error_naming_the_valid_ones(tmp_path, capsys):
    code, _, err = cli(capsys, *STUDY, "--backend", "dask", "--out", str(tmp_path / "s"))
    assert_usage(code, err, "--backend", "'dask'", "'ray'")
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("address", ["nohost", "host:port", "ray://:10001", "tcp://h:x"])
def test_a_malformed_address_is_a_usage_error(tmp_path, capsys, address):
    pytest.importorskip("ray")
    code, _, err = cli(capsys, *STUDY, "--backend", "ray", "--address", address,
                       "--out", str(tmp_path / "s"))
    assert_usage(code, err, "--address", repr(address), "'auto'", "'ray://host:port'")
    assert not (tmp_path / "s").exists()


def test_an_unreachable_address_is_a_usage_error(tmp_path, capsys):
    pytest.importorskip("ray")
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code, _, err = cli(capsys, *STUDY, "--backend", "ray", "--address", f"127.0.0.1:{port}",
                       "--out", str(tmp_path / "s"))
    assert_usage(code, err, "--address", f"'127.0.0.1:{port}'", "cannot reach",
                 "a running Ray head")
    assert not (tmp_path / "s").exists()


def test_address_without_the_ray_backend_is_a_usage_error(tmp_path, capsys):
    code, _, err = cli(capsys, *STUDY, "--backend", "batch", "--address", "auto",
                       "--out", str(tmp_path / "s"))
    assert_usage(code, err, "--address", "--backend ray", "--backend batch")
    assert not (tmp_path / "s").exists()


def test_the_ray_backend_without_ray_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    code, _, err = cli(capsys, *STUDY, "--backend", "ray", "--out", str(tmp_path / "s"))
    assert_usage(code, err, "--backend ray", "pip install 'pumactl[ray]'")
    assert not (tmp_path / "s").exists()
    with pytest.raises(ImportError, match=r"pumactl\[ray\]"):
        study(tmp_path / "s", backend="ray", **KW)
    assert not (tmp_path / "s").exists()


def test_the_library_refuses_bad_execution_arguments_before_any_file(tmp_path):
    with pytest.raises(ValueError, match="backend must be one of batch, process, serial, ray"):
        study(tmp_path / "s", backend="dask", **KW)
    with pytest.raises(ValueError, match="address is for backend='ray'"):
        study(tmp_path / "s", backend="batch", address="auto", **KW)
    assert not (tmp_path / "s").exists()

