"""Worlds as JSON-like specs, so a results row records exactly what it ran on.

Kinds:
  * "random": `GridWorld.random(shape, obstacle_density, map_seed)`, start in the
    first cell and goal in the last.
  * "boxes": axis-aligned boxes in the unit square/cube, rasterised at a given
    resolution (a cell is an obstacle when its centre lies in a box), with start
    and goal given as points. The same boxes at several resolutions give the same
    world at several voxel sizes (paper Fig. 7).
  * "dyna_maze": `GridWorld.dyna_maze(scale)` (Sutton & Barto Example 8.1/8.4).
  * "movingai": a Moving AI benchmark problem, `GridWorld.from_movingai(map, scen,
    scenario)`; a file name that does not exist but is bundled ("arena.map",
    "arena.map.scen") is the bundled file.
  * "gymnasium": a Gymnasium toy-text env by id (FrozenLake, CliffWalking, Taxi),
    its model from `TabularMDP.from_gymnasium`; `make_env` returns a `ModelWorld`.

Coordinates follow the grid's axes: (row, col) in 2D with row 0 at the top, and
(layer, row, col) in 3D with layer 0 at the bottom. Without a "gamma" entry a spec
runs at its world's own discount: 0.95 for the Dyna maze (the book's), 1 for Moving
AI (V* = -path length), 0.99 otherwise.

    spec = random_grid((30, 30), density=0.2, map_seed=0)
    env, mdp = make_mdp(spec)
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from mfpt_jax.envs.grid import GridWorld
from mfpt_jax.mdp import TabularMDP

DEFAULT_GAMMA = {"dyna_maze": 0.95, "movingai": 1.0}
KINDS = ("random", "boxes", "dyna_maze", "movingai", "gymnasium")

# Fig. 1-like 2D block world: start bottom-left, goal top-right, grey blocks.
BLOCKS_2D = {
    "boxes": [
        [[0.10, 0.18], [0.62, 0.30]],
        [[0.45, 0.42], [1.00, 0.54]],
        [[0.00, 0.62], [0.40, 0.72]],
        [[0.55, 0.70], [0.68, 0.92]],
    ],
    "start": [0.95, 0.05],
    "goal": [0.05, 0.95],
}

# Fig. 4/6-like 3D world: two walls across the corridor. The first must be flown
# over (gap on top), the second under (gap at the bottom), with a pillar between.
WALLS_3D = {
    "boxes": [
        [[0.00, 0.00, 0.28], [0.62, 1.00, 0.42]],
        [[0.40, 0.00, 0.58], [1.00, 1.00, 0.72]],
        [[0.00, 0.35, 0.45], [1.00, 0.65, 0.55]],
    ],
    "start": [0.10, 0.50, 0.05],
    "goal": [0.50, 0.50, 0.95],
}


def random_grid(
    shape,
    density=0.2,
    map_seed=0,
    *,
    slip=0.0,
    goal_reward=100.0,
    step_reward=-1.0,
    gamma=0.99,
) -> dict:
    """Spec of a random-obstacle grid (2D `(rows, cols)` or 3D `(layers, rows,
    cols)`)."""
    return {
        "kind": "random",
        "shape": [int(n) for n in shape],
        "density": float(density),
        "map_seed": int(map_seed),
        "slip": float(slip),
        "goal_reward": float(goal_reward),
        "step_reward": float(step_reward),
        "gamma": float(gamma),
    }


def box_world(
    resolution,
    boxes=None,
    start=None,
    goal=None,
    *,
    slip=0.0,
    goal_reward=100.0,
    step_reward=-1.0,
    gamma=0.99,
) -> dict:
    """Spec of a box world rasterised at `resolution` cells per axis.

    Args:
      resolution: int (same on every axis) or one int per axis.
      boxes: list of [lo, hi] corner pairs in [0, 1]^d; default `BLOCKS_2D` or
        `WALLS_3D` (by the dimension of `start`, or of `resolution` if a tuple).
      start, goal: points in [0, 1]^d; default from the same preset.
    """
    if boxes is None:
        dim = (
            len(start)
            if start is not None
            else (len(resolution) if np.ndim(resolution) else 2)
        )
        preset = BLOCKS_2D if dim == 2 else WALLS_3D
        boxes = preset["boxes"]
        start = preset["start"] if start is None else start
        goal = preset["goal"] if goal is None else goal
    if start is None or goal is None:
        raise ValueError("box_world: give start and goal points with custom boxes")
    dim = len(start)
    res = [int(resolution)] * dim if np.ndim(resolution) == 0 else list(resolution)
    return {
        "kind": "boxes",
        "resolution": [int(r) for r in res],
        "boxes": [[[float(c) for c in lo], [float(c) for c in hi]] for lo, hi in boxes],
        "start": [float(c) for c in start],
        "goal": [float(c) for c in goal],
        "slip": float(slip),
        "goal_reward": float(goal_reward),
        "step_reward": float(step_reward),
        "gamma": float(gamma),
    }


def dyna_maze_world(scale=1, *, slip=0.0, gamma=0.95) -> dict:
    """Spec of the Dyna maze with k x k blocks per cell (`GridWorld.dyna_maze`)."""
    return {
        "kind": "dyna_maze",
        "scale": int(scale),
        "slip": float(slip),
        "gamma": float(gamma),
    }


def movingai_world(
    map_path,
    scen_path=None,
    scenario=0,
    *,
    start=None,
    goal=None,
    slip=0.0,
    drop_unreachable=False,
    gamma=1.0,
) -> dict:
    """Spec of a Moving AI benchmark problem (`mfpt_jax.envs.movingai.load`):
    problem `scenario` of `scen_path`, or the cells `start` and `goal`."""
    spec = {
        "kind": "movingai",
        "map": os.fspath(map_path),
        "scen": None if scen_path is None else os.fspath(scen_path),
        "scenario": int(scenario),
        "slip": float(slip),
        "drop_unreachable": bool(drop_unreachable),
        "gamma": float(gamma),
    }
    if start is not None or goal is not None:
        spec["start"] = None if start is None else [int(c) for c in start]
        spec["goal"] = None if goal is None else [int(c) for c in goal]
    return spec


def gymnasium_world(env_id, *, kwargs=None, start=None, goal=None, gamma=0.99):
    """Spec of a Gymnasium toy-text env, e.g. `gymnasium_world("FrozenLake-v1",
    kwargs={"is_slippery": False})`; `start`/`goal` override the defaults of
    `ModelWorld.of_gymnasium`."""
    spec = {
        "kind": "gymnasium",
        "id": str(env_id),
        "kwargs": dict(kwargs or {}),
        "gamma": float(gamma),
    }
    for name, v in (("start", start), ("goal", goal)):
        if v is not None:
            spec[name] = int(v)
    return spec


@dataclasses.dataclass(frozen=True, eq=False)
class ModelWorld:
    """A world known by its model only (a Gymnasium toy-text table), with what
    sweeps read from a `GridWorld`: `start`, `goal`, `num_states`, `to_mdp`.

    Attributes:
      env: the Gymnasium env whose `unwrapped.P` table is the model.
      start: the fixed start state, or None where episodes start at random.
      goal: the target: a state index, or a bool mask [S].
      num_states, num_actions: the model's sizes (Taxi's has one extra absorbing
        state, see `mfpt_jax.envs.gymnasium`).
    """

    env: object
    start: int | None
    goal: int | np.ndarray
    num_states: int
    num_actions: int

    @classmethod
    def of_gymnasium(cls, env, start=None, goal=None) -> ModelWorld:
        """Defaults: the start is the initial state when the env's
        `initial_state_distrib` is a point mass (else None); the goal is the
        terminal state(s) entered by the highest-reward transitions into terminal
        states (FrozenLake: the goal, not the holes; CliffWalking: 47; Taxi: the
        absorbing drop-off state 500)."""
        mdp = TabularMDP.from_gymnasium(env, 0.99)
        S = mdp.num_states
        if start is None:
            init = getattr(env.unwrapped, "initial_state_distrib", None)
            init = None if init is None else np.asarray(init, float)
            if init is not None and init.shape == (len(init),) and init.max() == 1:
                start = int(np.argmax(init))
        if goal is None:
            ns, pr = np.asarray(mdp.next_state), np.asarray(mdp.prob)
            rw, term = np.asarray(mdp.reward), np.asarray(mdp.terminal)
            into = term[ns] & (pr > 0)
            if not into.any():
                raise ValueError(f"{env}: no terminal state; give the spec a 'goal'")
            goal = np.zeros(S, bool)
            goal[ns[into & (rw == rw[into].max())]] = True
            goal = int(np.flatnonzero(goal)[0]) if goal.sum() == 1 else goal
        for name, v in (("start", start), ("goal", goal)):
            if isinstance(v, int) and not 0 <= v < S:
                raise ValueError(f"{name} must lie in [0, {S}), got {v}")
        return cls(env, start, goal, S, mdp.num_actions)

    def to_mdp(self, gamma=0.99, dtype=None) -> TabularMDP:
        return TabularMDP.from_gymnasium(self.env, gamma, dtype=dtype)


def rasterize(boxes, resolution) -> np.ndarray:
    """bool array of shape `resolution`: True where the cell centre is in no box.

    A box [lo, hi] holds the points p with lo <= p < hi on every axis.
    """
    res = tuple(int(r) for r in resolution)
    if any(r < 1 for r in res):
        raise ValueError(f"resolution must be positive, got {res}")
    centres = np.meshgrid(*[(np.arange(r) + 0.5) / r for r in res], indexing="ij")
    blocked = np.zeros(res, bool)
    for lo, hi in boxes:
        if len(lo) != len(res) or len(hi) != len(res):
            raise ValueError(
                f"box corners must have {len(res)} coordinates, got {lo}, {hi}"
            )
        inside = np.ones(res, bool)
        for c, a, b in zip(centres, lo, hi, strict=True):
            inside &= (c >= a) & (c < b)
        blocked |= inside
    return ~blocked


def point_to_cell(point, resolution) -> tuple[int, ...]:
    """The cell containing a point of [0, 1]^d."""
    return tuple(
        int(min(max(int(np.floor(p * r)), 0), r - 1))
        for p, r in zip(point, resolution, strict=True)
    )


def _data_file(path):
    """A path, or the bundled Moving AI file of that name if no such file exists."""
    if path is None or os.path.exists(path) or os.path.dirname(path):
        return path
    from mfpt_jax.envs import movingai

    try:
        return movingai.bundled(path)
    except ValueError:
        return path  # the loader reports the missing file


def make_env(spec: dict) -> GridWorld | ModelWorld:
    """Builds the world of a spec (see `random_grid`, `box_world`,
    `dyna_maze_world`, `movingai_world`, `gymnasium_world`)."""
    kind = spec.get("kind")
    common = {k: spec[k] for k in ("slip", "goal_reward", "step_reward") if k in spec}
    if kind == "random":
        return GridWorld.random(
            tuple(spec["shape"]),
            spec.get("density", 0.2),
            spec.get("map_seed", 0),
            **common,
        )
    if kind == "boxes":
        res = spec["resolution"]
        free = rasterize(spec["boxes"], res)
        start = point_to_cell(spec["start"], res)
        goal = point_to_cell(spec["goal"], res)
        for name, cell in (("start", start), ("goal", goal)):
            if not free[cell]:
                raise ValueError(
                    f"box world at resolution {res}: the {name} point "
                    f"{spec[name]} falls in an obstacle"
                )
        env = GridWorld.from_array(free, start, goal, **common)
        if not env.connected():
            raise ValueError(
                f"box world at resolution {res}: the goal cannot be reached from "
                "the start (a gap is narrower than one cell; raise the resolution)"
            )
        return env
    if kind == "dyna_maze":
        return GridWorld.dyna_maze(spec.get("scale", 1), **common)
    if kind == "movingai":
        from mfpt_jax.envs import movingai

        cells = {k: spec[k] for k in ("start", "goal") if spec.get(k) is not None}
        return movingai.load(
            _data_file(spec["map"]),
            _data_file(spec.get("scen")),
            spec.get("scenario", 0),
            slip=spec.get("slip", 0.0),
            drop_unreachable=spec.get("drop_unreachable", False),
            **cells,
        )
    if kind == "gymnasium":
        import gymnasium

        env = gymnasium.make(spec["id"], **spec.get("kwargs", {}))
        return ModelWorld.of_gymnasium(env, spec.get("start"), spec.get("goal"))
    raise ValueError(f"spec['kind'] must be one of {KINDS}, got {kind!r}")


def make_mdp(spec: dict, dtype=None):
    """(env, mdp) of a spec; gamma from the spec (default: `DEFAULT_GAMMA` of its
    kind, else 0.99)."""
    env = make_env(spec)
    gamma = spec.get("gamma", DEFAULT_GAMMA.get(spec.get("kind"), 0.99))
    return env, env.to_mdp(gamma=gamma, dtype=dtype)


def describe(spec: dict) -> str:
    """Short label such as '30x30 random', '10x10x10 boxes', 'dyna maze x3',
    'arena.map #7' or 'FrozenLake-v1'."""
    kind = spec.get("kind", "?")
    if kind == "dyna_maze":
        return f"dyna maze x{spec.get('scale', 1)}"
    if kind == "movingai":
        where = f"#{spec.get('scenario', 0)}" if spec.get("scen") else "start-goal"
        return f"{os.path.basename(spec['map'])} {where}"
    if kind == "gymnasium":
        return str(spec.get("id"))
    dims = spec.get("shape") or spec.get("resolution")
    return "x".join(str(d) for d in dims) + " " + kind
