"""Sweeps as data: a TOML file of worlds x algorithms x configs x seeds.

    results = "results/sweep.jsonl"      # optional (the CLI's --results wins)
    seeds = 8                            # or a list: [0, 1, 5]
    algorithms = ["q_learning", "mfpt_q"]
    max_iterations = 200000              # optional: default_budget per world
    eval_every = 1000                    # optional, as max_iterations
    timing_repeats = 1                   # optional (0 skips the compute timing)
    dtype = "float32"                    # optional: JAX's default float

    [[worlds]]                           # a world spec, as experiments.worlds
    kind = "random"                      #   builds it: random_grid(shape, ...)
    shape = [10, 10]
    density = 0.2

    [[worlds]]
    kind = "boxes"                       # box_world(resolution, ...)
    resolution = 12

    [[configs]]                          # AgentConfig fields (default: one
    name = "authors"                     #   config of AgentConfig's defaults);
    plan_every = 100                     #   `name` goes into the rows as
                                         #   config_name, not into the key
    [[configs]]
    name = "sized"
    plan_every = 400

Worlds of other kinds are passed to `worlds.make_env` as written. Every cell is
checked (world built, AgentConfig validated) before anything runs; errors name the
file and the table.
"""

from __future__ import annotations

import dataclasses
import tomllib

from mfpt_jax.experiments.sweep import Cell
from mfpt_jax.experiments.worlds import box_world, make_env, random_grid

TOP = {
    "results",
    "seeds",
    "algorithms",
    "max_iterations",
    "eval_every",
    "timing_repeats",
    "dtype",
    "worlds",
    "configs",
}


@dataclasses.dataclass(frozen=True)
class SweepFile:
    """A parsed sweep file: its cells, the results path it names (or None), and
    its text."""

    cells: list
    results: str | None
    text: bytes


def _world(spec: dict, where: str) -> dict:
    spec = dict(spec)
    kind = spec.pop("kind", None)
    try:
        if kind == "random":
            return random_grid(spec.pop("shape"), **spec)
        if kind == "boxes":
            return box_world(spec.pop("resolution"), **spec)
    except KeyError as e:
        raise ValueError(f"{where}: kind {kind!r} needs {e.args[0]!r}") from None
    except TypeError as e:
        raise ValueError(f"{where}: {e}") from None
    if kind is None:
        raise ValueError(f"{where}: a world needs a 'kind'")
    return {"kind": kind, **spec}


def load(path, *, budget=None, agent=None) -> SweepFile:
    """Reads a sweep file into cells.

    Args:
      path: the TOML file.
      budget: f(num_states, algorithm) -> (max_iterations, eval_every) for what
        the file leaves out (default `paper.default_budget`).
      agent: AgentConfig fields applied under every config of the file (the
        command line's agent flags).
    """
    from mfpt_jax.agents import AgentConfig

    if budget is None:
        from mfpt_jax.experiments.paper import default_budget as budget
    with open(path, "rb") as f:
        text = f.read()
    try:
        doc = tomllib.loads(text.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not a valid TOML file ({e})") from None
    unknown = sorted(set(doc) - TOP)
    if unknown:
        raise ValueError(f"{path}: unknown keys {unknown}; allowed {sorted(TOP)}")
    seeds = doc.get("seeds", 8)
    seeds = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    if not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds):
        raise ValueError(f"{path}: seeds must be a count >= 1 or a list of ints >= 0")
    algs = doc.get("algorithms")
    if not algs or not isinstance(algs, list):
        raise ValueError(f"{path}: 'algorithms' must be a non-empty list")
    worlds = doc.get("worlds")
    if not worlds or not isinstance(worlds, list):
        raise ValueError(f"{path}: needs at least one [[worlds]] table")
    configs = doc.get("configs") or [{}]
    cells = []
    for i, w in enumerate(worlds):
        where = f"{path}: [[worlds]] #{i + 1}"
        spec = _world(w, where)
        try:
            S = make_env(spec).num_states
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from None
        for a in algs:
            max_it, every = budget(S, a)
            for j, c in enumerate(configs):
                fields = {
                    **(agent or {}),
                    **{k: v for k, v in c.items() if k != "name"},
                }
                try:
                    AgentConfig(algorithm=a, **fields)
                except (TypeError, ValueError) as e:
                    raise ValueError(f"{path}: [[configs]] #{j + 1}: {e}") from None
                cell = Cell(
                    algorithm=a,
                    env=spec,
                    seeds=tuple(seeds),
                    max_iterations=int(doc.get("max_iterations", max_it)),
                    eval_every=int(doc.get("eval_every", every)),
                    agent=fields,
                    timing_repeats=int(doc.get("timing_repeats", 1)),
                    dtype=doc.get("dtype"),
                    name=str(c.get("name", f"config{j + 1}")),
                )
                cells.append(cell)
    return SweepFile(cells, doc.get("results"), text)
