"""Moving AI Lab grid pathfinding benchmarks as `GridWorld`s.

The benchmark (Sturtevant 2012, "Benchmarks for grid-based pathfinding", IEEE
TCIAIG 4(2)) is a set of `.map` files and `.scen` files of start/goal problems
with their optimal path lengths; get the maps at
https://movingai.com/benchmarks/grids.html (formats: .../benchmarks/formats.html).
One small map ships with this package: `bundled("arena.map")` and
`bundled("arena.map.scen")` (Dragon Age: Origins "arena", 49 x 49, 160 problems;
source and terms in `mfpt_jax/envs/data/README.md`).

`.map`: the lines `type octile`, `height H`, `width W`, `map`, then H rows of W
characters, (0, 0) at the top left. Terrain: `.` and `G` ground, `S` swamp
(enterable from ground): passable; `@` and `O` out of bounds, `T` trees: blocked;
`W` water is traversable only from water, so from a start on ground (every
octile problem) it is never entered: blocked here. `S` and `G` are terrain, not
the start and the goal.

`.scen`: a `version 1` line, then one problem per line: bucket, map, map width,
map height, start x, start y, goal x, goal y, optimal length (x is the column, y
the row).

The world: states are all passable cells; 8 actions N, NE, E, SE, S, SW, W, NW (no
stay); no corner cutting (a diagonal move needs both orthogonal neighbours
passable, otherwise the agent stays in place); a straight move pays -1, a diagonal
-sqrt(2), the move into the goal included (`goal_reward=0`,
`pay_step_into_goal=True`). So with gamma = 1, V*(start) = -(optimal length).

Unreachable parts. Cells that cannot reach the goal stay states by default; at
gamma = 1 their optimal value is -inf, and value iteration on them never settles
(it runs to `max_sweeps`, their values falling by at least 1 per sweep, while
the values of goal-reaching states are exact after enough sweeps). Use gamma < 1,
or `drop_unreachable=True` to make them obstacles. A start that cannot reach the
goal is refused with a ValueError.
"""

from __future__ import annotations

import math
import numbers
import os
from importlib import resources
from typing import NamedTuple

import numpy as np

from mfpt_jax.envs import _gridtools as _tools
from mfpt_jax.envs.grid import GridWorld

__all__ = ["OCTILE_STEP_REWARD", "Scenario", "bundled", "load", "read_map", "read_scen"]

PASSABLE = frozenset(".GS")
BLOCKED = frozenset("@OTW")
# N, NE, E, SE, S, SW, W, NW
OCTILE_STEP_REWARD = tuple(-math.sqrt(2.0) if i % 2 else -1.0 for i in range(8))


class Scenario(NamedTuple):
    """One problem of a `.scen` file; cells are (row, col) = (y, x)."""

    bucket: int
    map: str
    width: int
    height: int
    start: tuple[int, int]
    goal: tuple[int, int]
    optimal_length: float


def bundled(name: str) -> str:
    """Path of a map or scenario file shipped with the package ("arena.map",
    "arena.map.scen")."""
    path = resources.files("mfpt_jax.envs").joinpath("data", name)
    if name.startswith((".", "/")) or not path.is_file():
        raise ValueError(f"no bundled Moving AI file {name!r}; try 'arena.map'")
    return str(path)


def _read(path, what):
    if not isinstance(path, str | os.PathLike):
        raise TypeError(f"{what} must be a path, got {type(path).__name__}")
    with open(path, encoding="ascii") as f:
        return f.read().splitlines()


def read_map(path) -> np.ndarray:
    """bool [H, W]: True on passable cells of a `.map` file."""
    lines = _read(path, "map_path")
    head = {}
    i = 0
    while i < len(lines) and lines[i].strip() != "map":
        parts = lines[i].split()
        if len(parts) != 2 or parts[0] not in ("type", "height", "width"):
            raise ValueError(f"{path}: bad header line {i + 1}: {lines[i]!r}")
        head[parts[0]] = parts[1]
        i += 1
    if head.get("type") != "octile" or not {"height", "width"} <= head.keys():
        raise ValueError(
            f"{path}: the header must give 'type octile', 'height H', 'width W' "
            f"and 'map', got {head}"
        )
    try:
        H, W = int(head["height"]), int(head["width"])
    except ValueError:
        raise ValueError(f"{path}: height and width must be ints, got {head}") from None
    rows = [ln.rstrip() for ln in lines[i + 1 :]]
    while rows and not rows[-1]:
        rows.pop()
    if H < 1 or W < 1 or len(rows) != H:
        raise ValueError(f"{path}: the header says {H} rows, found {len(rows)}")
    for r, row in enumerate(rows):
        bad = set(row) - PASSABLE - BLOCKED
        if len(row) != W or bad:
            raise ValueError(
                f"{path}: map row {r} must have {W} characters out of "
                f"{''.join(sorted(PASSABLE | BLOCKED))}, got {len(row)}"
                + (f" with {sorted(bad)}" if bad else "")
            )
    return np.array([[ch in PASSABLE for ch in row] for row in rows], bool)


def read_scen(path) -> list[Scenario]:
    """The problems of a `.scen` file (version 1), in file order."""
    lines = [ln for ln in _read(path, "scen_path") if ln.strip()]
    if not lines or lines[0].split()[:1] != ["version"]:
        raise ValueError(f"{path}: a .scen file must begin with 'version 1'")
    out = []
    for n, ln in enumerate(lines[1:], start=2):
        f = ln.split("\t") if "\t" in ln else ln.split()
        try:
            if len(f) != 9:
                raise ValueError
            b, w, h, sx, sy, gx, gy = (int(x) for x in (f[0], *f[2:8]))
            out.append(Scenario(b, f[1], w, h, (sy, sx), (gy, gx), float(f[8])))
        except ValueError:
            raise ValueError(
                f"{path}: line {n} must have 9 fields (bucket, map, width, height, "
                f"start x, start y, goal x, goal y, optimal length), got {ln!r}"
            ) from None
    return out


def _component(free, start):
    """bool [H, W]: the cells reachable from `start` under the benchmark's moves."""
    succ = _tools.successors(free, _tools.TABLES[(2, 8, False)][1], False)
    index = np.cumsum(free.ravel()) - 1
    seen = np.zeros(len(succ), bool)
    frontier = np.array([index[np.ravel_multi_index(start, free.shape)]])
    seen[frontier] = True
    while frontier.size:
        nxt = np.unique(succ[frontier])
        frontier = nxt[~seen[nxt]]
        seen[frontier] = True
    out = np.zeros_like(free)
    out[free] = seen
    return out


def load(
    map_path,
    scen_path=None,
    scenario: int = 0,
    *,
    start=None,
    goal=None,
    slip=0.0,
    drop_unreachable: bool = False,
) -> GridWorld:
    """A benchmark problem as a `GridWorld` (rules in the module docstring).

    Args:
      map_path: a `.map` file.
      scen_path: a `.scen` file; its problem number `scenario` (0-based, file
        order) gives start and goal. Without it, give `start` and `goal`.
      scenario: int in [0, number of problems).
      start, goal: (row, col) cells, only without `scen_path`.
      slip: as in `GridWorld.from_array`.
      drop_unreachable: make the passable cells the start cannot reach obstacles.

    Returns:
      The world; its shortest path from start to goal costs the problem's
      optimal length (-V*(start) at gamma = 1).
    """
    free = read_map(map_path)
    if scen_path is None:
        if start is None or goal is None:
            raise ValueError("give scen_path, or both start and goal cells")
    else:
        if start is not None or goal is not None:
            raise ValueError("start and goal come from scen_path; give one or other")
        problems = read_scen(scen_path)
        if isinstance(scenario, bool) or not isinstance(scenario, numbers.Integral):
            raise TypeError(f"scenario must be an int, got {scenario!r}")
        if not 0 <= scenario < len(problems):
            raise ValueError(
                f"scenario must lie in [0, {len(problems)}) for {scen_path}, "
                f"got {scenario}"
            )
        p = problems[scenario]
        if (p.height, p.width) != free.shape:
            raise ValueError(
                f"scenario {scenario} is for a {p.width} x {p.height} map (width x "
                f"height), {map_path} is {free.shape[1]} x {free.shape[0]}"
            )
        start, goal = p.start, p.goal
    start = _tools.cell(start, "start", free.shape)
    goal = _tools.cell(goal, "goal", free.shape)
    for name, cell in (("start", start), ("goal", goal)):
        if not free[cell]:
            raise ValueError(f"{name} {cell} is not a passable cell of {map_path}")
    if drop_unreachable:
        free = _component(free, start)
    env = GridWorld.from_array(
        free,
        start,
        goal,
        slip=slip,
        goal_reward=0.0,
        step_reward=OCTILE_STEP_REWARD,
        stay=False,
        corner_cutting=False,
        pay_step_into_goal=True,
    )
    if not env.connected():
        raise ValueError(
            f"the goal {goal} cannot be reached from the start {start} on {map_path}"
        )
    return env
