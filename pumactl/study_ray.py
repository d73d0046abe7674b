"""The study on a Ray cluster (``study(backend="ray", address=...)``, ``pumactl study --backend
ray --address ADDR``): the engine of the sweep's Ray backend
(:func:`pumactl.sweep.backends.ray_session`, :func:`~pumactl.sweep.backends.ray_task`), with
the tunes as tasks.

**What runs where.** Each chain of tunes (one law and tune seed, its gain structures poorest
first: ``pumactl.study._tune_chain``) is one Ray task of one CPU; it tunes in a scratch folder
on its worker, which it is given the tune folders' files of an earlier, interrupted study to
resume from, and returns the tune results and the files it wrote. The driver (the process
that runs the study) writes those files into ``DIR/tune_<law>_<gains>[_s<k>]/``, then runs
the chain's held-out test and paper-scenario runs through :func:`pumactl.sweep.run_sweep` on
the same cluster (chunks of runs as tasks; the rows come back and the driver appends each,
keyed by the run's parameters, once), and starts the chains that were waiting for this law
(the nesting order of ``pumactl.study._run_jobs``). So the journal (``study.log``), the run
tables and every study file live on the driver's disk only; the workers need pumactl
installed, nothing shared.

**Retries.** A task whose worker or node dies is run again (Ray's ``max_retries``,
:data:`~pumactl.sweep.backends.RAY_MAX_RETRIES`): a tune from the same files gives the same
trials, a chunk the same rows, and the driver writes a tune's files or a run's row only from
a task that finished, each key once, so nothing is lost or doubled (tested by killing the
first attempt of every task, :data:`~pumactl.sweep.backends.RAY_KILL_ONCE_ENV`).

**Resume.** A killed driver loses the tunes in flight (their files were on the workers); the
tunes it had written and every test row in the tune folders are kept, and the same command
resumes from them, as a local study does.

This module does not import :mod:`pumactl.study` (which calls it): the study passes its
functions in, and Ray pickles them by name.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from pumactl.io import atomic_write_bytes, read_regular_bytes

MAX_TUNE_FILE_BYTES: int = 1 << 30
"""Largest file of a tune folder shipped to or from a task [bytes]."""
DRIVER_TABLES: tuple[str, ...] = ("test_runs.csv", "paper_runs.csv")
"""The files of a tune folder that the driver writes itself (not shipped to the tune)."""

Job = Mapping[str, Any]
Chain = Sequence[Job]


def run_chains(ready: Callable[[], list[list[dict[str, Any]]]],
               tune_chain: Callable[[Chain], list[dict[str, Any]]],
               test_job: Callable[[Job, Mapping[str, Any]], dict[str, Any]],
               finished: Callable[[dict[str, Any]], None],
               names: Callable[[Chain], str], say: Callable[[str], None], *,
               address: str | None, workers: int | None) -> None:
    """Every chain ``ready()`` hands out (it hands out more as chains finish) tuned by
    ``tune_chain`` in a Ray task, then each of its jobs tested by ``test_job(job, tuned)`` here
    with the ``ray`` backend, its record passed to ``finished``.

    Raises:
        ImportError, ValueError, RuntimeError: as :func:`~pumactl.sweep.backends.ray_session`;
            ``RuntimeError`` when a task fails (its tune's message), after cancelling the rest.
    """
    from pumactl.sweep.backends import ray_cancel, ray_remote, ray_session

    with ray_session(address, workers) as ray:
        remote = ray_remote(ray)
        pending: dict[Any, list[dict[str, Any]]] = {}

        def submit() -> None:
            for chain in ready():
                key = "tune:" + ",".join(f"{j['out']}/{j['folder']}" for j in chain)
                shipped = [_folder_files(Path(j["out"]) / j["folder"]) for j in chain]
                pending[remote.remote(key, tune_in_scratch, tune_chain, chain, shipped)] = chain
                say(f"queued {names(chain)} on Ray")

        try:
            submit()
            if not pending:
                raise RuntimeError("no chain of tunes is ready to run (a nesting cycle?)")
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    chain = pending.pop(ref)
                    try:
                        tuned, files = ray.get(ref)
                    except Exception as exc:
                        raise RuntimeError(f"{names(chain)} failed on Ray: {exc}") from exc
                    for job, t, f in zip(chain, tuned, files, strict=True):
                        folder = Path(job["out"]) / job["folder"]
                        _write_folder(folder, f)
                        t = {**t, "tuned": _moved(t["tuned"], folder)}
                        finished(test_job({**job, "backend": "ray"}, t))
                    submit()
        except BaseException:
            ray_cancel(ray, pending)
            raise


def tune_in_scratch(tune_chain: Callable[[Chain], list[dict[str, Any]]], chain: Chain,
                    shipped: Sequence[Mapping[str, bytes]]
                    ) -> tuple[list[dict[str, Any]], list[dict[str, bytes]]]:
    """A Ray task: ``tune_chain(chain)`` with every job's folder a scratch copy of
    ``shipped`` (its files on the driver), on one thread of the ``batch`` backend; the tune
    records and each folder's files afterwards. The scratch folder is removed."""
    scratch = Path(tempfile.mkdtemp(prefix="pumactl-study-tune-"))
    try:
        jobs = []
        for i, (job, files) in enumerate(zip(chain, shipped, strict=True)):
            folder = scratch / str(i)
            folder.mkdir()
            for name, data in files.items():
                (folder / name).write_bytes(data)
            jobs.append({**job, "out": str(scratch), "folder": str(i), "backend": "batch",
                         "workers": 1})
        tuned = tune_chain(jobs)
        return tuned, [_folder_files(scratch / str(i)) for i in range(len(jobs))]
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _folder_files(folder: Path) -> dict[str, bytes]:
    """The regular files of a tune folder (not the driver's own tables, not hidden or
    temporary files) by name; none if it does not exist."""
    if not folder.is_dir():
        return {}
    return {p.name: read_regular_bytes(p, "tune file", limit=MAX_TUNE_FILE_BYTES)
            for p in sorted(folder.iterdir())
            if p.is_file() and not p.is_symlink() and not p.name.startswith(".")
            and p.name not in DRIVER_TABLES}


def _write_folder(folder: Path, files: Mapping[str, bytes]) -> None:
    """``folder`` holds ``files`` (each written atomically) and, of the files a tune writes,
    no others (a file the tune removed, e.g. with ``overwrite``, is removed here too)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        if "/" in name or name in ("", ".", "..") or name in DRIVER_TABLES:
            raise RuntimeError(f"a tune task returned a file named {name!r}")
        atomic_write_bytes(folder / name, data)
    for name in set(_folder_files(folder)) - set(files):
        (folder / name).unlink(missing_ok=True)


def _moved(result: Any, folder: Path) -> Any:
    """A :class:`~pumactl.tune.TuneResult` whose files are named in ``folder``."""
    return replace(result, files={k: folder / Path(p).name for k, p in result.files.items()})
