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

    restore_sigterm = None
    hook = sys.unraisablehook
    if threading.current_thread() is threading.main_thread() \
            and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        restore_sigterm = signal.signal(signal.SIGTERM, _on_sigterm)

        def unraisable(info: Any) -> None:
            # SIGTERM landed inside a callback Python cannot raise from (a weakref or
            # __del__): re-arm and deliver it again, so it is raised where it can be.
            if isinstance(info.exc_value, Terminated):
                import os

                signal.signal(signal.SIGTERM, _on_sigterm)
                os.kill(os.getpid(), signal.SIGTERM)
                return
            hook(info)

        sys.unraisablehook = unraisable
    shown = warnings.showwarning
    warnings.showwarning = _warning_line
    # A terminal or pipe whose encoding cannot show "°" or "·" (PYTHONIOENCODING=ascii, a C
    # locale): escape such characters instead of failing after the run with the table lost.
    handlers = {s: _set_errors(s, "backslashreplace") for s in (sys.stdout, sys.stderr)}
    try:
        return _main(argv)
    finally:
        for stream, old in handlers.items():
            _set_errors(stream, old)
        warnings.showwarning = shown
        sys.unraisablehook = hook
        if restore_sigterm is not None:
            signal.signal(signal.SIGTERM, restore_sigterm)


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
                # user law's print) goes to stderr
                args.stdout = sys.stdout
                with contextlib.redirect_stdout(sys.stderr):
                    return int(args.func(args))
            return int(args.func(args))
    except UsageError as exc:
        print(f"{exc.prog or _prog(argv)}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # e.g. piped into `head`
        return EXIT_OK
    except KeyboardInterrupt:
        print(f"{_prog(argv)}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SystemExit as exc:  # Terminated, or the sweep's SweepTerminated (both 143)
        if exc.code != EXIT_TERMINATED:
            raise
        return _terminated(argv)
    except Exception as exc:
        if _by_sigterm(exc):  # a SIGTERM an extension wrapped (sigterm.SIGTERM_DEFER_MAX_S)
            return _terminated(argv)
        if isinstance(exc, (ValueError, OutputExistsError, ImportError)):
            # bad input; or an optional dependency missing: says what to install
            print(f"{_prog(argv)}: error: {one_line(exc)}", file=sys.stderr)
            return EXIT_USAGE
        return _failed(argv, exc)  # a failed run: one line, no traceback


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
