"""Claims: which sweep process computes which cell of a shared results file.

Several sweeps may run on one results file at once (several terminals, a cluster's
jobs on a shared disk). Before computing a cell a sweep claims it: it creates
`<results>.claims/<cell key>` with O_CREAT | O_EXCL, holding its pid, host and
time as JSON. A sweep that finds a cell claimed skips it for now and comes back to
it later; the owner appends the cell's rows to the results file BEFORE it removes
its claim, so whoever claims a cell next and then rereads the results file sees
them. A claim is stale, and is taken over, when its process is dead (same host:
the pid is gone or is another process now) or, from another host, when its
heartbeat (the file's mtime, touched every `HEARTBEAT_S` while the owner computes)
is older than `STALE_AFTER_S`. Checking and taking over a stale claim happen under
an exclusive flock of `<results>.claims/.lock`, so two sweeps never both take one.

    claims = Claims("results/sweep.jsonl")
    with claims.hold(cell.key) as mine:
        if mine:
            ...compute, append the rows...
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import threading
import time

try:
    import fcntl
except ImportError:  # pragma: no cover - non-POSIX
    fcntl = None

HEARTBEAT_S = 30.0
STALE_AFTER_S = 600.0


def _stat(pid: int):
    """(state letter, start time in clock ticks since boot) of a process from
    /proc (Linux), or (None, None)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
        fields = stat[stat.rindex(b")") + 2 :].split()
        return fields[0].decode(), int(fields[19])
    except (OSError, ValueError, IndexError):
        return None, None


def _start_ticks(pid: int):
    return _stat(pid)[1]


def _alive(pid: int, ticks) -> bool:
    """Whether process `pid` still runs and is the one that started at `ticks`
    (a zombie, killed but not yet reaped by its parent, is dead)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by another user
        pass
    state, now = _stat(pid)
    if state in ("Z", "X"):
        return False
    return ticks is None or now is None or now == ticks


class Claims:
    """Claim records of the cells of one results file.

    Args:
      results_path: the results file; claims live in `<results_path>.claims/`.
      stale_after: seconds without a heartbeat after which another host's claim
        is taken over.
    """

    def __init__(self, results_path, *, stale_after: float = STALE_AFTER_S):
        self.dir = os.fspath(results_path) + ".claims"
        self.stale_after = float(stale_after)
        self.host = socket.gethostname()
        self.pid = os.getpid()
        self.me = {"pid": self.pid, "host": self.host, "ticks": _start_ticks(self.pid)}

    def _path(self, key: str) -> str:
        return os.path.join(self.dir, key)

    @contextlib.contextmanager
    def _mutex(self):
        fd = os.open(os.path.join(self.dir, ".lock"), os.O_RDWR | os.O_CREAT, 0o644)
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)  # releases the lock

    def owner(self, key: str) -> dict | None:
        """The claim record of `key`, or None if unclaimed."""
        try:
            with open(self._path(key)) as f:
                return json.loads(f.read() or "{}")
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            return {}  # being written, or unreadable: treat as held

    def is_stale(self, key: str) -> bool:
        rec = self.owner(key)
        if rec is None:
            return False
        if rec.get("host") == self.host and isinstance(rec.get("pid"), int):
            return not _alive(rec["pid"], rec.get("ticks"))
        try:
            age = time.time() - os.stat(self._path(key)).st_mtime
        except FileNotFoundError:
            return False
        return age > self.stale_after

    def try_claim(self, key: str) -> bool:
        """Claims `key` (taking over a stale claim); False if a live sweep has it."""
        os.makedirs(self.dir, exist_ok=True)
        with self._mutex():
            if self.is_stale(key):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self._path(key))
            try:
                fd = os.open(self._path(key), os.O_WRONLY | os.O_CREAT | os.O_EXCL)
            except FileExistsError:
                return False
            try:
                rec = {**self.me, "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
                os.write(fd, json.dumps(rec).encode())
                os.fsync(fd)
            finally:
                os.close(fd)
            return True

    def release(self, key: str) -> None:
        """Removes our claim of `key` (a claim of another process is left alone)."""
        rec = self.owner(key)
        if rec and rec.get("pid") == self.pid and rec.get("host") == self.host:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._path(key))

    @contextlib.contextmanager
    def hold(self, key: str):
        """Yields True (and holds the claim, with a heartbeat) if we got `key`."""
        if not self.try_claim(key):
            yield False
            return
        stop = threading.Event()

        def beat():
            while not stop.wait(HEARTBEAT_S):
                with contextlib.suppress(OSError):
                    os.utime(self._path(key))

        t = threading.Thread(target=beat, daemon=True)
        t.start()
        try:
            yield True
        finally:
            stop.set()
            t.join()
            self.release(key)
