"""Where a result came from: package versions, the git commit, the command line, the machine.

Written beside results (``simulate --out``'s ``run.json``, reports) so that a number can be
traced to the code and the machine that produced it.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["cpu_name", "git_commit", "package_versions", "provenance", "usable_cores"]

PACKAGES = ("pumactl", "mujoco", "numpy", "scipy", "scikit-fuzzy", "matplotlib", "mediapy",
            "optuna")


def package_versions() -> dict[str, str | None]:
    """Installed version of each of :data:`PACKAGES` (``None`` if absent)."""
    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity; every logical core where the OS has
    no affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``; :func:`platform.processor` elsewhere), or
    ``"unknown"``."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("model name", "Hardware", "Processor") and value.strip():
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def git_commit(path: str | Path | None = None) -> str | None:
    """The commit of the git checkout holding pumactl (``+dirty`` if it has changes), or
    ``None`` when pumactl is not run from a checkout (a wheel) or git is missing."""
    here = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        top = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"],
                             capture_output=True, text=True, timeout=5)
        if top.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    commit = top.stdout.strip()
    return commit + ("+dirty" if dirty.stdout.strip() else "")


def provenance() -> dict[str, Any]:
    """Versions, commit, command line, machine and time (JSON-ready)."""
    return {
        "versions": package_versions(),
        "python": platform.python_version(),
        "git_commit": git_commit(),
        "command": [Path(sys.argv[0]).name, *sys.argv[1:]] if sys.argv else [],
        "machine": {"platform": platform.platform(), "processor": platform.machine(),
                    "cpus": os.cpu_count()},
        "time_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
