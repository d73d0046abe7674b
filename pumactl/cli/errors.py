"""What an error of the ``pumactl`` command is: the exit codes, :class:`UsageError` (bad usage,
one line and exit 2) and the one-line form of a message.

Exit codes: 0 success, 2 bad usage (one line on stderr), 1 a failed run (one line on stderr),
130 interrupted (Ctrl-C), 143 terminated (SIGTERM).
"""

from __future__ import annotations

import argparse
import re
from typing import Any

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_TERMINATED = 143  # 128 + SIGTERM


def one_line(text: Any) -> str:
    """:func:`pumactl._validate.one_line`, imported when first needed: this module loads
    no numpy, so that Ctrl-C while the command starts is handled by :func:`pumactl.cli.app.main`."""
    from pumactl._validate import one_line as _impl

    return _impl(text)


class UsageError(Exception):
    """Bad usage: reported as one line on stderr with exit status 2.

    A message that starts with ``"pumactl COMMAND: "`` has that prefix taken as the
    command; :func:`pumactl.cli.app.main` prints every error as ``pumactl COMMAND: error: MESSAGE``.
    """

    def __init__(self, message: str, prog: str | None = None) -> None:
        m = re.match(r"^(pumactl(?: [a-z-]+)?): (.*)$", message, re.S)
        if prog is None and m:
            prog, message = m.group(1), m.group(2)
        super().__init__(message)
        self.prog = prog


def usage(args: argparse.Namespace, message: str) -> UsageError:
    """A :class:`UsageError` of ``args``' command: ``pumactl COMMAND: message``."""
    return UsageError(f"pumactl {args.command}: {message}")
