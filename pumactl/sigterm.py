"""When a SIGTERM handler may raise: not inside an import or a process pool's ``submit``.

The CLI (:class:`pumactl.cli.Terminated`) and :func:`pumactl.sweep.run_sweep`
(:class:`pumactl.sweep.backends.SweepTerminated`) turn SIGTERM into an exception, so that
the clean-up runs and the command ends with one line and exit 143. Raised at two moments,
that exception does harm instead:

- inside an import: a C extension's init that runs Python code (pybind11's, e.g. mujoco's)
  turns it into ``ImportError("initialization failed")`` (exit 2), and an optional import
  (``try: import x except ImportError``) swallows it, so the SIGTERM is lost;
- while a process pool starts a worker (``ProcessPoolExecutor._spawn_process``): the child
  the forkserver forks is not yet in the pool's table, so the sweep does not kill it, and
  it dies unpickling the queues whose semaphores the sweep removed as it exited, with a
  traceback on the shared stderr;
- in the rest of ``ProcessPoolExecutor.submit``: raised while it starts its manager thread
  (``Thread.start`` waits for it), the pool's shutdown fails with "cannot join thread
  before it is started".

There, :func:`deferred` delivers the signal again a moment later instead, until the import
or start is done, or at most :data:`SIGTERM_DEFER_MAX_S`.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

SIGTERM_DEFER_MAX_S: float = 30.0
"""The longest a SIGTERM waits for an import or a pool worker's start to finish [s] (a
forkserver's first worker waits for its preload imports: seconds on a loaded machine)."""

RETRY_S: float = 0.02
"""How often a deferred SIGTERM is delivered again [s]."""

_since: list[float] = []  # when the SIGTERM being deferred came (time.monotonic, s)

_UNBROKEN: frozenset[tuple[str, str]] = frozenset({  # (module, function) to let finish
    ("concurrent.futures.process", "submit"),  # a pool's worker start, manager thread
    ("concurrent.futures.process", "_spawn_process"),
    ("multiprocessing.process", "start"),  # any Process.start
})


def must_wait(frame: Any) -> bool:
    """Whether the main thread, at ``frame``, is inside an import, a pool's ``submit`` or a
    process start."""
    while frame is not None:
        code = frame.f_code
        if code.co_filename.startswith("<frozen importlib") or (
                (frame.f_globals.get("__name__"), code.co_name) in _UNBROKEN):
            return True
        frame = frame.f_back
    return False


def deferred(signum: int, frame: Any) -> bool:
    """Call first in a SIGTERM handler: ``True`` when the handler must return without
    raising (:func:`must_wait`); signal ``signum`` is then sent again in :data:`RETRY_S`."""
    if not _since:
        _since.append(time.monotonic())
    if time.monotonic() - _since[0] < SIGTERM_DEFER_MAX_S and must_wait(frame):
        send_later(signum)
        return True
    _since.clear()
    return False


def send_later(signum: int) -> None:
    """Send signal ``signum`` to this process in :data:`RETRY_S`, from a daemon thread (sent
    by the main thread to itself, its handler would run at once, where it was sent)."""
    retry = threading.Timer(RETRY_S, os.kill, (os.getpid(), signum))
    retry.daemon = True
    retry.start()
