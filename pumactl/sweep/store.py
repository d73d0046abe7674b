"""The results table: one CSV row per finished run, appended, flushed, locked, resumed."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import stat
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pumactl._validate import one_line
from pumactl.controllers.registry import REGISTRY, is_plugin_name
from pumactl.io import OutputBusyError, atomic_write_bytes
from pumactl.sweep.runs import MESSAGE_CHARS
from pumactl.sweep.spec import COLUMNS, INT_FIELDS, SPEC_FIELDS, STR_FIELDS, RunSpec, spec_key

# --------------------------------------------------------------------------------------------
# the results file


def _format(col: str, value: Any) -> str:
    if col in STR_FIELDS:
        return one_line(value, MESSAGE_CHARS) if col == "message" else str(value)
    if col in INT_FIELDS:
        return str(int(value))
    x = float(value)
    return "" if math.isnan(x) else repr(x)


def _parse(col: str, text: str) -> Any:
    if col in STR_FIELDS or col not in COLUMNS:
        return text
    if col in INT_FIELDS:
        return int(text)
    return math.nan if text == "" else float(text)


def typed_row(row: Mapping[str, Any]) -> dict[str, Any]:
    """``row`` as :func:`read_results` would read it back once written: every column
    through the writer's text (:func:`_format`) and the reader's type (:func:`_parse`), so
    a row kept in memory is the row a reader of the table gets, bit for bit (``repr`` of a
    float reads back exactly; an empty metric is NaN; the message cut to one line)."""
    return {c: _parse(c, _format(c, row[c])) for c in COLUMNS}


def _line(row: Mapping[str, Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_format(c, row[c]) for c in COLUMNS])
    return buf.getvalue()


def _header() -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(COLUMNS)
    return buf.getvalue()


def _not_ours(path: Path, what: str) -> ValueError:
    return ValueError(f"{path}:1: not a pumactl sweep table of this version ({what}); move it "
                      "away or choose another --out / out_csv")


REJECTED_SUFFIX = ".rejected"
"""Unreadable lines of ``NAME.csv`` are moved to ``NAME.csv.rejected`` (appended)."""

_STATUSES = ("ok", "diverged")


def _check_row(rec: list[str]) -> dict[str, Any]:
    """A typed row from one CSV record, or ``ValueError`` saying what is wrong with it.

    Every field is checked against what :func:`~pumactl.sweep.runs.run_one` can write: the
    spec fields must make a valid :class:`~pumactl.sweep.spec.RunSpec` (controller from the
    registry, numbers finite and in range) whose :meth:`~RunSpec.key` is the ``key``
    column (a ``package.module:ClassName`` law not loaded in this process is checked
    without importing it: reading data never runs code); ``status`` is ``ok`` or
    ``diverged``; an ``ok`` row has every metric finite.
    """
    if len(rec) != len(COLUMNS):
        raise ValueError(f"{len(rec)} fields, expected {len(COLUMNS)}")
    row: dict[str, Any] = {}
    for c, v in zip(COLUMNS, rec, strict=True):
        try:
            row[c] = _parse(c, v)
        except ValueError:
            raise ValueError(f"{c} = {v[:40]!r} is not a number") from None
    values = {f: row[f] for f in SPEC_FIELDS}
    ctrl = values["controller"]
    try:
        if ctrl in REGISTRY:
            key = RunSpec(**values).key()
        elif is_plugin_name(ctrl):
            # A user law this process has not loaded: data never makes us import a module.
            # Check every other field with a built-in stand-in, and the key as written.
            params_ = values["params"]
            if params_ and not isinstance(json.loads(params_), dict):
                raise ValueError(f"params {params_[:40]!r} is not a JSON object")
            stand_in = RunSpec(**{**values, "controller": "pd", "params": ""}).to_dict()
            key = spec_key({**stand_in, "controller": ctrl, "params": params_})
        else:
            raise ValueError(f"controller {ctrl[:40]!r} is not a registered controller "
                             "or a package.module:ClassName law")
    except (TypeError, ValueError) as exc:  # json.JSONDecodeError is a ValueError
        raise ValueError(" ".join(str(exc).split())) from None
    if key != row["key"]:
        raise ValueError(f"key {row['key'][:40]!r} does not match its fields")
    if row["status"] not in _STATUSES:
        raise ValueError(f"status {row['status'][:40]!r} is not ok or diverged")
    for c in _METRICS:
        x = row[c]
        if (row["status"] == "ok" or c == "wall_s") and not math.isfinite(x):
            raise ValueError(f"{c} is empty or not finite in a row with status "
                             f"{row['status']}")
    return row


_METRICS: tuple[str, ...] = COLUMNS[COLUMNS.index("wall_s"):]


@dataclass
class _Scan:
    """What is in a results file: the header state, readable rows and the rest."""

    rows: list[dict[str, Any]] = field(default_factory=list)
    lines: list[bytes] = field(default_factory=list)  # raw line of each row, with b"\n"
    bad: list[tuple[int, bytes, str]] = field(default_factory=list)  # (line no, raw, why)
    tail: int = 0  # bytes of an incomplete last line (no newline)
    header: bool = False  # a complete header line is there

    def summary(self) -> str:
        lineno, _, why = self.bad[0]
        more = f" and {len(self.bad) - 1} more" if len(self.bad) > 1 else ""
        return f"line {lineno}: {why}{more}"


def _scan(path: Path, data: bytes) -> _Scan:
    """Read ``data`` (the bytes of ``path``) line by line; never raises on a bad row.

    One physical line is one row (the writer never puts a newline inside a field), so a
    stray quote or a damaged byte spoils only its own line. ``\r\n`` line ends are read as
    ``\n``.

    Raises:
        ValueError: the first line is not this version's header (says the line and what to
            do).
    """
    out = _Scan()
    if not data:
        return out
    header = _header().encode()
    cut = data.rfind(b"\n") + 1
    out.tail = len(data) - cut
    if cut == 0:  # not even a complete header: an interrupted first write, or not ours
        if not header.startswith(data):
            raise _not_ours(path, "its first line is not the header")
        return out
    lines = data[:cut].split(b"\n")[:-1]
    if lines[0].rstrip(b"\r") + b"\n" != header:
        raise _not_ours(path, f"its header differs from the {len(COLUMNS)} columns this "
                              "version writes")
    out.header = True
    seen: dict[str, int] = {}
    for lineno, raw in enumerate(lines[1:], start=2):
        raw = raw.rstrip(b"\r")
        try:
            text = raw.decode("utf-8")
            recs = list(csv.reader([text], strict=True))
            if len(recs) != 1:
                raise ValueError("an empty line")
            row = _check_row(recs[0])
        except UnicodeDecodeError:
            out.bad.append((lineno, raw, "not UTF-8 text"))
            continue
        except csv.Error as exc:
            out.bad.append((lineno, raw, f"not one CSV record ({exc})"))
            continue
        except ValueError as exc:
            out.bad.append((lineno, raw, one_line(exc, 160)))
            continue
        if row["key"] in seen:
            out.bad.append((lineno, raw, f"a second row for key {row['key']} (first on line "
                                         f"{seen[row['key']]})"))
            continue
        seen[row["key"]] = lineno
        out.rows.append(row)
        out.lines.append(raw + b"\n")
    return out


def _iter_rows(path: Path) -> Iterator[dict[str, Any]]:
    """The readable rows of ``path`` (warns once, in one line, if some are not)."""
    scan = _scan(path, path.read_bytes())
    if scan.bad:
        warnings.warn(f"{path}: skipping {len(scan.bad)} unreadable line(s) ({scan.summary()})"
                      "; a sweep on this file moves them aside and redoes those runs",
                      RuntimeWarning, stacklevel=3)
    yield from scan.rows


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a results CSV, typed (floats, ints, strings; empty metrics are NaN).

    Only rows that :func:`run_one` could have written are returned (see :func:`_check_row`);
    a line that is not one (damaged bytes, a stray quote, a cut or edited value, a second
    row for a key) is skipped with one warning. An incomplete trailing line is ignored.
    Nothing is modified (:func:`run_sweep` moves bad lines aside).

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: the file is not a sweep table of this version (its header).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no sweep results at {path}")
    return list(_iter_rows(path))


def _open_append(path: Path, what: str) -> Any:
    """``path`` opened to read and append (created if missing), never through a symbolic
    link (``O_NOFOLLOW``) and only if it is a regular file: a link planted in ``--out`` must
    not make a sweep append to a file elsewhere, nor a FIFO make it block.

    Raises:
        ValueError: ``path`` is a symbolic link or not a regular file (names it).
    """
    flags = os.O_RDWR | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) \
        | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as exc:
        if path.is_symlink():
            raise ValueError(f"{what} {str(path)!r} is a symbolic link; pumactl does not write "
                             "through links (remove it or choose another --out)") from None
        if path.exists() and not path.is_file():
            raise ValueError(f"{what} {str(path)!r} is not a regular file; move it away or "
                             "choose another --out") from None
        raise exc from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise ValueError(f"{what} {str(path)!r} is not a regular file; move it away or "
                             "choose another --out")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "ab+")
    except BaseException:
        os.close(fd)
        raise


class ResultsWriter:
    """Append rows to the results CSV, one line per write, flushed; holds a file lock.

    On opening, under the lock, the file is checked line by line (:func:`_scan`): an
    incomplete last line left by an interruption is cut off; every other line that is not
    a valid row is appended to ``NAME.rejected`` (kept for the user to inspect) and the
    table is rewritten without it (atomically), so its run is redone. One warning line
    says what was moved. ``keys`` are the keys already done; ``rows`` every row by key,
    typed as :func:`read_results` reads them: those read on opening and each one written
    since (:func:`typed_row`), so a caller need not read the table back.

    Raises:
        ValueError: the file is not a sweep table of this version (names line 1).
        OutputBusyError: another sweep holds the lock (a ``RuntimeError``).
    """

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.fh = self._open()
        try:
            self.fh.seek(0)
            scan = _scan(path, self.fh.read())
            if scan.bad or (scan.tail and scan.header):
                self._repair(scan)
            elif scan.tail:  # a cut header: start again
                warnings.warn(f"{path}: dropping an incomplete last line ({scan.tail} bytes) "
                              "left by an interrupted sweep", RuntimeWarning, stacklevel=3)
                self.fh.truncate(0)
            self.fh.seek(0, os.SEEK_END)
            if self.fh.tell() == 0:
                self.fh.write(_header().encode())
                self.fh.flush()
        except BaseException:
            self.fh.close()
            raise
        self.rows: dict[str, dict[str, Any]] = {row["key"]: row for row in scan.rows}
        self.keys = set(self.rows)

    def _open(self) -> Any:
        fh = _open_append(self.path, "sweep table")
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows: no lock
            return fh
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()

            raise OutputBusyError(f"another sweep is writing to {self.path}; wait for it or "
                                  "choose another --out") from None
        return fh

    def _repair(self, scan: _Scan) -> None:
        if scan.tail:
            warnings.warn(f"{self.path}: dropping an incomplete last line ({scan.tail} bytes) "
                          "left by an interrupted sweep", RuntimeWarning, stacklevel=4)
        if scan.bad:
            rejected = self.path.with_name(self.path.name + REJECTED_SUFFIX)
            with _open_append(rejected, "file of rejected lines") as fh:
                fh.write(b"".join(raw + b"\n" for _, raw, _ in scan.bad))
                fh.flush()
                os.fsync(fh.fileno())
            warnings.warn(f"{self.path}: moved {len(scan.bad)} unreadable line(s) to "
                          f"{rejected} ({scan.summary()}); their runs will be redone",
                          RuntimeWarning, stacklevel=4)
        atomic_write_bytes(self.path, _header().encode() + b"".join(scan.lines))
        self.fh.close()  # the lock was on the old file: lock the new one
        self.fh = self._open()

    def write(self, row: Mapping[str, Any]) -> None:
        self.fh.write(_line(row).encode())
        self.fh.flush()
        typed = typed_row(row)
        self.rows[typed["key"]] = typed
        self.keys.add(typed["key"])

    def sync(self) -> None:
        """Flush and ``fsync`` what was written (the table stays open and locked)."""
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self) -> None:
        try:
            self.fh.flush()
            os.fsync(self.fh.fileno())
        finally:
            self.fh.close()  # also releases the lock
