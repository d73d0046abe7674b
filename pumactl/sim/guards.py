"""What stops or refuses a run: the divergence check (:func:`check_block`, raising
:class:`SimulationDiverged`), MuJoCo's warnings routed into Python (one thread:
:func:`mujoco_warnings_routed`; a batch's threads: :func:`mujoco_warnings_collected`) and
the memory check before a run (:func:`check_run_memory`)."""

from __future__ import annotations

import contextlib
import math
import re
import threading
import warnings
from collections.abc import Iterator

import mujoco
import numpy as np
from numpy.typing import NDArray

from pumactl import params

CHECK_EVERY = 100
"""Steps between divergence checks (non-finite state or MuJoCo warnings)."""


class SimulationDiverged(RuntimeError):
    """The plant's state became non-finite or MuJoCo raised a warning during the run."""



BYTES_PER_STEP = 8 * 6 * 16
"""Bytes per step that :func:`check_run_memory` budgets for one run: the logs, the
reference, their copies in the result and the metrics' temporaries. Measured with
``tracemalloc``: a peak of 553 B/step for ``simulate("pd", duration_s=30)`` plus
``metrics()`` (and ``save_csv`` adds a constant ~40 MB chunk); 768 leaves a margin."""


MEMORY_CHECK_FROM_BYTES = 32 * 2**20
"""Runs needing less than this (32 MiB: ~43 000 steps) are not checked against the free
memory (reading ``/proc/meminfo`` costs ~0.2 ms a run)."""


def available_memory_bytes() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` [bytes], or ``None`` where there is none."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_run_memory(n_steps: int, runs: int = 1, what: str = "the run") -> None:
    """Refuse (``ValueError``, before any work) a run whose logs would not fit in memory.

    Args:
        n_steps: physics steps of one run (``(duration_s + hold_s) / dt_s``).
        runs: runs held in memory at once (e.g. pool workers).
        what: how to name it in the message.
    """
    need = (n_steps + 1) * BYTES_PER_STEP * runs
    if need < MEMORY_CHECK_FROM_BYTES:  # too small to matter: skip reading /proc/meminfo
        return
    have = available_memory_bytes()
    if have is not None and need > 0.8 * have:
        raise ValueError(
            f"{what} needs about {need / 1e9:.3g} GB of memory for its logs "
            f"({n_steps:.4g} steps{f' x {runs} at once' if runs > 1 else ''}) but "
            f"{have / 1e9:.3g} GB is available: shorten it (--duration/--hold, duration_s/"
            "hold_s) or take larger steps (--dt, dt_s)")


_WARNINGS = threading.local()
"""``messages``: MuJoCo's warnings in this thread since :func:`mujoco_warnings_routed` began."""


def _collect_warning(message: str) -> None:
    msgs = getattr(_WARNINGS, "messages", None)
    if msgs is None:  # a warning from a thread outside any run: keep it, in Python

        warnings.warn(f"MuJoCo: {message}", RuntimeWarning, stacklevel=2)
    elif len(msgs) < 100:
        msgs.append(str(message))


@contextlib.contextmanager
def mujoco_warnings_routed() -> Iterator[list[str]]:
    """Route MuJoCo's warnings into Python for the duration of a run (this thread).

    MuJoCo's default handler prints ``WARNING: ...`` to stdout and appends to
    ``MUJOCO_LOG.TXT`` in the current directory; inside this block its messages are
    collected instead (yielded; also what :func:`check_block` names in its error), so a
    diverging run writes nothing outside its output folder and fails with one message.
    The previous handler is restored afterwards. MuJoCo's handler is process-global:
    runs in other threads meanwhile report into their own (thread-local) lists.
    """
    previous = mujoco.get_mju_user_warning()
    outer = getattr(_WARNINGS, "messages", None)
    _WARNINGS.messages = []
    mujoco.set_mju_user_warning(_collect_warning)
    try:
        yield _WARNINGS.messages
    finally:
        _WARNINGS.messages = outer
        if outer is None:
            mujoco.set_mju_user_warning(previous)


_MJ_WHERE = re.compile(r"\b(ACTUATOR|DOF)\s+(\d+)")


def _name_joints(message: str) -> str:
    """MuJoCo's message with ``ACTUATOR i``/``DOF i`` named (actuator i drives joint i)."""
    def repl(m: re.Match) -> str:
        i = int(m.group(2))
        if 0 <= i < len(params.JOINT_NAMES):
            return f"{m.group(1).lower()} {i} (joint {params.JOINT_NAMES[i]})"
        return m.group(0)

    return _MJ_WHERE.sub(repl, " ".join(message.split()))


def check_block(data: mujoco.MjData, state: NDArray, lo: int, hi: int, time_s: NDArray) -> None:
    """Raise :class:`SimulationDiverged` if rows lo..hi are not finite or MuJoCo warned.

    Args:
        data: the plant's data (its ``qacc`` and warning counters are checked).
        state: (n+1, 2, 6) log of ``(q, qd)``; rows ``lo..hi-1`` are checked.
        lo, hi: the row range.
        time_s: sample times [s] (for the message).
    """
    # Cheap test first: a finite sum means every term is finite (an overflow to inf only
    # sends a healthy block to the exact test below).
    if math.isfinite(float(state[lo:hi].sum()) + float(data.qacc.sum())) \
            and not np.count_nonzero(data.warning.number):
        return
    log_q, log_qd = state[:, 0], state[:, 1]
    block = np.concatenate([log_q[lo:hi], log_qd[lo:hi]], axis=1)
    state_ok = np.isfinite(block).all() and math.isfinite(float(np.sum(data.qacc)))
    warned = np.flatnonzero(data.warning.number)
    if state_ok and warned.size == 0:
        return
    if not state_ok:
        bad_rows = np.flatnonzero(~np.isfinite(block).all(axis=1))
        k = lo + int(bad_rows[0]) if bad_rows.size else hi - 1
        cols = np.flatnonzero(~np.isfinite(block[k - lo])) if bad_rows.size else \
            np.flatnonzero(~np.isfinite(data.qacc))
        joint = params.JOINT_NAMES[int(cols[0]) % 6] if cols.size else "?"
        k_ok = max(k - 1, 0)
        first = _first_warning()
        raise SimulationDiverged(
            f"simulation diverged at t = {time_s[k]:.4f} s: joint {joint} became non-finite"
            f"{first}; last finite state at t = {time_s[k_ok]:.4f} s: "
            f"q = {np.round(log_q[k_ok], 4).tolist()} rad, "
            f"qd = {np.round(log_qd[k_ok], 4).tolist()} rad/s"
        )
    names = [mujoco.mjtWarning(int(i)).name for i in warned]
    k = hi - 1
    first = _first_warning()
    if first:
        where = first
    else:
        worst = int(np.argmax(np.abs(log_qd[k])))
        where = f"; largest velocity on joint {params.JOINT_NAMES[worst]}"
    raise SimulationDiverged(
        f"MuJoCo warned ({', '.join(names)}) between t = {time_s[lo]:.4f} and "
        f"{time_s[k]:.4f} s{where}; "
        f"state at t = {time_s[k]:.4f} s: q = {np.round(log_q[k], 4).tolist()} rad, "
        f"qd = {np.round(log_qd[k], 4).tolist()} rad/s"
    )


def _first_warning() -> str:
    """``"; first MuJoCo warning: ..."`` (joints named) if one was routed, else ``""``."""
    msgs = getattr(_WARNINGS, "messages", None)
    if not msgs:
        return ""
    return f"; first MuJoCo warning: {_name_joints(msgs[0]).rstrip('.')}"


@contextlib.contextmanager
def mujoco_warnings_collected() -> Iterator[list[str]]:
    """Collect MuJoCo's warnings during a batch, from every thread (the batch's worker
    threads warn for the simulations they step): a diverging run's "Nan, Inf or huge value"
    is expected, and it is reported through the run's status and message, not printed, not
    appended to ./MUJOCO_LOG.TXT and not raised as a Python warning. MuJoCo's handler is
    process-global: the previous one is restored afterwards."""
    messages: list[str] = []

    def collect(message: str) -> None:
        if len(messages) < 100:
            messages.append(str(message))

    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(collect)
    try:
        yield messages
    finally:
        mujoco.set_mju_user_warning(previous)


def diverged_message(q: NDArray, qd: NDArray, t: NDArray, qacc: NDArray,
                      warned: list[str], prev: tuple[NDArray, NDArray, float] | None) -> str:
    """The serial loop's divergence message for one run's block (rows of q, qd at t)."""
    block = np.concatenate([q, qd], axis=1)
    finite_rows = np.isfinite(block).all(axis=1)
    if not finite_rows.all() or not np.all(np.isfinite(qacc)):
        if not finite_rows.all():
            k = int(np.flatnonzero(~finite_rows)[0])
            cols = np.flatnonzero(~np.isfinite(block[k]))
        else:
            k = len(t) - 1
            cols = np.flatnonzero(~np.isfinite(qacc))
        joint = params.JOINT_NAMES[int(cols[0]) % 6] if cols.size else "?"
        if k > 0:
            q_ok, qd_ok, t_ok = q[k - 1], qd[k - 1], t[k - 1]
        elif prev is not None:
            q_ok, qd_ok, t_ok = prev
        else:
            q_ok, qd_ok, t_ok = q[0], qd[0], t[0]
        return (f"simulation diverged at t = {t[k]:.4f} s: joint {joint} became non-finite; "
                f"last finite state at t = {t_ok:.4f} s: "
                f"q = {np.round(q_ok, 4).tolist()} rad, "
                f"qd = {np.round(qd_ok, 4).tolist()} rad/s")
    k = len(t) - 1
    worst = int(np.argmax(np.abs(qd[k])))
    return (f"MuJoCo warned ({', '.join(warned)}) between t = {t[0]:.4f} and "
            f"{t[k]:.4f} s; largest velocity on joint {params.JOINT_NAMES[worst]}; "
            f"state at t = {t[k]:.4f} s: q = {np.round(q[k], 4).tolist()} rad, "
            f"qd = {np.round(qd[k], 4).tolist()} rad/s")
