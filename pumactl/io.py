"""Safe input and output: data files read as data only, atomic writes, output directories
that never clobber a user's files.

Every file pumactl writes goes through :func:`atomic_write_bytes` (or :func:`atomic_path`):
the content is written to a temporary file in the destination directory and moved into place
with ``os.replace``, so an interrupted run leaves either the old file or the new one, never a
half-written one.

Every JSON file pumactl reads from a user (``--params``, ``--hardware FILE.json``) goes
through :func:`read_json_file`: a regular file only (a FIFO would block, ``/dev/zero`` would
fill memory), at most :data:`MAX_INPUT_BYTES`, strict JSON (no ``NaN``/``Infinity``), nesting
within what the parser can take; anything else is one ``ValueError`` naming the file.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import stat
import time
import uuid
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

MAX_INPUT_BYTES: int = 16 * 2**20
"""Largest JSON input file read [bytes] (a parameter or hardware file is a few hundred)."""


PROGRESS_LOG_EVERY_S: float = 5.0
"""Where stderr is not a terminal (a log, CI, a pipe), a long command's progress is a line on
stderr at most this often [s] (and one at the end) instead of a redrawn bar: a video's
frames, a tune's or a bench's runs."""


class ProgressLines:
    """Progress as lines on stderr, for where stderr is not a terminal: ``desc: done/total
    units (p %), t s[, label]`` (``desc: done units, t s`` when the total is unknown) at most
    every :data:`PROGRESS_LOG_EVERY_S`, at once when the last of ``total`` is done, and at
    :meth:`close` if something was done since the last line; never a line for nothing done."""

    def __init__(self, desc: str, total: int | None, units: str) -> None:
        self.desc, self.total, self.units = desc, total, units
        self.start = time.monotonic()
        self.next = self.start + PROGRESS_LOG_EVERY_S
        self.done, self.label, self.logged = 0, "", 0

    def update(self, done: int, label: str = "") -> None:
        self.done, self.label = done, label
        now = time.monotonic()
        if now >= self.next or (self.total and done >= self.total):
            self._line(now)

    def close(self) -> None:
        self._line(time.monotonic())

    def _line(self, now: float) -> None:
        if self.done == self.logged:
            return
        self.logged = self.done
        import sys  # here: the module's other users write no progress

        of = f"/{self.total}" if self.total else ""
        pct = f" ({100 * self.done / self.total:.0f} %)" if self.total else ""
        label = f", {self.label}" if self.label else ""
        print(f"{self.desc}: {self.done}{of} {self.units}{pct}, {now - self.start:.0f} s{label}",
              file=sys.stderr, flush=True)
        self.next = now + PROGRESS_LOG_EVERY_S


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"non-finite number {name} is not allowed")


def plain_json(obj: Any) -> Any:
    """``obj`` with every non-finite float as ``None`` and numpy values as Python ones: what
    strict JSON (RFC 8259, no ``NaN``/``Infinity``) can hold."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): plain_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain_json(v) for v in obj]
    if isinstance(obj, (str, int, bool)) or obj is None:
        return obj
    tolist = getattr(obj, "tolist", None)  # numpy scalars and arrays
    if callable(tolist):
        return plain_json(tolist())
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj  # json.dumps says what it cannot encode


def json_text(obj: Any, *, indent: int | None = None) -> str:
    """``obj`` as strict JSON (RFC 8259): non-finite numbers become ``null`` (see
    :func:`plain_json`), never the ``NaN``/``Infinity`` that ``json.dumps`` writes."""
    return json.dumps(plain_json(obj), indent=indent, allow_nan=False)


def read_regular_bytes(path: str | Path, what: str, *, limit: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of ``path`` if it is a regular file of at most ``limit`` bytes.

    The file is opened without blocking (a FIFO or a device is refused before anything is
    read from it) and checked with ``fstat`` on the open descriptor.

    Raises:
        ValueError: missing, unreadable, not a regular file, or larger than ``limit``; the
            message names ``what`` and the path.
    """
    name = str(path)
    try:  # refused before it is opened (a FIFO, a device), then checked again once open
        _check_regular(os.stat(path), what, name)
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise ValueError(f"cannot read {what} {name!r}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        _check_regular(st, what, name)
        if st.st_size > limit:
            raise ValueError(f"{what} {name!r} is {st.st_size:,} bytes; at most {limit:,} "
                             "are read")
        chunks, size = [], 0
        while True:
            try:
                chunk = os.read(fd, 1 << 20)
            except OSError as exc:
                raise ValueError(f"cannot read {what} {name!r}: "
                                 f"{exc.strerror or exc}") from None
            if not chunk:
                break
            size += len(chunk)
            if size > limit:  # grew while being read
                raise ValueError(f"{what} {name!r} is larger than {limit:,} bytes")
            chunks.append(chunk)
        return b"".join(chunks)
    finally:
        os.close(fd)


def _check_regular(st: os.stat_result, what: str, name: str) -> None:
    if not stat.S_ISREG(st.st_mode):
        kind = ("a directory" if stat.S_ISDIR(st.st_mode) else
                "a FIFO" if stat.S_ISFIFO(st.st_mode) else
                "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else
                "a socket" if stat.S_ISSOCK(st.st_mode) else "not a file")
        raise ValueError(f"{what} {name!r} is {kind}, not a regular file")


def read_regular_text(path: str | Path, what: str, *, limit: int = MAX_INPUT_BYTES) -> str:
    """The UTF-8 text of ``path`` (see :func:`read_regular_bytes`), or ``ValueError`` naming
    ``what``, the path and the first byte that is not UTF-8 (never the file's content)."""
    data = read_regular_bytes(path, what, limit=limit)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{what} {str(path)!r} is not UTF-8 text ({exc.reason} at byte "
                         f"{exc.start})") from None


def read_json_file(path: str | Path, what: str = "file") -> Any:
    """The parsed JSON of ``path`` (see the module docstring), or ``ValueError``.

    Parsing never runs code or imports anything; ``NaN``/``Infinity`` and nesting deeper
    than the parser's recursion limit are refused as bad input.
    """
    name = str(path)
    data = read_regular_bytes(path, what)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{what} {name!r} is not UTF-8 text ({exc.reason} at byte "
                         f"{exc.start})") from None
    try:
        return json.loads(text, parse_constant=_refuse_constant)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what} {name!r} is not valid JSON: {exc.msg} at line "
                         f"{exc.lineno}") from None
    except RecursionError:
        raise ValueError(f"{what} {name!r} is nested too deeply to be read") from None
    except ValueError as exc:
        raise ValueError(f"{what} {name!r}: {exc}") from None


class OutputExistsError(FileExistsError):
    """An output file or directory exists and overwriting was not allowed."""


class OutputBusyError(OutputExistsError, RuntimeError):
    """Another pumactl process is writing to the same output (a refusal before any work:
    exit status 2 on the command line; also a ``RuntimeError`` for the API)."""


@contextlib.contextmanager
def locked_dir(folder: str | Path, what: str) -> Iterator[None]:
    """Hold an exclusive lock on the directory ``folder`` (``flock`` on the directory itself:
    no lock file is left behind) while the body runs; released when the process dies.

    Raises:
        OutputBusyError: another process holds it (says what and where).
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: no lock
        yield
        return
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise OutputBusyError(f"another {what} is running in {str(folder)!r}; wait for it "
                                  "to finish or choose another --out") from None
        yield
    finally:
        os.close(fd)  # releases the lock


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file + ``os.replace``)."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path`` (same suffix); move it into place on success.

    The temporary file is removed if the body raises, so no partial output is left behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_partials(path.parent)
    while True:
        tmp = partial_name(path)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0),
                         0o600)
            break
        except FileExistsError:  # pragma: no cover - 40 random bits taken
            continue
    os.close(fd)
    try:
        yield tmp
        # mkstemp makes the file 0600; a finished file gets the mode open() would give it
        # (0666 less the umask), or keeps the mode of the file it replaces.
        try:
            mode = path.stat().st_mode & 0o7777
        except FileNotFoundError:
            mode = 0o666 & ~_umask()
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


_STEM_IN_PARTIAL = 64
"""Characters of a file's stem kept in its temporary name (a 250-byte name plus the
temporary suffix would pass the file system's 255-byte limit)."""
PARTIAL_RE = re.compile(r"^\..+\.(?:(?P<pid>\d+)-)?[0-9a-f]{10}\.partial(?:-[0-9a-z]+)?"
                        r"(?:\.[0-9A-Za-z]{1,16})?$")
"""Our own temporary files: ``.NAME.<pid>-<hex>.partial[-k][.suffix]`` (``<pid>-`` absent in
files of older versions). Only names of this form are ever cleaned up."""
STALE_PARTIAL_S = 600.0
"""A partial without a live owner, or (no pid in its name) untouched this long [s], is
stale."""


def partial_name(target: Path, tag: str = "") -> Path:
    """A fresh temporary name beside ``target``: ``.<stem>.<pid>-<hex>.partial<tag><suffix>``
    (the stem cut to 64 characters)."""
    suffix = target.suffix[:17] if not tag.endswith(".txt") else ""
    return target.with_name(f".{target.stem[:_STEM_IN_PARTIAL]}.{os.getpid()}-"
                            f"{uuid.uuid4().hex[:10]}.partial{tag}{suffix}")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def clean_stale_partials(folder: str | os.PathLike[str]) -> list[Path]:
    """Remove our own stale temporary files from ``folder`` (left by a killed run: SIGKILL
    gives no chance to clean up).

    A file is ours when its name has the form of :data:`PARTIAL_RE`; it is stale when the
    process named in it is gone, or (older names without a process id) when it has not been
    modified for :data:`STALE_PARTIAL_S` seconds. Anything else is left alone.

    Returns:
        The files removed.
    """
    removed: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        match = PARTIAL_RE.match(entry.name)
        if match is None or not entry.is_file(follow_symlinks=False):
            continue
        pid = match.group("pid")
        try:
            age = now - entry.stat(follow_symlinks=False).st_mtime
        except OSError:
            continue
        stale = (not _pid_alive(int(pid))) if pid is not None else age > STALE_PARTIAL_S
        if pid is not None and int(pid) == os.getpid():
            stale = False
        if stale:
            try:
                os.unlink(entry.path)
                removed.append(Path(entry.path))
            except OSError:
                pass
    return removed


def _umask() -> int:
    """The process's umask (read from /proc where possible: setting it is not thread-safe)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)  # pragma: no cover - no /proc
    os.umask(old)
    return old


def prepare_output_dir(out: str | Path, names: list[str] | tuple[str, ...] = (),
                       *, overwrite: bool = False) -> Path:
    """Create ``out`` and check that none of ``names`` exist in it unless ``overwrite``.

    Raises:
        OutputExistsError: a file that would be written already exists (names it and says to
            pass ``--overwrite`` or choose another directory).
        ValueError: ``out`` exists and is not a directory.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output directory {str(out)!r} exists and is not a directory")
    if not overwrite:
        clash = [n for n in names if (out / n).exists()]
        if clash:
            raise OutputExistsError(
                f"{out / clash[0]} already exists ({len(clash)} output file(s) would be "
                "replaced); pass --overwrite or choose another --out directory"
            )
    out.mkdir(parents=True, exist_ok=True)
    return out
