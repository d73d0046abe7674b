"""The ``pumactl`` command, one module per command.

* :mod:`pumactl.cli.app` — :func:`main`, the entry point, and how every way a command can end
  becomes one line on stderr and an exit code;
* :mod:`pumactl.cli.errors` — the exit codes and :class:`UsageError`;
* :mod:`pumactl.cli.parser` — :func:`build_parser`, from the command modules;
* :mod:`pumactl.cli.options` — the option groups and value types several commands share;
* :mod:`pumactl.cli.settings` — from the parsed options to the library's objects;
* :mod:`pumactl.cli.output` — JSON on stdout, tables, progress bars, output checks;
* ``pumactl.cli.simulate``, ``bench``, ``reproduce``, ``video``, ``view``, ``surface``,
  ``sweep``, ``tune``, ``study``, ``perf`` — each command's options and handler side by side.

Exit codes: 0 success, 2 bad usage (one line on stderr), 1 a failed run (one line on stderr),
130 interrupted, 143 terminated. Importing this package loads no numpy, so that Ctrl-C while
the command starts is handled by :func:`main`.
"""

from __future__ import annotations

from pumactl.cli.app import Terminated, main
from pumactl.cli.errors import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_TERMINATED,
    EXIT_USAGE,
    UsageError,
)
from pumactl.cli.parser import build_parser

__all__ = ["EXIT_FAILED", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_TERMINATED", "EXIT_USAGE",
           "Terminated", "UsageError", "build_parser", "main"]
