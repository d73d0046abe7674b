"""What the commands show and write besides their results: the one JSON document of
``--json``, the metrics table, progress bars on stderr, and the checks that an output place can
take the files before a long run.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pumactl.cli.errors import UsageError, one_line, usage


def check_can_render(args: argparse.Namespace) -> None:
    """An OpenGL backend and ffmpeg are there: a video fails before the runs, not after."""
    from pumactl._gl import RenderError, ensure_gl_backend

    try:
        ensure_gl_backend()
        from pumactl.render import ffmpeg_exe

        ffmpeg_exe()
    except RenderError as exc:
        raise usage(args, f"cannot write a video here: {one_line(exc)}") from None


def check_writable_dir(folder: Path, command: str, opt: str) -> None:
    """Create ``folder`` and check it can take a file now, not after a long run."""
    import os

    if folder.exists() and not folder.is_dir():
        raise UsageError(f"pumactl {command}: {opt}: {str(folder)!r} is not a directory")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"pumactl {command}: {opt}: cannot create {str(folder)!r}: "
                         f"{exc.strerror}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"pumactl {command}: {opt}: {str(folder)!r} is not writable")


def metrics_table(report: dict[str, Any]) -> str:
    """A short human-readable table of a run's metrics (errors in degrees, torque in N·m)."""
    import math

    deg = 180.0 / math.pi
    rows = [
        ("RMS error [deg]", "rms_error_rad", deg),
        ("max |e| [deg]", "max_abs_error_rad", deg),
        ("IAE [deg·s]", "iae_rad_s", deg),
        ("steady-state e [deg]", "steady_state_error_rad", deg),
        ("final e [deg]", "final_error_rad", deg),
        ("RMS torque [N·m]", "rms_torque_nm", 1.0),
        ("peak torque [N·m]", "peak_torque_nm", 1.0),
    ]
    head = (f"{report['controller']} in scenario {report['scenario']!r}: "
            f"{report['duration_s']:g} s move + {report['hold_s']:g} s hold, "
            f"dt {report['dt_s']:g} s")
    lines = [head, f"{'':22s}" + "".join(f"{j:>11s}" for j in report["joints"])
             + f"{'overall':>11s}"]
    hw = report.get("hardware") or {}
    # what a profile with limits and encoders costs (nothing of it on ideal hardware)
    if hw.get("torque_limit_nm") is not None:
        rows.append(("saturation [%]", "saturation_fraction", 100.0))
    if hw.get("speed_limit_rad_s") is not None and "speed_limit_fraction" in report["metrics"]:
        rows.append(("over speed limit [%]", "speed_limit_fraction", 100.0))
    for label, key, scale in rows:
        vals = report["metrics"][key]
        lines.append(f"{label:22s}" + "".join(f"{v * scale:11.4g}" for v in vals)
                     + f"{report['overall'][key] * scale:11.4g}")
    if hw.get("resolution_rad") is not None:
        lines.append(f"{'encoder LSB [deg]':22s}"
                     + "".join(f"{r * deg:11.4g}" for r in hw["resolution_rad"]))
    worst = report.get("worst_joint") or {}
    for key, what in (("saturation_fraction", "at a torque limit"),
                      ("speed_limit_fraction", "over its speed limit")):
        if worst.get(key):
            lines.append(f"most often {what}: {worst[key]}")
    tool = report.get("tool")
    if tool:
        where = ("flange" if not any(tool["tool_m"]) else
                 "tool point " + ",".join(f"{x * 1e3:g}" for x in tool["tool_m"]) + " mm")
        lines.append(f"at the {where}:{'RMS':>11s}{'max':>11s}{'final':>11s}")
        for label, kind in (("position error [mm]", "position_error_mm"),
                            ("orientation error [deg]", "orientation_error_deg")):
            lines.append(f"  {label:24s}" + "".join(
                f"{tool[f'{k}_{kind}']:11.4g}" for k in ("rms", "max", "final")))
    ref = report.get("reference")
    if ref:
        lines.insert(1, f"reference: {ref.get('label', ref['kind'])}")
    return "\n".join(lines)


class _Bar:
    """A tqdm progress bar on stderr driven by ``(done, total)`` callbacks."""

    def __init__(self, desc: str) -> None:
        self.desc = desc
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.desc, unit="step", unit_scale=True,
                            leave=False, file=sys.stderr, disable=None)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class _RunBar:
    """Progress over runs (or trials: ``unit``) on stderr: a tqdm bar on a terminal; where
    stderr is not one (a log, CI, a pipe) :class:`~pumactl.io.ProgressLines`; nothing for
    ``--json`` (``disable``)."""

    def __init__(self, desc: str, total: int, disable: bool, unit: str = "run") -> None:
        from tqdm import tqdm

        from pumactl.io import ProgressLines

        terminal = hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
        self.lines = None if disable or terminal else ProgressLines(desc, total, f"{unit}s")
        self.bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr,
                        disable=True if disable or self.lines else None)

    def update_to(self, done: int, label: str = "") -> None:
        self.bar.set_postfix_str(label, refresh=False)
        self.bar.update(done - self.bar.n)
        if self.lines:
            self.lines.update(done, label)

    def close(self) -> None:
        if self.lines:
            self.lines.close()
        self.bar.close()


def run_bar(desc: str, total: int, disable: bool = False, unit: str = "run") -> _RunBar:
    return _RunBar(desc, total, disable, unit)


def progress_bar(desc: str) -> _Bar:
    return _Bar(desc)


def print_json(args: argparse.Namespace, obj: Any) -> None:
    """Print ``obj`` as the one strict JSON document (RFC 8259) of a ``--json`` command on
    the real stdout (what the command's code printed meanwhile went to stderr)."""
    from pumactl.io import json_text

    out = getattr(args, "stdout", None) or sys.stdout
    print(json_text(obj), file=out, flush=True)


@contextlib.contextmanager
def json_stdout(args: argparse.Namespace) -> Iterator[None]:
    """While the body runs, file descriptor 1 is stderr's and ``args.stdout`` (where
    :func:`print_json` writes) the real stdout: a write to descriptor 1 (a C library's, a
    user law's ``os.write(1, ...)``, a process started meanwhile, such as a pool worker)
    cannot get into the JSON document. Where ``sys.stdout`` is not descriptor 1 (a test's
    capture), ``args.stdout`` is ``sys.stdout`` and the descriptors are left alone."""
    import os

    try:
        on_fd1 = sys.stdout.fileno() == 1
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is an OSError
        on_fd1 = False
    if not on_fd1:
        args.stdout = sys.stdout
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    args.stdout = open(os.dup(saved), "w", encoding=sys.stdout.encoding,  # noqa: SIM115
                       errors=sys.stdout.errors, closefd=True)
    try:
        yield
    finally:
        try:
            args.stdout.close()  # flushes the document
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def hold_out(args: argparse.Namespace, folder: Path) -> None:
    """Create ``folder`` and hold the one-writer lock on it until the command ends
    (:func:`pumactl.io.locked_dir`): another pumactl command writing there meanwhile is
    refused before it does any work (one line, exit 2), never left to replace this one's
    files. Called by every command that writes, right after its output checks."""
    from pumactl.io import locked_dir

    stack = getattr(args, "exit_stack", None)
    if stack is None:  # a handler called without main(): nobody to release a lock
        return
    folder.mkdir(parents=True, exist_ok=True)
    stack.enter_context(locked_dir(folder, f"pumactl {args.command}"))


def check_out(args: argparse.Namespace) -> None:
    """``--out`` must not lead through an existing file (``file/sub``): bad usage (2), not a
    failed run after the work is done."""
    out = getattr(args, "out", None)
    if not isinstance(out, Path):
        return
    for parent in out.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise usage(args, f"--out {str(out)!r}: {str(parent)!r} is not a directory")
            break
