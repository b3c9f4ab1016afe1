"""Resumable sweeps over (algorithm x world x seed), shareable by several processes.

A `Cell` is one algorithm on one world with a list of seeds. Its seeds run as one
`train_batch` call (one compile per world shape and algorithm), then each seed's
compute time is measured by running `train` again without evaluation for exactly
its `iterations_to_optimal` (compile excluded; see `time_train`). The cell's rows,
one per seed, are appended to the results file as soon as the cell is done. A
rerun loads the file, skips every (key, seed) already there and runs only what is
missing, so Ctrl-C or kill -9 at any moment loses at most the cell in flight.

Several sweeps may share one results file at once: each claims a cell before
computing it (`claims.Claims`, records in `<results>.claims/`), skips cells that
another live sweep holds, takes over the claims of dead ones, and at the end
waits for the cells the others are still computing. Every cell is computed once.

A cell's key covers everything that changes its results: algorithm, world, agent
fields, budgets, the float dtype (float64 needs JAX's x64 mode) and the library
version; rows also record the jax version, device and host.

    cells = grid(["q_learning", "mfpt_q"], [random_grid((10, 10))], seeds=range(8),
                 max_iterations=200_000, eval_every=1000)
    rows = run_sweep(cells, "results/sweep.jsonl")
"""

from __future__ import annotations

import dataclasses
import math
import platform
import time
from collections.abc import Callable, Iterable, Sequence

import jax
import numpy as np

from mfpt_jax.experiments.claims import Claims
from mfpt_jax.experiments.progress import Progress
from mfpt_jax.experiments.results import ResultsFile, config_key
from mfpt_jax.experiments.worlds import describe, make_mdp


def library_version() -> str:
    from mfpt_jax import __version__

    return __version__


def effective_dtype(dtype=None) -> str:
    """The float dtype models are built with: `dtype`, or JAX's default float,
    as JAX runs it (float64 is float32 unless x64 is enabled)."""
    dt = jax.numpy.zeros(()).dtype if dtype is None else jax.numpy.dtype(dtype)
    return jax.dtypes.canonicalize_dtype(dt).name


@dataclasses.dataclass(frozen=True)
class Cell:
    """One algorithm on one world, over several seeds.

    Attributes:
      algorithm: AgentConfig algorithm name.
      env: world spec (`worlds.random_grid` / `worlds.box_world`).
      seeds: PRNG seeds; seed s runs with key `jax.random.PRNGKey(s)`.
      max_iterations: real-transition budget of each run.
      eval_every: iterations between evaluations of the greedy policy.
      agent: other AgentConfig fields (JSON-like values only).
      timing_repeats: reruns per seed for the compute time (median); 0 skips it.
      dtype: float dtype of the model (None: JAX's default float).
      name: a label (e.g. the config's name in a sweep file); recorded in the
        rows as `config_name`, not part of the key.
    """

    algorithm: str
    env: dict
    seeds: tuple[int, ...]
    max_iterations: int
    eval_every: int
    agent: dict = dataclasses.field(default_factory=dict)
    timing_repeats: int = 1
    dtype: str | None = None
    name: str | None = None

    def config(self) -> dict:
        """Everything that defines the cell's rows except the seed: its fields,
        the effective dtype and the library version."""
        return {
            "algorithm": self.algorithm,
            "env": self.env,
            "agent": dict(sorted(self.agent.items())),
            "max_iterations": int(self.max_iterations),
            "eval_every": int(self.eval_every),
            "timing_repeats": int(self.timing_repeats),
            "dtype": effective_dtype(self.dtype),
            "version": library_version(),
        }

    @property
    def key(self) -> str:
        return config_key(self.config())

    def label(self) -> str:
        return f"{self.algorithm} on {describe(self.env)}"

    def size(self, seeds: int | None = None) -> float:
        """Weight of the cell in the ETA: seeds x max_iterations."""
        return float(len(self.seeds) if seeds is None else seeds) * max(
            int(self.max_iterations), 1
        )


def grid(
    algorithms: Sequence[str],
    envs: Sequence[dict],
    seeds: Iterable[int],
    *,
    max_iterations: int | Callable[[dict, str], int],
    eval_every: int | Callable[[dict, str], int],
    agent: dict | Callable[[dict, str], dict] | None = None,
    timing_repeats: int = 1,
    dtype: str | None = None,
) -> list[Cell]:
    """Cells for every (world, algorithm), worlds outermost.

    `max_iterations`, `eval_every` and `agent` may be functions of (env spec,
    algorithm) so budgets can grow with the world.
    """
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("seeds must not be empty")
    pick = lambda v, e, a: v(e, a) if callable(v) else v  # noqa: E731
    return [
        Cell(
            algorithm=a,
            env=e,
            seeds=seeds,
            max_iterations=int(pick(max_iterations, e, a)),
            eval_every=int(pick(eval_every, e, a)),
            agent=dict(pick(agent, e, a) or {}),
            timing_repeats=timing_repeats,
            dtype=dtype,
        )
        for e in envs
        for a in algorithms
    ]


def time_train(key, mdp, cfg, *, start, target, iterations, repeats=1):
    """Median seconds of the compiled training loop for exactly `iterations`:
    `mfpt_jax.agents.time_train` (the run is prepared and compiled once, by a
    one-iteration warm-up, then only the compiled loop is timed, `repeats`
    times)."""
    from mfpt_jax import agents

    return agents.time_train(
        key,
        mdp,
        cfg,
        iterations=int(iterations),
        start=start,
        target=target,
        repeats=repeats,
    )


def _default_fns():
    from mfpt_jax import agents

    def train_batch(keys, mdp, cfg, **kw):
        return agents.train_batch(
            keys, mdp, cfg, v_star=agents.optimal_values(mdp), **kw
        )

    return agents.AgentConfig, train_batch, time_train


def _trim_curve(it, gap):
    it, gap = np.asarray(it), np.asarray(gap, float)
    ok = it >= 0
    return it[ok].astype(int).tolist(), [
        float(g) if math.isfinite(g) else "inf" for g in gap[ok]
    ]


def _plain_fields(cfg) -> dict:
    """The config's JSON-like fields (schedules are recorded by name only)."""
    if not dataclasses.is_dataclass(cfg):
        return {}
    return {
        k: v if isinstance(v, int | float | str | bool) else repr(v)
        for k, v in dataclasses.asdict(cfg).items()
    }


def run_cell(cell: Cell, done=frozenset(), *, fns=None) -> list[dict]:
    """Runs a cell's missing seeds and returns their rows (nothing is written)."""
    AgentConfig, train_batch, time_train = fns or _default_fns()
    config = cell.config()
    key = config_key(config)
    seeds = [s for s in cell.seeds if (key, s) not in done]
    if not seeds:
        return []
    env, mdp = make_mdp(cell.env, dtype=config["dtype"])
    cfg = AgentConfig(algorithm=cell.algorithm, **cell.agent)
    keys = jax.numpy.stack([jax.random.PRNGKey(s) for s in seeds])
    t0 = time.perf_counter()
    res = train_batch(
        keys,
        mdp,
        cfg,
        start=env.start,
        target=env.goal,
        max_iterations=cell.max_iterations,
        eval_every=cell.eval_every,
    )
    res = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(res))
    batch_wall = time.perf_counter() - t0
    stamp = time.strftime("%Y-%m-%dT%H:%M:%S")
    rows = []
    for i, s in enumerate(seeds):
        n_opt = int(res.iterations_to_optimal[i])
        compute = None
        if cell.timing_repeats > 0:
            compute = time_train(
                keys[i],
                mdp,
                cfg,
                start=env.start,
                target=env.goal,
                iterations=max(n_opt, 1),
                repeats=cell.timing_repeats,
            )
        c_it, c_gap = _trim_curve(res.curve_iterations[i], res.curve_gap[i])
        rows.append(
            {
                "key": key,
                "seed": int(s),
                **config,
                "label": cell.label(),
                "config_name": cell.name,
                "agent_config": _plain_fields(cfg),
                "num_states": int(mdp.num_states),
                "num_actions": int(mdp.num_actions),
                "converged": bool(res.converged[i]),
                "iterations_to_optimal": n_opt,
                "trials": int(res.trials[i]),
                "iterations": int(res.iterations[i]),
                "backups": int(res.backups[i]),
                "plans": int(res.plans[i]),
                "paper_iterations": int(res.paper_iterations[i]),
                "compute_time_s": None if compute is None else float(compute),
                "batch_wall_s": batch_wall,
                "batch_size": len(seeds),
                "curve_iterations": c_it,
                "curve_gap": c_gap,
                "mfpt_jax_version": config["version"],
                "jax_version": jax.__version__,
                "x64": bool(jax.config.jax_enable_x64),
                "device": jax.devices()[0].platform,
                "host": platform.node(),
                "finished": stamp,
            }
        )
    return rows


def run_sweep(
    cells: Sequence[Cell],
    results,
    *,
    progress: bool = True,
    fns=None,
    wait: bool = True,
    poll_s: float = 0.5,
    executor=None,
) -> list[dict]:
    """Runs every cell not yet in `results`, appending each as it finishes.

    Cells that another live sweep has claimed are skipped and revisited; with
    `wait` the call returns only once every cell is stored (by this process or
    another), taking over the claims of sweeps that died.

    Args:
      cells: from `grid` or built by hand; keys must be distinct.
      results: a path or a `ResultsFile`.
      progress: show progress on stderr (a bar on a terminal, else a line per cell).
      fns: (AgentConfig, train_batch, time_train) to use instead of the library's
        (for tests and custom learners).
      wait: wait for cells other sweeps are computing (else return without them).
      poll_s: seconds between looks at cells claimed by other sweeps.
      executor: where the cells run: None here, one after another; a
        `ray_sweep.RayExecutor` as Ray tasks (this process still appends every
        row; failed cells raise `ray_sweep.SweepError` once the others are done).

    Returns:
      The stored rows of these cells (old and new), in file order.
    """
    store = results if isinstance(results, ResultsFile) else ResultsFile(results)
    keys = [c.key for c in cells]
    if len(set(keys)) != len(keys):
        raise ValueError("cells must be distinct: two cells have the same config")
    if executor is not None:
        return executor.run(
            cells, store, progress=progress, fns=fns, wait=wait, poll_s=poll_s
        )
    claims = Claims(store.path)

    def missing(c, k, done):
        return sum((k, s) not in done for s in c.seeds)

    done = store.done()
    todo = [
        (c, k, c.size(missing(c, k, done))) for c, k in zip(cells, keys, strict=True)
    ]
    todo = [t for t in todo if t[2]]
    weight = sum(w for _, _, w in todo)
    bar = Progress(len(cells), len(cells) - len(todo), weight=weight, enabled=progress)
    if todo and len(todo) < len(cells):
        bar.note(
            f"resuming: {len(cells) - len(todo)}/{len(cells)} cells already in "
            f"{store.path}"
        )
    told = False
    try:
        while todo:
            waiting = []
            for c, k, w in todo:
                with claims.hold(k) as mine:
                    if not mine:
                        waiting.append((c, k, w))
                        continue
                    done = store.done()  # another sweep may have stored it
                    n = missing(c, k, done)
                    rows = run_cell(c, done, fns=fns) if n else []
                    store.append(rows)
                if not rows:  # stored by another sweep: out of the ETA
                    bar.weight -= w
                bar.update(c.label(), c.size(n) if rows else 0.0, ran=bool(rows))
            todo = waiting
            if todo and not wait:
                bar.note(f"{len(todo)} cells left to other sweeps (wait=False)")
                break
            if todo and not told:
                bar.note(f"waiting for {len(todo)} cells claimed by other sweeps")
                told = True
            if todo:
                time.sleep(poll_s)
    finally:
        bar.close()
    wanted = set(keys)
    return [r for r in store.load() if r.get("key") in wanted]
