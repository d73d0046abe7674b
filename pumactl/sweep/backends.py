"""Where the runs of a sweep execute (lockstep batches, serial, a local process pool, Ray) and
:func:`run_sweep`, which feeds their rows to the results table.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.util
import itertools
import multiprocessing as mp
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing import forkserver
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from pumactl import sigterm
from pumactl.provenance import usable_cores
from pumactl.sim.guards import check_run_memory
from pumactl.sweep.batched import ray_chunks, run_batch_chunk, sweep_backend
from pumactl.sweep.runs import check_laws, run_one
from pumactl.sweep.spec import RunSpec
from pumactl.sweep.store import ResultsWriter

BACKENDS: tuple[str, ...] = ("batch", "process", "serial", "ray")
"""Valid ``backend`` names of :func:`run_sweep` (the first is the default)."""


# --------------------------------------------------------------------------------------------
# backends


def pool_context(start_method: str | None) -> Any:
    methods = mp.get_all_start_methods()
    if start_method is None:
        start_method = "forkserver" if "forkserver" in methods else "spawn"
        main = sys.modules.get("__main__")
        main_file = getattr(main, "__file__", None)
        if (main_file is not None and getattr(main, "__spec__", None) is None
                and not os.path.isfile(main_file) and "fork" in methods):
            # `python - < script` (__file__ = "<stdin>"): spawn and forkserver children
            # would try to re-run a main file that does not exist and die.
            start_method = "fork"
    if start_method not in methods:
        raise ValueError(f"start_method {start_method!r} is not available here; valid: "
                         f"{', '.join(methods)}")
    ctx = mp.get_context(start_method)
    if start_method == "forkserver":
        current = list(getattr(forkserver._forkserver, "_preload_modules", ["__main__"]))
        wanted = ["pumactl.sim.serial", "pumactl.sweep"]
        if any(m not in current for m in wanted):
            ctx.set_forkserver_preload([*current, *(m for m in wanted if m not in current)])
    return ctx


ORPHAN_POLL_S: float = 0.5
"""How often a pool worker checks that the sweep that started it is alive [s]."""


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (a killed, unreaped parent)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            stat = fh.read()
        return stat[stat.rindex(b")") + 2:][:1] not in (b"Z", b"X")
    except FileNotFoundError:
        return False
    except OSError:  # pragma: no cover - no /proc: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


def _watch_parent(pid: int, poll_s: float) -> None:
    while _pid_alive(pid):
        time.sleep(poll_s)
    os._exit(3)  # the sweep is gone (SIGKILL, a crash): nobody will read our results


def worker_init(parent_pid: int | None = None) -> None:
    """Start a pool worker: exit as soon as ``parent_pid`` (the sweep) is gone.

    A worker whose sweep was killed (SIGKILL, or SIGTERM before the sweep could shut its
    pool down) would otherwise wait on its queue forever, and with it the forkserver and
    the resource tracker (they exit when the last worker does). A daemon thread polls the
    sweep's pid every :data:`ORPHAN_POLL_S`; on Linux the kernel also sends SIGKILL when
    the worker's parent dies (``PR_SET_PDEATHSIG``; with ``forkserver`` that parent is the
    server).

    The worker's standard output (file descriptor 1 and ``sys.stdout``) is its standard
    error: a law that prints, or writes to descriptor 1, in a worker never reaches the
    sweep's stdout (under ``--json`` one JSON document). Ctrl-C (SIGINT, sent by the terminal
    to every process of the command) is ignored: the sweep handles it and kills its workers,
    so no worker prints a ``KeyboardInterrupt`` traceback. The worker's progress bars share
    a thread lock, not tqdm's default multiprocessing one: a named semaphore that a killed
    worker never releases, which the resource tracker reports as "leaked" when the command
    ends (a SIGTERMed study).
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    tqdm.set_lock(threading.RLock())
    try:
        sys.stdout.flush()
        os.dup2(2, 1)
    except (OSError, ValueError, AttributeError):  # no stderr to send it to: leave it
        pass
    if parent_pid is not None:
        _set_pdeathsig()
        if not _pid_alive(parent_pid):
            os._exit(3)
        threading.Thread(target=_watch_parent, args=(parent_pid, ORPHAN_POLL_S),
                         name="pumactl-orphan-watch", daemon=True).start()


def _set_pdeathsig() -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # pragma: no cover - no prctl: the thread suffices
        pass


def _run_serial(todo: list[RunSpec], emit: Callable[[dict], None]) -> None:
    for spec in todo:
        emit(run_one(spec))


def _run_process(todo: list[RunSpec], emit: Callable[[dict], None], workers: int,
                 start_method: str | None) -> None:

    ctx = pool_context(start_method)
    window = 4 * workers  # bounded in-flight work: quick to interrupt, little memory
    specs = iter(todo)
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=worker_init,
                             initargs=(os.getpid(),))
    clean = False
    try:
        pending: dict[Future, RunSpec] = {}
        for spec in itertools.islice(specs, window):
            pending[ex.submit(run_one, spec)] = spec
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                spec = pending.pop(fut)
                try:
                    row = fut.result()
                except Exception as exc:
                    raise RuntimeError(f"run {spec.key()} ({spec}) failed: {exc}") from exc
                emit(row)
                nxt = next(specs, None)
                if nxt is not None:
                    pending[ex.submit(run_one, nxt)] = nxt
        clean = True
    finally:
        if not clean:  # interrupted or failed: do not wait for the runs in flight
            _kill_workers(ex)
        ex.shutdown(wait=True, cancel_futures=True)


def _kill_workers(ex: ProcessPoolExecutor) -> None:
    """SIGKILL the pool's workers (their runs' results would be dropped anyway)."""
    procs = getattr(ex, "_processes", None) or {}  # private, but the only handle there is
    for proc in list(procs.values()):
        try:
            proc.kill()
        except Exception:  # noqa: BLE001  (already gone)
            pass


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ImportError(
            "backend='ray' needs Ray, which is not installed: pip install 'pumactl[ray]' "
            "(or pip install ray); or use backend='process'") from None
    return ray


RAY_CONNECT_TIMEOUT_S: float = 10.0
"""How long :func:`run_sweep` waits for a Ray cluster's address to answer [s]."""


def _ray_address(address: str | None) -> str | None:
    """The address Ray will join: ``address``, else ``$RAY_ADDRESS`` (as ``ray.init`` does)."""
    return address if address is not None else (os.environ.get("RAY_ADDRESS") or None)


def check_ray_address(address: str | None, name: str = "address") -> None:
    """Fail fast, in one line, where ``ray.init`` would hang or fail deep inside.

    ``ray://host:port`` needs Ray's client (``pip install 'ray[client]'``, in the
    ``pumactl[ray]`` extra); ``host:port`` and ``ray://host:port`` must accept a TCP
    connection within :data:`RAY_CONNECT_TIMEOUT_S` (``ray.init`` retries an unreachable
    address for minutes). ``"auto"`` and ``"local"`` are left to Ray.
    """
    where = _ray_address(address)
    if where is None or where in ("auto", "local"):
        return
    source = name if address is not None else "RAY_ADDRESS"
    client = where.startswith("ray://")
    host, sep, port = where[len("ray://") if client else 0:].rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise ValueError(f"{source} must be 'auto', 'local', 'host:port' or "
                         f"'ray://host:port', got {where!r}")
    if client and importlib.util.find_spec("grpc") is None:
        raise ImportError(f"{source}={where!r} needs Ray's client, which is not "
                          "installed: pip install 'pumactl[ray]' (or pip install "
                          "'ray[client]')")
    try:
        socket.create_connection((host.strip("[]"), int(port)),
                                 timeout=RAY_CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise RuntimeError(f"cannot reach the Ray cluster at {source}={where!r} within "
                           f"{RAY_CONNECT_TIMEOUT_S:g} s ({exc}); expected the address of "
                           "a running Ray head: check it, or "
                           + ("leave it out" if address is not None else "unset RAY_ADDRESS")
                           + " to start a local Ray") from None


RAY_MAX_RETRIES: int = 2
"""How often Ray reruns a task whose worker or node died (a run is deterministic, so redoing
it is safe; an exception raised by the task itself is not retried)."""
RAY_KILL_ONCE_ENV: str = "PUMACTL_RAY_KILL_ONCE"
"""Fault injection for the tests of the retries: with this variable set to a directory in the
Ray workers' environment, the first :func:`ray_task` of each kind (``tune``, ``chunk``: its
key's prefix) to start leaves a marker file of that name there, holding its key, and kills
its own worker process; its retry, and every other task, finds the marker and runs. Unset
(always, outside those tests): no effect."""


def ray_task(key: str, fn: Callable[..., Any], *args: Any) -> Any:
    """The body of every Ray task of pumactl (a sweep's chunk, a study's tune): ``fn(*args)``
    (a module-level function, pickled by name). ``key`` (``kind:what``) names the task for
    :data:`RAY_KILL_ONCE_ENV`."""
    folder = os.environ.get(RAY_KILL_ONCE_ENV)
    if folder:
        marker = os.path.join(folder, key.partition(":")[0] or "task")
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pass  # a retry, or not the first of its kind: run
        else:
            os.write(fd, key.encode())
            os.close(fd)
            os._exit(1)  # a dead worker, as a crash or the OOM killer leaves it
    return fn(*args)


def ray_remote(ray: Any) -> Any:
    """:func:`ray_task` as a Ray remote function: one CPU, :data:`RAY_MAX_RETRIES` retries."""
    return ray.remote(num_cpus=1, max_retries=RAY_MAX_RETRIES)(ray_task)


def _chunk_key(chunk: list[RunSpec]) -> str:
    return "chunk:" + ",".join(s.key() for s in chunk)


@contextlib.contextmanager
def ray_session(address: str | None, workers: int | None = None,
                ray_init: Mapping[str, Any] | None = None) -> Iterator[Any]:
    """The ``ray`` module, joined to the cluster at ``address`` for the body and shut down
    after it; if Ray is already initialised in this process it is used as is and left
    running. ``address`` ``None`` (and no ``RAY_ADDRESS``) or ``"local"`` starts a local Ray
    with ``workers`` CPUs (default every core). The callers check ``address`` first
    (:func:`check_ray_address`), before they write anything.

    Raises:
        ImportError: Ray is not installed (says how to install it).
    """
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False}
        if _ray_address(address) in (None, "local") and workers is not None:
            kwargs["num_cpus"] = workers
        kwargs.update(ray_init or {})
        ray.init(address=address, **kwargs)
        started = True
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


def _run_ray(todo: list[RunSpec], emit: Callable[[dict], None], workers: int | None,
             address: str | None, ray_init: Mapping[str, Any] | None) -> None:
    with ray_session(address, workers, ray_init) as ray:
        pending: dict[Any, list[RunSpec]] = {}
        try:
            # Each task is a chunk of specs run as one batch on one core; a chunk whose
            # worker died is run again (RAY_MAX_RETRIES), its rows written once, here.
            remote = ray_remote(ray)
            cpus = int(ray.cluster_resources().get("CPU", 1)) or 1
            window = 2 * max(cpus, 1)
            chunks = iter(ray_chunks(todo, cpus))

            def submit(chunk: list[RunSpec]) -> None:
                pending[remote.remote(_chunk_key(chunk), run_batch_chunk, chunk)] = chunk

            for chunk in itertools.islice(chunks, window):
                submit(chunk)
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    chunk = pending.pop(ref)
                    try:
                        rows = ray.get(ref)
                    except Exception as exc:
                        raise RuntimeError(f"a chunk of {len(chunk)} runs (first "
                                           f"{chunk[0].key()}) failed: {exc}") from exc
                    for row in rows:
                        emit(row)
                    nxt = next(chunks, None)
                    if nxt is not None:
                        submit(nxt)
        except BaseException:
            ray_cancel(ray, pending)
            raise


def ray_cancel(ray: Any, refs: Iterable[Any]) -> None:
    """Best effort: cancel the tasks of ``refs`` (do not leave work running on the cluster)."""
    for ref in refs:
        try:
            ray.cancel(ref, force=True)
        except Exception:  # noqa: BLE001
            pass


def run_sweep(specs: Iterable[RunSpec], out_csv: str | Path, *, backend: str = "batch",
              workers: int | None = None, address: str | None = None,
              progress: bool = True, start_method: str | None = None,
              ray_init: Mapping[str, Any] | None = None,
              _table: SweepTable | None = None) -> list[dict[str, Any]]:
    """Run every spec not yet in ``out_csv`` and append its row there as it finishes.

    Args:
        specs: the runs; duplicates (same key) run once.
        out_csv: the results table; created with its header if missing, else resumed (the
            keys in it are skipped; an incomplete last line is truncated first).
        backend: ``"batch"`` (lockstep loop, every core), ``"process"`` (local process
            pool), ``"serial"`` or ``"ray"`` (chunks of specs, each run as a batch).
        workers: processes (``"process"``; default: every core), MuJoCo threads of the
            batch (``"batch"``; default: every core) or CPUs of the local Ray started for
            ``"ray"`` with ``address=None`` (default: every core); ignored by
            ``"serial"``.
        address: Ray cluster address (``"auto"``, ``"ray://host:10001"``); ``None`` starts
            a local Ray. If Ray is already initialised in this process it is used as is and
            left running.
        progress: show a tqdm bar with the ETA on stderr.
        start_method: multiprocessing start method of the pool (``"forkserver"`` where
            available, else ``"spawn"``; ``"fork"`` starts faster but is unsafe in a process
            that has threads).
        ray_init: extra keywords for ``ray.init`` (e.g. ``runtime_env``).
        _table: the :class:`SweepTable` whose open table ``out_csv`` is (its
            :meth:`~SweepTable.run`), kept open after the call; ``None``: opened and
            closed here.

    Returns:
        The rows of all ``specs`` (finished now or before), typed as by
        :func:`read_results`, in the order of ``specs``.

    Raises:
        ValueError: unknown backend (lists the valid ones), bad ``workers`` or specs.
        ImportError: ``backend="ray"`` without Ray installed (says how to install it).
        RuntimeError: another sweep holds ``out_csv``, or a run failed other than by
            diverging (the rows finished before it are kept).
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if workers is not None and (isinstance(workers, bool)
                                or not isinstance(workers, (int, np.integer)) or workers < 1):
        raise ValueError(f"workers must be an integer >= 1 or None, got {workers!r}")
    if address is not None and backend != "ray":
        raise ValueError(f"address is for backend='ray', not {backend!r}")
    if address is not None and (not isinstance(address, str) or not address):
        raise ValueError(f"address must be a non-empty string or None, got {address!r}")
    if backend == "ray":
        import_ray()  # fail before touching the file
    specs = list(specs)
    for i, s in enumerate(specs):
        if not isinstance(s, RunSpec):
            raise ValueError(f"specs[{i}] must be a RunSpec, got {type(s).__name__}")
    if specs:
        longest = max(round((s.duration_s + s.hold_s) / s.dt_s) for s in specs)
        at_once = 1 if backend != "process" else min(
            len(specs), int(workers) if workers is not None else usable_cores())
        check_run_memory(longest, at_once, "the longest run of the sweep")
    if backend == "ray":
        ray = import_ray()
        if not ray.is_initialized():
            check_ray_address(address)  # before touching the file
    check_laws(specs)  # bad parameters: refused before the table is created
    path = Path(out_csv)
    keys = [s.key() for s in specs]
    writer = ResultsWriter(path) if _table is None else _table.writer()
    try:
        done = writer.keys
        todo, queued = [], set()
        for s, k in zip(specs, keys, strict=True):
            if k not in done and k not in queued:
                queued.add(k)
                todo.append(s)
        n_workers = int(workers) if workers is not None else usable_cores()
        if todo:
            _dispatch(todo, writer, backend, n_workers, workers, address, start_method,
                      ray_init, progress, skipped=len(set(keys)) - len(todo))
    except BaseException:
        if _table is not None:
            _table.close()
        raise
    finally:
        if _table is None:
            writer.close()
    if _table is not None:
        writer.sync()
    # the rows as a reader of the table gets them, from the writer's memory (every row
    # read on opening or written since): the table is not read a second time
    by_key = writer.rows  # copies: a caller's edit never reaches a later call's rows
    return [dict(by_key[k]) for k in dict.fromkeys(keys) if k in by_key]


class SweepTable:
    """A results table held open (and locked) across many :meth:`run` calls, each what
    :func:`run_sweep` does with the same arguments, the table's lines checked once.

    :func:`run_sweep` checks every line of ``out_csv`` when it opens it, so a caller that
    sweeps round after round into one growing table, as the tuner does, pays for the whole
    table each round (~0.5 ms of CPU a row under load: 5 s a round at 10 000 rows, late in
    a 1280-trial tune, more than the round's runs). A ``SweepTable`` opens the table at its
    first :meth:`run` (after that call's checks, as :func:`run_sweep`) and keeps it open,
    and every row by key as :func:`read_results` types it
    (:class:`~pumactl.sweep.store.ResultsWriter`'s ``rows``), so each :meth:`run` returns
    what :func:`run_sweep` would, bit for bit. A context manager; :meth:`close` syncs
    and releases the table (a failed :meth:`run` closes it too).
    """

    def __init__(self, out_csv: str | Path, **sweep_args: Any) -> None:
        self.path = Path(out_csv)
        self.sweep_args = sweep_args  # run_sweep's keywords: backend, workers, ...
        self._writer: ResultsWriter | None = None

    def __enter__(self) -> SweepTable:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def writer(self) -> ResultsWriter:
        """The open table (opened on the first call)."""
        if self._writer is None:
            self._writer = ResultsWriter(self.path)
        return self._writer

    def close(self) -> None:
        """``fsync`` and close the table; a later :meth:`run` opens it again."""
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()

    def run(self, specs: Iterable[RunSpec]) -> list[dict[str, Any]]:
        """:func:`run_sweep` of ``specs`` on the open table."""
        return run_sweep(specs, self.path, **self.sweep_args, _table=self)


def _dispatch(todo: list[RunSpec], writer: ResultsWriter, backend: str, n_workers: int,
              workers: int | None, address: str | None, start_method: str | None,
              ray_init: Mapping[str, Any] | None, progress: bool, skipped: int) -> None:
    n_workers = min(n_workers, len(todo)) if backend in ("process", "batch") else n_workers
    desc = f"sweep [{backend}{'' if backend == 'serial' else f' x{n_workers}'}]"
    bar = tqdm(total=len(todo), desc=desc, unit="run", file=sys.stderr, disable=not progress,
               dynamic_ncols=True, smoothing=0.1)
    if skipped and progress:
        bar.write(f"{writer.path}: {skipped} run(s) already done, {len(todo)} to go",
                  file=sys.stderr)
    diverged = 0
    # The batch backend emits a whole batch's rows at once, after the batch's set-up and
    # steps: a bar drawn at its first row would divide the sweep by one run's rate
    # ("1/108 [00:08<16:01]"). Its rows are counted without drawing; the bar is drawn by
    # the batch's step progress and at the end, with the rate of whole batches (runs done /
    # time), and no ETA before the first batch is done.
    burst = backend == "batch"

    def emit(row: dict) -> None:
        nonlocal diverged
        writer.write(row)
        diverged += row["status"] != "ok"
        if diverged:
            bar.set_postfix(diverged=diverged, refresh=False)
        if burst:
            bar.n += 1
        else:
            bar.update(1)

    try:
        with _sigterm_raises():
            _run_backend(todo, emit, backend, n_workers, workers, address, start_method,
                         ray_init, bar)
    finally:
        bar.close()


class SweepTerminated(SystemExit):
    """SIGTERM arrived during :func:`run_sweep`; the pool was shut down, the table kept.

    A :class:`SystemExit` with code 143 (128 + SIGTERM), so an uncaught one ends the
    process as SIGTERM would have, after the ``finally`` blocks ran.
    """

    def __init__(self) -> None:
        super().__init__(143)

    def __str__(self) -> str:
        return "terminated (SIGTERM)"


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """Turn SIGTERM into :class:`SweepTerminated` (main thread, default handler only)."""
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        if sigterm.deferred(signum, frame):  # inside an import or a pool worker's start
            return
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once: let the clean-up run
        raise SweepTerminated()

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _run_backend(todo: list[RunSpec], emit: Callable[[dict], None], backend: str,
                 n_workers: int, workers: int | None, address: str | None,
                 start_method: str | None, ray_init: Mapping[str, Any] | None,
                 bar: Any = None) -> None:
    if backend == "serial":
        _run_serial(todo, emit)
    elif backend == "batch":
        sweep_backend(todo, emit, n_workers, bar)
    elif backend == "process":
        _run_process(todo, emit, n_workers, start_method)
    else:
        _run_ray(todo, emit, workers, address, ray_init)

