"""Helpers of `ray_sweep`: importing Ray, a loopback-only local instance,
addresses, and the driver's incremental view of the results file."""

from __future__ import annotations

import contextlib
import json
import os
import re
import traceback
import warnings

from mfpt_jax.experiments.claims import HEARTBEAT_S

EXTRA = "pip install 'mfpt-jax[ray]'"
# Ray gives a node the loopback address (and binds its servers there) when this
# is "0"; it is read when ray is imported and by the node's processes.
_LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def import_ray():
    try:
        import ray
    except ImportError as e:
        raise ImportError(
            f"sweeps on Ray need the 'ray' extra: {EXTRA} (or pip install ray)"
        ) from e
    return ray


@contextlib.contextmanager
def loopback():
    """Yields ray, with Ray giving this process's node the loopback address
    (Ray otherwise swaps 127.0.0.1 for the machine's routable address)."""
    saved = os.environ.get(_LOOPBACK_ENV)
    os.environ[_LOOPBACK_ENV] = "0"  # before the import: ray reads it then
    consts = flag = None
    try:
        ray = import_ray()
        consts = getattr(getattr(ray, "_private", None), "ray_constants", None)
        flag = getattr(consts, "ENABLE_RAY_CLUSTER", None)
        if flag is not None:  # ray was imported earlier: set what it read
            consts.ENABLE_RAY_CLUSTER = False
        yield ray
    finally:
        if flag is not None:
            consts.ENABLE_RAY_CLUSTER = flag
        if saved is None:
            os.environ.pop(_LOOPBACK_ENV, None)
        else:
            os.environ[_LOOPBACK_ENV] = saved


def is_loopback(address: str) -> bool:
    host = address.removeprefix("ray://").rsplit(":", 1)[0]
    return host in ("localhost", "[::1]") or host.startswith("127.")


def start_local(num_cpus: int | None = None, **init_kwargs):
    """Starts a Ray instance on this machine, reachable only through loopback.

    Args:
      num_cpus: CPUs Ray may schedule (default: all cores).
      init_kwargs: more `ray.init` arguments.

    Returns:
      `ray.init`'s context; `.address_info["gcs_address"]` is its address
      (127.0.0.1:PORT), which other processes on this machine may join.
    """
    with loopback() as ray:
        kw = {"include_dashboard": False, **init_kwargs}
        # "local": a new instance, even if this machine runs a cluster (`ray start`)
        ctx = ray.init(address="local", num_cpus=num_cpus, **kw)
    address = ctx.address_info.get("gcs_address", "")
    if not is_loopback(address):
        warnings.warn(
            f"this Ray version ignored the loopback setting: it listens on {address}",
            RuntimeWarning,
            stacklevel=2,
        )
    return ctx


class Stored:
    """The (key, seed) pairs of a results file, read incrementally: each refresh
    parses only the whole lines appended since the last one (so the driver's
    cost per task does not grow with the file)."""

    def __init__(self, path):
        self.path, self.offset, self.done = path, 0, set()

    def refresh(self) -> set:
        try:
            f = open(self.path, "rb")
        except FileNotFoundError:
            return self.done
        with f:
            if os.fstat(f.fileno()).st_size < self.offset:  # replaced: read anew
                self.offset, self.done = 0, set()
            f.seek(self.offset)
            blob = f.read()
        end = blob.rfind(b"\n") + 1  # a line still being written waits
        for line in blob[:end].splitlines():
            with contextlib.suppress(ValueError, KeyError, TypeError):
                row = json.loads(line)
                self.done.add((row["key"], row["seed"]))
        self.offset += end
        return self.done


def heartbeat(claims, held, stop):
    """Touches the claims this driver holds, as `Claims.hold` does for one."""
    while not stop.wait(HEARTBEAT_S):
        for k in list(held):
            with contextlib.suppress(OSError):
                os.utime(os.path.join(claims.dir, k))


def describe(e) -> str:
    """One line: the task's own exception if it raised, else Ray's error."""
    cause = getattr(e, "cause", None)
    err = cause if isinstance(cause, BaseException) else e
    text = " ".join(str(err).split())
    if len(text) > 300:
        text = text[:297] + "..."
    return f"{type(err).__name__}: {text}"


def details(e) -> str:
    text = str(e) if getattr(e, "cause", None) is not None else ""
    return text or "".join(traceback.format_exception(e))


# -- addresses ------------------------------------------------------------------

_ADDRESS = re.compile(r"^(ray://)?[A-Za-z0-9_.\-]+:(\d{1,5})$|^\[[0-9a-fA-F:]+\]:\d+$")


def check_address(text: str) -> str:
    """A Ray address: '' (start a local instance), 'auto', 'host:port' or
    'ray://host:port'; ValueError otherwise."""
    if text in ("", "auto") or (
        isinstance(text, str) and (m := _ADDRESS.match(text)) and _port_ok(m)
    ):
        return text
    raise ValueError(
        "the Ray address must be 'auto', host:port (a head node's GCS port, e.g. "
        f"10.0.0.1:6379) or ray://host:port, got {text!r}"
    )


def _port_ok(m) -> bool:
    port = m.group(2)
    return port is None or 1 <= int(port) <= 65535


# The core locks this process holds (open files keep their flocks; the kernel
# releases them when the process exits).
_HELD_CORES: list = []


def claim_cores(n: int, folder: str | None = None) -> list[int] | None:
    """Pins this process (all its threads) to n cores no other claimant on this
    machine holds, and returns them; None (left unpinned) if fewer than n are free
    or the platform cannot pin.

    A Ray worker's `num_cpus` is a count, not a set of cores, and an unpinned JAX
    process runs slower on a small machine than one pinned to a core (measured:
    `benchmarks/ray_sweep.py`). Cores are claimed with an exclusive flock on one
    file per core in `folder` (default: <tmp>/mfpt-jax-cores); a process keeps
    its cores for its lifetime (a reused Ray worker for all its tasks), and a
    claim is released when its process exits, however it exits.
    """
    if _HELD_CORES:
        return [c for c, _ in _HELD_CORES]
    if not hasattr(os, "sched_setaffinity"):
        return None
    import fcntl
    import tempfile

    folder = folder or os.path.join(tempfile.gettempdir(), "mfpt-jax-cores")
    held = []
    for core in sorted(os.sched_getaffinity(0)):
        try:  # a folder we cannot write (another user's): no pinning
            os.makedirs(folder, exist_ok=True)
            f = open(os.path.join(folder, f"core-{core}.lock"), "a")  # noqa: SIM115
        except OSError:
            break
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        held.append((core, f))
        if len(held) == n:
            break
    if len(held) < n:
        for _, f in held:
            f.close()
        return None
    cores = {c for c, _ in held}
    tasks = "/proc/self/task"  # every thread of the process on Linux
    for tid in os.listdir(tasks) if os.path.isdir(tasks) else [0]:
        with contextlib.suppress(OSError):  # a thread may end meanwhile
            os.sched_setaffinity(int(tid), cores)
    _HELD_CORES.extend(held)
    return sorted(cores)
