"""Helpers of `mfpt_jax.envs.grid`: action tables, successor arrays, the ASCII
parser and argument checks, kept apart so that the `GridWorld` module stays short.
"""

from __future__ import annotations

import numbers

import numpy as np

from mfpt_jax import _checks, precision

ACTIONS_2D = ("N", "NE", "E", "SE", "S", "SW", "W", "NW", "stay")
MOVES_2D = np.array(
    [(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (0, 0)]
)
ACTIONS_3D = ("N", "E", "S", "W", "up", "down", "stay")
MOVES_3D = np.array(  # (layer, row, col)
    [(0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, 0, 0)]
)
# Sutton & Barto (2018), Example 8.1 / Fig. 8.2: the Dyna maze.
DYNA_MAZE = """
.......#G
..#....#.
S.#....#.
..#......
.....#...
.........
"""

CONNECTIVITY = {2: (4, 8), 3: (6,)}  # allowed values per grid dimension


def _table(names, moves, keep):
    sub = moves[list(keep)]
    sub.setflags(write=False)
    return tuple(names[i] for i in keep), sub


# (ndim, connectivity, stay) -> (action names, [A, ndim] moves). The default 2D and
# 3D tables are the module arrays themselves.
TABLES = {
    (2, 8, True): (ACTIONS_2D, MOVES_2D),
    (2, 8, False): _table(ACTIONS_2D, MOVES_2D, range(8)),
    (2, 4, True): _table(ACTIONS_2D, MOVES_2D, (0, 2, 4, 6, 8)),
    (2, 4, False): _table(ACTIONS_2D, MOVES_2D, (0, 2, 4, 6)),
    (3, 6, True): (ACTIONS_3D, MOVES_3D),
    (3, 6, False): _table(ACTIONS_3D, MOVES_3D, range(6)),
}


def cell(c, name, shape):
    """A cell given as a sequence of ints -> tuple; TypeError/ValueError naming it."""
    try:
        coords = tuple(np.atleast_1d(np.asarray(c)).tolist())
    except (ValueError, TypeError):
        coords = None
    if (
        coords is None
        or np.ndim(c) > 1
        or not all(isinstance(x, int) and not isinstance(x, bool) for x in coords)
    ):
        raise TypeError(f"{name} must be a cell: a sequence of ints, got {c!r:.60}")
    if len(coords) != len(shape) or any(
        not 0 <= x < n for x, n in zip(coords, shape, strict=True)
    ):
        raise ValueError(
            f"{name} must be a cell inside the grid of shape {shape}, got {coords}"
        )
    return coords


def geometry(ndim, connectivity, stay, corner_cutting, pay_step_into_goal):
    """Checks the move-set options; returns the connectivity (None -> 8 in 2D,
    6 in 3D)."""
    allowed = CONNECTIVITY[ndim]
    if connectivity is None:
        connectivity = allowed[-1]
    if isinstance(connectivity, bool) or not isinstance(connectivity, numbers.Integral):
        raise TypeError(f"connectivity must be an int, got {connectivity!r}")
    if int(connectivity) not in allowed:
        raise ValueError(
            f"connectivity must be one of {allowed} for a {ndim}D grid, "
            f"got {connectivity}"
        )
    for name, flag in (
        ("stay", stay),
        ("corner_cutting", corner_cutting),
        ("pay_step_into_goal", pay_step_into_goal),
    ):
        if not isinstance(flag, bool | np.bool_):
            raise TypeError(f"{name} must be a bool, got {flag!r}")
    return int(connectivity)


def _real(x, name):
    if np.ndim(x) or np.asarray(x).dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a real number, got {x!r}")
    if not np.isfinite(float(x)):
        raise ValueError(f"{name} must be finite, got {x}")
    return float(x)


def rewards(slip, goal_reward, step_reward, actions):
    """Checks slip and the rewards. Returns (slip, goal_reward, step_reward) with
    step_reward a float, or a tuple of one float per action (in `actions` order)."""
    if np.ndim(slip) or np.asarray(slip).dtype.kind not in "iuf":
        raise TypeError(f"slip must be a real number, got {slip!r}")
    slip = float(slip)
    if not 0.0 <= slip <= 1.0 or not np.isfinite(slip):
        raise ValueError(f"slip must lie in [0, 1], got {slip}")
    goal_reward = _real(goal_reward, "goal_reward")
    if isinstance(step_reward, str | bytes) or not np.iterable(step_reward):
        return slip, goal_reward, _real(step_reward, "step_reward")
    seq = list(step_reward)
    if len(seq) != len(actions):
        raise ValueError(
            f"step_reward must be a real number or one per action ({len(actions)}: "
            f"{', '.join(actions)}), got {len(seq)} values"
        )
    per = tuple(
        _real(r, f"step_reward[{i}] ({a})")
        for i, (r, a) in enumerate(zip(seq, actions, strict=True))
    )
    return slip, goal_reward, per


def successors(free, moves, corner_cutting=True) -> np.ndarray:
    """int32 [S, A]: the state each move leads to (blocked moves stay put).

    Without corner cutting a multi-axis (diagonal) move is blocked unless each of
    its single-axis parts (the two orthogonal neighbours in 2D) is free as well.
    """
    cells = np.argwhere(free)
    shape = np.array(free.shape)

    def landing(offsets):
        target = cells[:, None, :] + offsets[None, :, :]
        inside = np.all((target >= 0) & (target < shape), -1)
        target = np.where(inside[..., None], target, cells[:, None, :])
        flat = np.ravel_multi_index(tuple(np.moveaxis(target, -1, 0)), free.shape)
        return flat, free.ravel()[flat]

    flat, ok = landing(moves)
    if not corner_cutting:
        for axis in range(free.ndim):
            part = np.zeros_like(moves)
            part[:, axis] = moves[:, axis]
            ok = ok & landing(part)[1]
    index = np.cumsum(free.ravel()) - 1
    own = np.arange(len(cells))[:, None]
    return np.where(ok, index[flat], own).astype(np.int32)


def parse_ascii(text):
    """(free bool map, start cell, goal cell) of an ASCII map (see from_ascii)."""
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, got {type(text).__name__}")
    lines = [ln.strip() for ln in text.strip("\n").splitlines()]
    while lines and not lines[0]:
        lines.pop(0)
    while lines and not lines[-1]:
        lines.pop()
    if not lines:
        raise ValueError("text must contain a map, got an empty string")
    layers, cur = [], []
    for ln in lines:
        if ln:
            cur.append(ln)
        elif cur:
            layers.append(cur)
            cur = []
    layers.append(cur)
    width = len(layers[0][0])
    for li, layer in enumerate(layers):
        if len(layer) != len(layers[0]):
            raise ValueError(
                f"text: every layer must have {len(layers[0])} rows, layer {li} "
                f"has {len(layer)}"
            )
        for ri, row in enumerate(layer):
            if len(row) != width:
                raise ValueError(
                    f"text: ragged rows: every row must have {width} characters, "
                    f"row {ri} of layer {li} has {len(row)}"
                )
            bad = set(row) - set("#.SG")
            if bad:
                raise ValueError(
                    f"text: unknown characters {sorted(bad)!r} in row {ri}; "
                    f"allowed are '#', '.', 'S', 'G'"
                )
    grid = np.array([[list(row) for row in layer] for layer in layers])
    if len(layers) == 1:
        grid = grid[0]
    for ch, name in (("S", "start"), ("G", "goal")):
        n = int((grid == ch).sum())
        if n != 1:
            raise ValueError(f"text must contain exactly one {name} '{ch}', found {n}")
    return grid != "#", np.argwhere(grid == "S")[0], np.argwhere(grid == "G")[0]


def random_args(shape, obstacle_density, seed):
    """Checks GridWorld.random's map arguments; returns (shape, density)."""
    if isinstance(shape, str | bytes) or not np.iterable(shape):
        raise TypeError(f"shape must be 2 or 3 positive ints, got {shape!r}")
    shape = tuple(shape)
    if len(shape) not in (2, 3) or not all(
        isinstance(n, int | np.integer) and not isinstance(n, bool) and n >= 1
        for n in shape
    ):
        raise ValueError(f"shape must be 2 or 3 positive ints, got {shape!r}")
    shape = tuple(int(n) for n in shape)
    _checks.entries(shape, "shape: the grid's cells")
    if np.prod(shape) < 2:
        raise ValueError(f"shape must have at least 2 cells, got {shape}")
    if isinstance(obstacle_density, bool) or not isinstance(
        obstacle_density, numbers.Real
    ):
        raise TypeError(
            f"obstacle_density must be a real number, got {obstacle_density!r}"
        )
    density = float(obstacle_density)
    if not 0.0 <= density < 1.0:
        raise ValueError(f"obstacle_density must lie in [0, 1), got {obstacle_density}")
    if seed is not None and not isinstance(
        seed, np.random.Generator | np.random.SeedSequence
    ):
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
            raise TypeError(f"seed must be an int >= 0 or None, got {seed!r}")
        if seed < 0:
            raise ValueError(f"seed must be an int >= 0 or None, got {seed}")
    return shape, density


def check_precision(env, gamma, dtype):
    """PrecisionWarning if the world is deeper than `dtype` resolves (see
    mfpt_jax.precision); the search runs only if S - 1 exceeds the limit.

    The rule's step cost is the largest |step reward|. It knows king moves
    (ndim=2) and face moves (ndim=3); 4-connected 2D grids use the face-move rule,
    whose worst case on an axis is close to theirs under slip."""
    if not _checks.is_concrete(gamma):
        return
    steps = env.step_rewards
    c = float(steps[np.argmax(np.abs(steps))])
    rule = dict(
        gamma=gamma,
        goal_reward=env.goal_reward + c if env.pay_step_into_goal else env.goal_reward,
        step_reward=c,
        slip=env.slip,
        ndim=2 if env.ndim == 2 and env.connectivity in (None, 8) else 3,
    )
    limit = precision.max_reliable_depth(dtype=dtype, **rule)
    if env.num_states - 1 <= limit:
        return
    if env.corner_cutting:
        depth = precision.grid_goal_depth(
            env.free, env.cell_of(env.goal), env.moves, stop_after=limit
        )
    else:
        depth = int(precision.goal_depths(env.successors(), env.goal).max())
    precision.check_depth(depth, dtype, "GridWorld.to_mdp: ", stacklevel=3, **rule)
