"""Append-only JSON-lines results files that survive Ctrl-C and kill -9.

One line per (cell, seed). A line is written in full with a single `os.write` on a
file opened with O_APPEND under an exclusive `flock`, then `fsync`ed, so a crash
leaves at most one partial line at the end of the file. Every row carries the
stable `key` of its cell configuration and its `seed`; readers deduplicate on
(key, seed), keeping the first row.

Reading never writes. `load` opens the file read-only (so files on read-only
filesystems or in read-only folders load), keeps a complete last row that only
lacks its final newline, and skips a truncated last line with a `ResultsWarning`
naming the file and line. Only `append` repairs, under its lock and before its
own write:
  * a complete last row without its newline gets the newline appended;
  * a truncated last line (a write cut short; it does not parse, so it holds no
    row) is first appended, with a newline, to `<file>.fragments`, and fsynced
    there, and only then cut from the results file. A line that parses is never
    cut, and the cut bytes are kept.

    store = ResultsFile("results/sweep.jsonl")
    rows = store.load()                     # [] if the file does not exist
    store.append([{"key": k, "seed": 0, ...}, ...])
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import warnings
from collections.abc import Iterable

try:  # POSIX advisory lock: two sweeps appending to one file do not interleave
    import fcntl
except ImportError:  # pragma: no cover - non-POSIX
    fcntl = None

# Rows written by this version say so; rows without the field (older files) are
# read as this schema.
SCHEMA = "mfpt-jax/results/1"


class ResultsFormatError(ValueError):
    """A results file holds a line that is not a results row (names file, line)."""


class ResultsWarning(UserWarning):
    """A results file ends in a truncated line (a write cut short); it is skipped."""


def _canonical(obj):
    """JSON-ready copy with tuples as lists and floats normalised (1 == 1.0)."""
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_canonical(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, int):
        return obj
    if isinstance(obj, float):
        if obj.is_integer() and math.isfinite(obj):
            return int(obj)
        return obj
    if hasattr(obj, "item"):  # numpy / jax scalars
        return _canonical(obj.item())
    raise TypeError(f"config values must be JSON-like, got {type(obj).__name__}")


def config_key(config: dict) -> str:
    """Stable 16-hex-digit key of a JSON-like configuration (order-independent)."""
    text = json.dumps(_canonical(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "tolist"):
        return _jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    return obj


@contextlib.contextmanager
def _locked(fd, mode):
    """flock(fd, mode) for the block; a filesystem without locks is not an error
    for readers (they only see whole rows or skip a torn tail)."""
    locked = False
    if fcntl is not None:
        try:
            fcntl.flock(fd, mode)
            locked = True
        except OSError:
            if mode == fcntl.LOCK_EX:
                raise
    try:
        yield
    finally:
        if locked:
            fcntl.flock(fd, fcntl.LOCK_UN)


def _read_all(fd) -> bytes:
    os.lseek(fd, 0, os.SEEK_SET)
    chunks = []
    while chunk := os.read(fd, 1 << 20):
        chunks.append(chunk)
    return b"".join(chunks)


def _tail(fd) -> tuple[int, bytes]:
    """(offset, bytes) of the text after the file's last newline."""
    size = os.fstat(fd).st_size
    end, block = size, 1 << 16
    while end > 0:
        start = max(0, end - block)
        i = os.pread(fd, end - start, start).rfind(b"\n")
        if i >= 0:
            end = start + i + 1
            break
        end = start
    return end, os.pread(fd, size - end, end)


def _parse(line: bytes):
    """The row of one line, or None if it is not JSON."""
    try:
        return json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None


def check_row(row, where: str) -> dict:
    """Raises ResultsFormatError unless `row` is a results row of this schema."""
    if not isinstance(row, dict):
        raise ResultsFormatError(
            f"{where} is valid JSON but not a results row (a JSON object with "
            f"'key' and 'seed'), got {type(row).__name__} {json.dumps(row)[:40]}"
        )
    schema = row.get("schema", SCHEMA)
    if schema != SCHEMA:
        raise ResultsFormatError(
            f"{where} is a row of schema {schema!r}; this version reads {SCHEMA!r}"
        )
    missing = [k for k in ("key", "seed") if k not in row]
    if missing or not isinstance(row["key"], str) or type(row["seed"]) is not int:
        raise ResultsFormatError(
            f"{where} is not a results row: it needs a str 'key' and an int "
            f"'seed' (missing {missing or 'none'}; got fields {sorted(row)[:8]})"
        )
    return row


class ResultsFile:
    """A JSON-lines results file with atomic appends and read-only loading.

    Args:
      path: file path; parent folders are created on the first append.
    """

    def __init__(self, path):
        self.path = os.fspath(path)

    def __repr__(self):
        return f"ResultsFile({self.path!r})"

    @property
    def fragments_path(self) -> str:
        """Where `append` keeps truncated lines it cuts from the file."""
        return self.path + ".fragments"

    def _read(self) -> bytes:
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except FileNotFoundError:
            return b""
        try:
            with _locked(fd, fcntl.LOCK_SH if fcntl else None):
                return _read_all(fd)
        finally:
            os.close(fd)

    def load(self) -> list[dict]:
        """All rows, first occurrence of each (key, seed), in file order.

        Opens the file read-only and never changes it. A last line without its
        newline is kept if it is a whole row, and skipped with a ResultsWarning if
        it is truncated (a write cut short, or one still in flight). Any other line
        that is not JSON, or JSON that is not a results row, raises
        ResultsFormatError (a ValueError) naming the file and line.
        """
        blob = self._read()
        lines = blob.split(b"\n")
        rows, seen = [], set()
        for i, line in enumerate(lines, 1):
            if not line.strip():
                continue
            where = f"{self.path}: line {i}"
            row = _parse(line)
            if row is None:
                if i == len(lines):  # no newline after it: a torn last write
                    warnings.warn(
                        f"{where} is truncated (a write cut short); skipped. The "
                        "next append moves it to " + self.fragments_path,
                        ResultsWarning,
                        stacklevel=2,
                    )
                    continue
                raise ResultsFormatError(
                    f"{where} is not valid JSON; the file was edited by hand or "
                    "written by another program"
                )
            check_row(row, where)
            ident = (row["key"], row["seed"])
            if ident in seen:
                continue
            seen.add(ident)
            rows.append(row)
        return rows

    def done(self) -> set[tuple[str, int]]:
        """The (key, seed) pairs already stored."""
        return {(r["key"], r["seed"]) for r in self.load()}

    def _repair(self, fd) -> None:
        """Ends the file with a newline (caller holds the exclusive lock)."""
        size = os.fstat(fd).st_size
        if not size or os.pread(fd, 1, size - 1) == b"\n":
            return
        start, tail = _tail(fd)
        if _parse(tail) is not None:  # a whole row without its newline: keep it
            os.write(fd, b"\n")
            return
        # A truncated line: keep its bytes next to the file, then cut it.
        keep = os.open(
            self.fragments_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644
        )
        try:
            _write_all(keep, tail + b"\n")
            os.fsync(keep)
        finally:
            os.close(keep)
        os.ftruncate(fd, start)

    def append(self, rows: Iterable[dict]) -> None:
        """Appends rows atomically: one write call of whole lines, then fsync."""
        rows = [{"schema": SCHEMA, **r} for r in rows]
        for r in rows:
            check_row(r, f"{self.path}: a row to append")
        if not rows:
            return
        blob = b"".join(
            json.dumps(_jsonable(r), sort_keys=True, allow_nan=False).encode() + b"\n"
            for r in rows
        )
        parent = os.path.dirname(os.path.abspath(self.path))
        os.makedirs(parent, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            with _locked(fd, fcntl.LOCK_EX if fcntl else None):
                self._repair(fd)
                _write_all(fd, blob)
                os.fsync(fd)
        finally:
            os.close(fd)


def _write_all(fd, blob: bytes) -> None:
    view = memoryview(blob)
    while view:
        n = os.write(fd, view)
        view = view[n:]
