"""The ``pumactl`` command's entry point: :func:`main` parses the command line, runs the
command and turns every way it can end (bad usage, a failed run, Ctrl-C, SIGTERM, a closed
pipe) into one line on stderr and an exit code (:mod:`pumactl.cli.errors`).
"""

from __future__ import annotations

import re
import sys
from collections.abc import Sequence
from typing import Any

from pumactl import sigterm  # (standard library only: cheap)
from pumactl.cli import output, parser
from pumactl.cli.errors import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_TERMINATED,
    EXIT_USAGE,
    UsageError,
    one_line,
)
from pumactl.io import OutputExistsError  # (standard library only: cheap)

INTERRUPT_GRACE_S: float = 5.0
"""After Ctrl-C (SIGINT), the longest a command may take to clean up and end [s]; then it is
stopped (exit 130) whatever a plugin does: a law that swallows the ``KeyboardInterrupt``
or is stuck in C. A second Ctrl-C stops it at once."""


class _Interrupt:
    """Ctrl-C as the command sees it: when the first SIGINT came, and a watchdog that ends the
    process :data:`INTERRUPT_GRACE_S` after it if the command has not ended by then."""

    def __init__(self, prog: str) -> None:
        import threading

        self.prog = prog
        self.at: float | None = None  # time.monotonic() of the first SIGINT
        self.redeliver = False  # the next SIGINT is ours (a lost KeyboardInterrupt again)
        self.done = threading.Event()

    def handler(self, signum: int, frame: Any) -> None:
        import threading
        import time

        if self.at is not None and not self.redeliver:
            self.stop()  # a second Ctrl-C: a hard stop
        self.redeliver = False
        if self.at is None:
            self.at = time.monotonic()
            threading.Thread(target=self._watch, name="pumactl-interrupt-watchdog",
                             daemon=True).start()
        if sigterm.deferred(signum, frame):  # inside an import or a pool worker's start:
            self.redeliver = True  # raised there it would be wrapped or lost; sent again
            return
        raise KeyboardInterrupt

    def _watch(self) -> None:
        if not self.done.wait(INTERRUPT_GRACE_S):
            self.stop()

    def stop(self) -> None:
        """One line and exit 130 now: no clean-up runs (the outputs are written atomically,
        the locks die with the process, pool workers follow their parent)."""
        import os

        try:
            sys.stderr.flush()
            os.write(2, f"{self.prog}: interrupted\n".encode())
        finally:
            os._exit(EXIT_INTERRUPTED)


_interrupt: _Interrupt | None = None  # the running main()'s, for _main


class Terminated(SystemExit):
    """SIGTERM (e.g. from ``timeout`` or ``kill``): clean up, one line, exit 143."""

    def __init__(self) -> None:
        super().__init__(EXIT_TERMINATED)


def _on_sigterm(signum: int, frame: Any) -> None:
    import signal

    if sigterm.deferred(signum, frame):  # inside an import or a pool worker's start
        return
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once: let the clean-up run
    raise Terminated()


def _by_sigterm(exc: BaseException | None) -> bool:
    """Whether ``exc`` was caused by a :class:`Terminated` (or the sweep's
    ``SweepTerminated``) that an extension wrapped, e.g. pybind11's
    ``ImportError("initialization failed")``."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, SystemExit) and exc.code == EXIT_TERMINATED:
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _warning_line(message: Any, category: type, filename: str, lineno: int,
                  file: Any = None, line: str | None = None) -> None:
    """Show a warning as one line on stderr (not Python's two-line format)."""
    print(f"pumactl: warning: {one_line(message)}", file=file or sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pumactl`` console script."""
    import signal
    import threading
    import warnings

    global _interrupt
    restore_sigterm = restore_sigint = None
    interrupt = _Interrupt(_prog(argv))
    hook = sys.unraisablehook
    main_thread = threading.current_thread() is threading.main_thread()
    if main_thread and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        restore_sigterm = signal.signal(signal.SIGTERM, _on_sigterm)
    if main_thread and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        restore_sigint = signal.signal(signal.SIGINT, interrupt.handler)
        _interrupt = interrupt

    def unraisable(info: Any) -> None:
        # SIGTERM or Ctrl-C landed inside a callback Python cannot raise from (a weakref or
        # __del__): re-arm and deliver it again, so it is raised where it can be. Sent from
        # a timer thread, not here: a signal a thread sends itself is handled at its next
        # bytecode, still inside this hook, where the handler's exception would be printed
        # as "Exception ignored in sys.unraisablehook" with a traceback.
        if isinstance(info.exc_value, Terminated) and restore_sigterm is not None:
            signal.signal(signal.SIGTERM, _on_sigterm)
            sigterm.send_later(signal.SIGTERM)
            return
        if isinstance(info.exc_value, KeyboardInterrupt) and restore_sigint is not None:
            interrupt.redeliver = True
            sigterm.send_later(signal.SIGINT)
            return
        hook(info)

    if restore_sigterm is not None or restore_sigint is not None:
        sys.unraisablehook = unraisable
    shown = warnings.showwarning
    warnings.showwarning = _warning_line
    # A terminal or pipe whose encoding cannot show "°" or "·" (PYTHONIOENCODING=ascii, a C
    # locale): escape such characters instead of failing after the run with the table lost.
    handlers = {s: _set_errors(s, "backslashreplace") for s in (sys.stdout, sys.stderr)}
    try:
        return _main(argv)
    finally:
        interrupt.done.set()
        _interrupt = None
        for stream, old in handlers.items():
            _set_errors(stream, old)
        warnings.showwarning = shown
        sys.unraisablehook = hook
        if restore_sigterm is not None:
            signal.signal(signal.SIGTERM, restore_sigterm)
        if restore_sigint is not None:
            signal.signal(signal.SIGINT, restore_sigint)


def _set_errors(stream: Any, handler: str | None) -> str | None:
    """Set a text stream's encoding error handler; the old one (``None``: not settable)."""
    old = getattr(stream, "errors", None)
    if handler is None or old is None or old == handler or old == "surrogateescape" \
            or not callable(getattr(stream, "reconfigure", None)):
        return None
    try:
        stream.reconfigure(errors=handler)
    except (ValueError, OSError, AttributeError):
        return None
    return old


def _main(argv: Sequence[str] | None) -> int:
    import contextlib

    try:  # every import inside: Ctrl-C at any moment is one line and exit 130
        top = parser.build_parser()
        args = top.parse_args(argv)
        # the command line as given (for the provenance of reports), also when called as
        # main([...]) from Python
        args.argv = ["pumactl", *(sys.argv[1:] if argv is None else argv)]
        if args.command is None:
            top.print_help(sys.stderr)
            return EXIT_USAGE
        output.check_out(args)
        with contextlib.ExitStack() as args.exit_stack:  # the output locks (output.hold_out)
            if getattr(args, "json", False):
                # stdout holds the one JSON document: anything else printed meanwhile (a
                # user law's print, a write to descriptor 1, a pool worker's) goes to stderr
                with output.json_stdout(args), contextlib.redirect_stdout(sys.stderr):
                    code = int(args.func(args))
            else:
                code = int(args.func(args))
        if _was_interrupted():  # a plugin swallowed the KeyboardInterrupt: still 130
            return _interrupted(argv)
        return code
    except UsageError as exc:
        if _was_interrupted():
            return _interrupted(argv)
        print(f"{exc.prog or _prog(argv)}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # e.g. piped into `head`
        return EXIT_OK
    except KeyboardInterrupt:
        return _interrupted(argv)
    except SystemExit as exc:  # Terminated, or the sweep's SweepTerminated (both 143)
        if exc.code != EXIT_TERMINATED:
            raise
        return _terminated(argv)
    except Exception as exc:
        if _by_sigterm(exc):  # a SIGTERM an extension wrapped (sigterm.SIGTERM_DEFER_MAX_S)
            return _terminated(argv)
        if _was_interrupted() or _caused_by(exc, KeyboardInterrupt):
            return _interrupted(argv)  # e.g. pybind11's ImportError("initialization failed")
        if isinstance(exc, (ValueError, OutputExistsError, ImportError)):
            # bad input; or an optional dependency missing: says what to install
            print(f"{_prog(argv)}: error: {one_line(exc)}", file=sys.stderr)
            return EXIT_USAGE
        return _failed(argv, exc)  # a failed run: one line, no traceback


def _was_interrupted() -> bool:
    """Whether a Ctrl-C came during the running :func:`main` (even if a plugin swallowed its
    ``KeyboardInterrupt``)."""
    return _interrupt is not None and _interrupt.at is not None


def _caused_by(exc: BaseException | None, kind: type) -> bool:
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, kind):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _interrupted(argv: Sequence[str] | None) -> int:
    print(f"{_prog(argv)}: interrupted", file=sys.stderr)
    return EXIT_INTERRUPTED


def _terminated(argv: Sequence[str] | None) -> int:
    print(f"{_prog(argv)}: terminated", file=sys.stderr)
    return EXIT_TERMINATED


def _failed(argv: Sequence[str] | None, exc: BaseException) -> int:
    print(f"{_prog(argv)}: failed: {type(exc).__name__}: {one_line(exc)}", file=sys.stderr)
    return EXIT_FAILED


def _prog(argv: Sequence[str] | None) -> str:
    """``pumactl COMMAND`` for messages (``pumactl`` when no command was given)."""
    words = list(sys.argv[1:] if argv is None else argv)
    command = next((w for w in words if not w.startswith("-")), None)
    return f"pumactl {command}" if command and re.fullmatch(r"[a-z-]+", command) else "pumactl"
