"""Sweeps on a Ray cluster: the cells of `run_sweep` as Ray tasks (`[ray]` extra).

    from mfpt_jax.experiments import grid, random_grid, run_sweep
    from mfpt_jax.experiments.ray_sweep import RayExecutor

    cells = grid(["q_learning", "mfpt_q"], [random_grid((30, 30))], seeds=range(8),
                 max_iterations=200_000, eval_every=1000)
    run_sweep(cells, "results/sweep.jsonl", executor=RayExecutor("auto"))

or `mfpt-jax sweep ... --ray [ADDRESS]`. Without an address a Ray instance is
started on this machine, listening on the loopback interface only; `auto` joins
the cluster this machine belongs to (`ray start`), `host:port` the cluster whose
head is there.

The process that calls `run_sweep` (the driver) stays the only writer of the
results file, which stays the one source of truth: it claims each cell (as local
sweeps do, so Ray and local sweeps may share a file), submits the cell's missing
seeds as one task (or one task per `seeds_per_task` seeds), and appends the rows
a task returns as soon as it finishes (`ray.wait`), in one atomic append. Tasks
return rows and write nothing. Killing the driver at any moment loses the tasks
in flight only; rerunning resumes.

Faults: a task whose worker process dies (SIGKILL, the out-of-memory killer, a
lost node) is retried by Ray up to `max_retries` times; it returned nothing the
first time, so every row is stored once. A task that raises (a bad config) is
not retried (`retry_exceptions=False`): its error goes to stderr as it arrives,
the other cells go on, and at the end `SweepError` lists every failed cell.

Resources: each task asks Ray for `cpus_per_task` CPUs (and `gpus_per_task`
GPUs) and runs with `XLA_FLAGS=--xla_force_host_platform_device_count=N` (N =
`cpus_per_task`, added to the driver's XLA_FLAGS) in its runtime environment,
so `train_batch` splits its seeds over N host devices; JAX's x64 mode is the
driver's (`JAX_ENABLE_X64`), so cell keys agree.

Compiled programs are reused across tasks. This relies on Ray reusing worker
processes: a job's workers stay alive between tasks with the same runtime
environment (all tasks of one executor share one), and CPU tasks may run any
number of times per worker (Ray's default `max_calls=0`); JAX caches compiled
programs per process, so a worker compiles each (algorithm, world shape, seeds
per task) once. benchmarks/ray_sweep.py shows it: later tasks of a shape on a
worker take less time than its first. GPU tasks get a fresh worker per task by
default in Ray (`max_calls=1`); pass `task_options={"max_calls": 0}` to keep
them when each node has one GPU.

Every node needs the same mfpt-jax (and jax) as the driver: a task whose rows
carry another cell key (another library version or dtype) is reported as failed
and nothing of it is stored.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import platform
import re
import sys
import threading
import time
from collections import deque

from mfpt_jax.experiments._ray_support import (
    Stored,
    check_address,
    claim_cores,
    describe,
    details,
    heartbeat,
    import_ray,
    is_loopback,
    loopback,
    start_local,
)
from mfpt_jax.experiments.claims import Claims
from mfpt_jax.experiments.progress import Progress
from mfpt_jax.experiments.sweep import Cell, run_cell

__all__ = ["RayExecutor", "SweepError", "check_address", "start_local"]


class SweepError(RuntimeError):
    """Some cells failed; the others are stored.

    Attributes:
      failures: one dict per failed task: label, key, seeds, error.
      rows: the stored rows of the sweep's cells, as `run_sweep` returns them.
    """

    def __init__(self, failures, rows):
        self.failures, self.rows = list(failures), rows
        lines = [f"{len(self.failures)} task(s) failed:"] + [
            f"  {f['label']} seeds {list(f['seeds'])}: {f['error']}"
            for f in self.failures
        ]
        super().__init__("\n".join(lines))


def _run_task(cell: Cell, seeds, fns, pin: int = 0):
    """One task: the rows of `seeds` of `cell` (runs in a Ray worker; with pin > 0
    the worker first pins itself to `pin` free cores of its node, once)."""
    import jax

    cores = claim_cores(pin) if pin else None
    t0 = time.perf_counter()
    rows = run_cell(dataclasses.replace(cell, seeds=tuple(seeds)), fns=fns)
    return {
        "rows": rows,
        "pid": os.getpid(),
        "node": platform.node(),
        "devices": jax.device_count(),
        "cores": cores,
        "wall_s": time.perf_counter() - t0,
    }


@dataclasses.dataclass
class _Task:
    cell: Cell
    key: str
    seeds: tuple
    submitted: float


@dataclasses.dataclass
class RayExecutor:
    """Runs `run_sweep`'s cells as Ray tasks (pass it as `executor=`).

    Attributes:
      address: None starts a local instance (loopback only, shut down at the
        end); "auto", "host:port" or "ray://host:port" joins a cluster. If this
        process is already connected to Ray, that connection is used as is.
      num_cpus: CPUs of the local instance (default: all cores).
      cpus_per_task: CPUs a task asks for, and host devices its JAX uses, >= 1.
      gpus_per_task: GPUs a task asks for, >= 0.
      seeds_per_task: seeds per task (None: a cell's missing seeds, one task).
      max_retries: reruns of a task whose worker died, >= 0.
      max_in_flight: tasks submitted and not yet stored (None: twice the tasks
        the cluster can run at once).
      init_kwargs: more `ray.init` arguments.
      task_options: more options of the Ray task (e.g. {"max_calls": 0}).
      pin_cpus: each worker pins itself to `cpus_per_task` cores of its node that
        no other worker holds (`_ray_support.claim_cores`; unpinned when none are
        free). An unpinned JAX process ran 1.37x slower on the 2-core test
        machine, and Ray's CPUs are a count, not cores.

    After a run, `tasks` holds one dict per finished task (label, seeds, pid,
    node, devices, wall_s in the task, latency_s from submission to storage,
    error), `append_s`/`appended_rows` the driver's time spent appending, and
    `driver_s` all its time between waits (reading results, claiming,
    submitting, storing): the serial part of a sweep.
    """

    address: str | None = None
    num_cpus: int | None = None
    cpus_per_task: int = 1
    gpus_per_task: float = 0
    seeds_per_task: int | None = None
    max_retries: int = 3
    max_in_flight: int | None = None
    init_kwargs: dict = dataclasses.field(default_factory=dict)
    task_options: dict = dataclasses.field(default_factory=dict)
    pin_cpus: bool = True

    def __post_init__(self):
        for name, low, none in [
            ("cpus_per_task", 1, False),
            ("max_retries", 0, False),
            ("num_cpus", 1, True),
            ("seeds_per_task", 1, True),
            ("max_in_flight", 1, True),
        ]:
            v = getattr(self, name)
            if not (none and v is None) and (type(v) is not int or v < low):
                what = "None or an int" if none else "an int"
                raise ValueError(f"{name} must be {what} >= {low}, got {v!r}")
        if not isinstance(self.pin_cpus, bool):
            raise TypeError(f"pin_cpus must be a bool, got {self.pin_cpus!r}")
        g = self.gpus_per_task
        if isinstance(g, bool) or not isinstance(g, int | float) or not g >= 0:
            raise ValueError(f"gpus_per_task must be a number >= 0, got {g!r}")
        if self.address is not None:
            check_address(self.address)
        if self.num_cpus is not None and self.address is not None:
            raise ValueError("num_cpus is for a local instance (address=None)")
        import_ray()  # fail before any compute if ray is missing
        self.tasks, self.append_s, self.appended_rows = [], 0.0, 0
        self.driver_s = 0.0

    # -- Ray -------------------------------------------------------------------

    def _connect(self, ray) -> bool:
        """Connects (or starts a local instance); True if we must shut down."""
        if ray.is_initialized():
            return False
        if self.address is None:
            start_local(self.num_cpus, **self.init_kwargs)
        elif is_loopback(self.address):  # an instance of start_local
            with loopback():
                ray.init(address=self.address, **self.init_kwargs)
        else:
            ray.init(address=self.address, **self.init_kwargs)
        return True

    def _remote(self, ray):
        import jax

        env = dict((self.task_options.get("runtime_env") or {}).get("env_vars", {}))
        flags = env.get("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))  # the driver's
        flags = re.sub(r"--xla_force_host_platform_device_count=\S*", "", flags)
        flag = f"--xla_force_host_platform_device_count={self.cpus_per_task}"
        env["XLA_FLAGS"] = " ".join([*flags.split(), flag])
        env["JAX_ENABLE_X64"] = "1" if jax.config.jax_enable_x64 else "0"
        opts = {**self.task_options}
        opts["runtime_env"] = {**opts.get("runtime_env", {}), "env_vars": env}
        return ray.remote(_run_task).options(
            num_cpus=self.cpus_per_task,
            num_gpus=self.gpus_per_task,
            max_retries=self.max_retries,
            retry_exceptions=False,
            **opts,
        )

    def _slots(self, ray) -> int:
        """Tasks to keep in flight (the cluster's size, looked up every 5 s:
        an autoscaling cluster grows)."""
        if self.max_in_flight is not None:
            return self.max_in_flight
        now = time.monotonic()
        if now - getattr(self, "_slots_at", -10.0) >= 5.0:
            res = ray.cluster_resources()
            n = res.get("CPU", 1) // self.cpus_per_task
            if self.gpus_per_task:
                n = min(n, res.get("GPU", 0) // self.gpus_per_task)
            self._slots_n, self._slots_at = max(2 * int(n), 1), now
        return self._slots_n

    def _chunks(self, seeds):
        k = self.seeds_per_task or len(seeds)
        return [tuple(seeds[i : i + k]) for i in range(0, len(seeds), k)]

    # -- the sweep -------------------------------------------------------------

    def run(self, cells, store, *, progress=True, fns=None, wait=True, poll_s=0.5):
        """`run_sweep` on Ray (called by it with `executor=self`)."""
        ray = import_ray()
        own = self._connect(ray)
        try:
            self._sweep(ray, cells, store, progress, fns, wait, poll_s)
        finally:
            if own:
                ray.shutdown()
        wanted = {c.key for c in cells}
        rows = [r for r in store.load() if r.get("key") in wanted]
        failures = [t for t in self.tasks if t["error"]]
        if failures:
            err = SweepError(failures, rows)
            print(f"[sweep] {err}", file=sys.stderr, flush=True)
            raise err
        return rows

    def _sweep(self, ray, cells, store, progress, fns, wait, poll_s):
        self.tasks, self.append_s, self.appended_rows = [], 0.0, 0
        self.driver_s = 0.0
        claims = Claims(store.path)
        remote = self._remote(ray)
        pin = self.cpus_per_task if self.pin_cpus else 0
        fns_ref = ray.put(fns)  # pickled once, not once a task
        store.load()  # a file that is not a results file fails here, before compute
        stored = Stored(store.path)
        done = set(stored.refresh())
        pending = deque(
            (c, c.key) for c in cells if any((c.key, s) not in done for s in c.seeds)
        )
        size = {k: c.size(sum((k, s) not in done for s in c.seeds)) for c, k in pending}
        bar = Progress(
            len(cells),
            len(cells) - len(pending),
            weight=sum(size.values()),
            enabled=progress,
        )
        say = (
            bar.note if progress else (lambda m: print(f"[sweep] {m}", file=sys.stderr))
        )
        if pending and len(pending) < len(cells):
            say(
                f"resuming: {len(cells) - len(pending)}/{len(cells)} cells already "
                f"in {store.path}"
            )
        flying, left, failed, held = {}, {}, set(), set()
        stop = threading.Event()
        beat = threading.Thread(target=heartbeat, args=(claims, held, stop))
        beat.daemon = True
        beat.start()
        told = False

        def fill():
            mine, skipped, slots = [], deque(), self._slots(ray)
            while pending and len(flying) + len(mine) < slots:
                c, k = pending.popleft()
                (mine if claims.try_claim(k) else skipped).append((c, k))
            pending.extendleft(reversed(skipped))
            if not mine:
                return
            held.update(k for _, k in mine)
            now = stored.refresh()  # after claiming: another sweep may have stored some
            for c, k in mine:
                seeds = [s for s in c.seeds if (k, s) not in now]
                if not seeds:  # stored by another sweep meanwhile
                    finish(c, k, ran=False)
                    continue
                left[k] = 0
                for chunk in self._chunks(seeds):
                    ref = remote.remote(c, chunk, fns_ref, pin)
                    flying[ref] = _Task(c, k, chunk, time.perf_counter())
                    left[k] += 1

        def finish(c, k, ran):
            claims.release(k)
            held.discard(k)
            ok = ran and k not in failed
            if not ok:
                bar.weight -= size[k]
            label = c.label() + (" FAILED" if k in failed else "")
            bar.update(label, size[k] if ok else 0.0, ran=ran)

        def collect(refs):
            """Stores the rows of finished tasks in one append (one fsync)."""
            infos, rows = [], []
            for ref in refs:
                t = flying.pop(ref)
                info = {"label": t.cell.label(), "key": t.key, "seeds": t.seeds}
                info.update(pid=None, node=None, devices=None, wall_s=None, error=None)
                try:
                    out = ray.get(ref)
                    bad = {r["key"] for r in out["rows"]} - {t.key}
                    if bad or sorted(r["seed"] for r in out["rows"]) != sorted(t.seeds):
                        raise RuntimeError(
                            f"the worker computed key(s) {sorted(bad)} for cell "
                            f"{t.key} (is the same mfpt-jax installed on every node?)"
                        )
                except Exception as e:  # noqa: BLE001 - reported, the sweep goes on
                    info["error"] = describe(e)
                    failed.add(t.key)
                    say(
                        f"FAILED {info['label']} seeds {list(t.seeds)}: {info['error']}"
                    )
                    print(details(e), file=sys.stderr, flush=True)
                else:
                    rows.extend(out["rows"])
                    info.update(
                        {
                            k: out[k]
                            for k in ("pid", "node", "devices", "cores", "wall_s")
                        }
                    )
                infos.append((t, info))
            # the driver's I/O errors are not the tasks': they stop the sweep
            t0 = time.perf_counter()
            store.append(rows)
            self.append_s += time.perf_counter() - t0
            self.appended_rows += len(rows)
            for t, info in infos:
                info["latency_s"] = time.perf_counter() - t.submitted
                self.tasks.append(info)
                left[t.key] -= 1
                if not left[t.key]:
                    finish(t.cell, t.key, ran=True)

        try:
            while pending or flying:
                t0 = time.perf_counter()
                fill()
                self.driver_s += time.perf_counter() - t0
                if not flying:
                    if not pending:
                        break
                    if not wait:
                        say(f"{len(pending)} cells left to other sweeps (wait=False)")
                        break
                    if not told:
                        say(f"waiting for {len(pending)} cells claimed by other sweeps")
                        told = True
                    time.sleep(poll_s)
                    continue
                refs = list(flying)
                ready, _ = ray.wait(refs, num_returns=1, timeout=max(poll_s, 1))
                if ready:  # and every other task finished by now
                    ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
                    t0 = time.perf_counter()
                    collect(ready)
                    self.driver_s += time.perf_counter() - t0
        finally:
            stop.set()
            for ref in flying:  # interrupted: stop what this driver started
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
            for k in list(held):
                claims.release(k)
            bar.close()
