"""2D and 3D grid worlds with obstacles, a start, a goal and optional slip.

2D maps have shape (rows, cols), row 0 at the top (north); 9 actions:
N, NE, E, SE, S, SW, W, NW, stay. 3D maps have shape (layers, rows, cols), layer 0
at the bottom; 7 actions: N, E, S, W, up, down, stay.

States are the free cells, numbered row-major (layer-major in 3D). A move into an
obstacle or off the grid leaves the agent where it is. With probability 1 - slip the
chosen action is executed; with probability slip an action drawn uniformly from all
actions is executed instead. Entering the goal pays `goal_reward`, every other
transition `step_reward`; the goal is terminal.
"""

from __future__ import annotations

import dataclasses
import numbers

import jax.numpy as jnp
import numpy as np

from mfpt_jax import _checks, precision
from mfpt_jax.mdp import TabularMDP

ACTIONS_2D = ("N", "NE", "E", "SE", "S", "SW", "W", "NW", "stay")
MOVES_2D = np.array(
    [(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (0, 0)]
)
ACTIONS_3D = ("N", "E", "S", "W", "up", "down", "stay")
MOVES_3D = np.array(  # (layer, row, col)
    [(0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, 0, 0)]
)
_CHARS = set("#.SG")


def _cell(cell, name, shape):
    """A cell given as a sequence of ints -> tuple; TypeError/ValueError naming it."""
    try:
        coords = tuple(np.atleast_1d(np.asarray(cell)).tolist())
    except (ValueError, TypeError):
        coords = None
    if (
        coords is None
        or np.ndim(cell) > 1
        or not all(isinstance(c, int) and not isinstance(c, bool) for c in coords)
    ):
        raise TypeError(f"{name} must be a cell: a sequence of ints, got {cell!r:.60}")
    if len(coords) != len(shape) or any(
        not 0 <= c < n for c, n in zip(coords, shape, strict=True)
    ):
        raise ValueError(
            f"{name} must be a cell inside the grid of shape {shape}, got {coords}"
        )
    return coords


@dataclasses.dataclass(frozen=True, eq=False)
class GridWorld:
    """A grid world. Build it with `from_ascii`, `from_array` or `random`.

    Attributes:
      free: bool (rows, cols) or (layers, rows, cols): True where there is no
        obstacle.
      start: state index of the start cell.
      goal: state index of the goal cell.
      slip: probability that a uniformly random action replaces the chosen one.
      goal_reward: reward for entering the goal.
      step_reward: reward of every other transition.
    """

    free: np.ndarray
    start: int
    goal: int
    slip: float = 0.0
    goal_reward: float = 100.0
    step_reward: float = -1.0

    # -- construction ---------------------------------------------------------------

    @classmethod
    def from_array(
        cls, free, start, goal, *, slip=0.0, goal_reward=100.0, step_reward=-1.0
    ) -> GridWorld:
        """From a bool array of free cells and start/goal *cells* (coordinates)."""
        free = _checks.host_array(free, "free")
        if free.dtype != bool:
            raise TypeError(f"free must be a bool array, got dtype {free.dtype}")
        if free.ndim not in (2, 3) or min(free.shape, default=0) < 1:
            raise ValueError(
                f"free must be a non-empty 2D (rows, cols) or 3D (layers, rows, cols) "
                f"array, got shape {free.shape}"
            )
        _checks.entries(free.shape, "free: the grid's cells")
        cells = {}
        for name, cell in (("start", start), ("goal", goal)):
            cell = _cell(cell, name, free.shape)
            if not free[cell]:
                raise ValueError(f"{name} cell {cell} is an obstacle")
            cells[name] = cell
        if cells["start"] == cells["goal"]:
            raise ValueError(f"start and goal must differ, both are {cells['start']}")
        for name, x in (
            ("slip", slip),
            ("goal_reward", goal_reward),
            ("step_reward", step_reward),
        ):
            if np.ndim(x) or np.asarray(x).dtype.kind not in "iuf":
                raise TypeError(f"{name} must be a real number, got {x!r}")
        slip = float(slip)
        if not 0.0 <= slip <= 1.0 or not np.isfinite(slip):
            raise ValueError(f"slip must lie in [0, 1], got {slip}")
        for name, r in (("goal_reward", goal_reward), ("step_reward", step_reward)):
            if not np.isfinite(float(r)):
                raise ValueError(f"{name} must be finite, got {r}")
        index = np.cumsum(free.ravel()) - 1
        flat = lambda c: int(np.ravel_multi_index(c, free.shape))  # noqa: E731
        return cls(
            free=free.copy(),
            start=int(index[flat(cells["start"])]),
            goal=int(index[flat(cells["goal"])]),
            slip=slip,
            goal_reward=float(goal_reward),
            step_reward=float(step_reward),
        )

    @classmethod
    def from_ascii(
        cls, text: str, *, slip=0.0, goal_reward=100.0, step_reward=-1.0
    ) -> GridWorld:
        """Parses a map: `#` obstacle, `.` free, `S` start, `G` goal.

        A 3D map is a list of 2D layers, bottom first, separated by blank lines.
        Leading and trailing blank lines and surrounding spaces are ignored.
        """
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
                bad = set(row) - _CHARS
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
                raise ValueError(
                    f"text must contain exactly one {name} '{ch}', found {n}"
                )
        start = np.argwhere(grid == "S")[0]
        goal = np.argwhere(grid == "G")[0]
        return cls.from_array(
            grid != "#",
            start,
            goal,
            slip=slip,
            goal_reward=goal_reward,
            step_reward=step_reward,
        )

    @classmethod
    def random(
        cls,
        shape,
        obstacle_density: float = 0.2,
        seed: int = 0,
        *,
        start=None,
        goal=None,
        slip=0.0,
        goal_reward=100.0,
        step_reward=-1.0,
        max_tries: int = 100,
    ) -> GridWorld:
        """A random map with i.i.d. obstacles and a guaranteed start-to-goal path.

        Args:
          shape: (rows, cols) or (layers, rows, cols).
          obstacle_density: probability that a cell is an obstacle, in [0, 1).
          seed: NumPy seed (maps are built on the host).
          start, goal: cells (default: the first and the last cell of the grid);
            they are always kept free.
          max_tries: maps drawn before giving up with a ValueError.
        """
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
            raise ValueError(
                f"obstacle_density must lie in [0, 1), got {obstacle_density}"
            )
        if seed is not None and not isinstance(
            seed, np.random.Generator | np.random.SeedSequence
        ):
            if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
                raise TypeError(f"seed must be an int >= 0 or None, got {seed!r}")
            if seed < 0:
                raise ValueError(f"seed must be an int >= 0 or None, got {seed}")
        max_tries = _checks.positive_int(max_tries, "max_tries")
        last = tuple(n - 1 for n in shape)
        start = (0,) * len(shape) if start is None else _cell(start, "start", shape)
        goal = last if goal is None else _cell(goal, "goal", shape)
        rng = np.random.default_rng(seed)
        for _ in range(max_tries):
            free = rng.random(shape) >= density
            try:
                free[start] = True
                free[goal] = True
            except (IndexError, TypeError) as e:
                raise ValueError(
                    f"start {start} and goal {goal} must be cells of shape {shape}"
                ) from e
            env = cls.from_array(
                free,
                start,
                goal,
                slip=slip,
                goal_reward=goal_reward,
                step_reward=step_reward,
            )
            if env.connected():
                return env
        raise ValueError(
            f"GridWorld.random: no map out of max_tries={max_tries} with "
            f"obstacle_density={density} connects start {start} and goal {goal}; "
            "lower obstacle_density or raise max_tries"
        )

    # -- geometry -------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, ...]:
        return self.free.shape

    @property
    def ndim(self) -> int:
        return self.free.ndim

    @property
    def num_states(self) -> int:
        return int(self.free.sum())

    @property
    def num_actions(self) -> int:
        return len(self.action_names)

    @property
    def action_names(self) -> tuple[str, ...]:
        return ACTIONS_2D if self.ndim == 2 else ACTIONS_3D

    @property
    def moves(self) -> np.ndarray:
        """[A, ndim] cell offset of each action."""
        return MOVES_2D if self.ndim == 2 else MOVES_3D

    @property
    def cells(self) -> np.ndarray:
        """int [S, ndim] the cell of each state."""
        return np.argwhere(self.free)

    def cell_of(self, state) -> tuple[int, ...]:
        """The cell (coordinates) of a state index."""
        if isinstance(state, bool) or not isinstance(state, int | np.integer):
            raise TypeError(f"state must be an int state index, got {state!r}")
        if not 0 <= state < self.num_states:
            raise ValueError(f"state must lie in [0, {self.num_states}), got {state}")
        return tuple(int(c) for c in self.cells[state])

    def state_of(self, cell) -> int:
        """The state index of a free cell."""
        cell = tuple(int(c) for c in cell)
        if len(cell) != self.ndim or any(
            not 0 <= c < n for c, n in zip(cell, self.shape, strict=True)
        ):
            raise ValueError(
                f"cell must lie inside the grid of shape {self.shape}, got {cell}"
            )
        if not self.free[cell]:
            raise ValueError(f"cell {cell} is an obstacle, not a state")
        index = np.cumsum(self.free.ravel()) - 1
        return int(index[np.ravel_multi_index(cell, self.shape)])

    def state_grid(self) -> np.ndarray:
        """int array of the map's shape: state index of each cell, -1 on obstacles."""
        out = np.full(self.shape, -1, np.int64)
        out[self.free] = np.arange(self.num_states)
        return out

    def successors(self) -> np.ndarray:
        """int32 [S, A]: the state each action leads to when executed."""
        cells = self.cells
        target = cells[:, None, :] + self.moves[None, :, :]
        inside = np.all((target >= 0) & (target < np.array(self.shape)), -1)
        target = np.where(inside[..., None], target, cells[:, None, :])
        flat = np.ravel_multi_index(tuple(np.moveaxis(target, -1, 0)), self.shape)
        ok = self.free.ravel()[flat]
        index = np.cumsum(self.free.ravel()) - 1
        own = np.arange(self.num_states)[:, None]
        return np.where(ok, index[flat], own).astype(np.int32)

    def connected(self) -> bool:
        """Whether the goal can be reached from the start (deterministic moves)."""
        succ = self.successors()
        seen = np.zeros(self.num_states, bool)
        seen[self.start] = True
        frontier = np.array([self.start])
        while frontier.size:
            nxt = np.unique(succ[frontier].ravel())
            nxt = nxt[~seen[nxt]]
            seen[nxt] = True
            frontier = nxt
        return bool(seen[self.goal])

    # -- model ----------------------------------------------------------------------

    def to_mdp(self, gamma=0.99, dtype=None) -> TabularMDP:
        """The true model. K = A successors per pair (the outcome of each action),
        or K = 1 without slip.

        Args:
          gamma: discount in (0, 1].
          dtype: float dtype (default: jax's default float).
        """
        gamma = _checks.discount(gamma)
        dtype = _checks.float_dtype(dtype, jnp.zeros(()))
        _checks.reward_bound(
            [self.goal_reward, self.step_reward], dtype, "goal_reward/step_reward"
        )
        self._check_precision(gamma, dtype)
        succ = self.successors()
        S, A = succ.shape
        if self.slip == 0.0:
            next_state = succ[:, :, None]
            prob = np.ones((S, A, 1), dtype)
        else:
            next_state = np.broadcast_to(succ[:, None, :], (S, A, A))
            prob = np.full((S, A, A), self.slip / A, dtype)
            prob[:, np.arange(A), np.arange(A)] += 1.0 - self.slip
        reward = np.where(next_state == self.goal, self.goal_reward, self.step_reward)
        terminal = np.zeros(S, bool)
        terminal[self.goal] = True
        return TabularMDP(
            next_state=jnp.asarray(next_state, jnp.int32),
            prob=jnp.asarray(prob, dtype),
            reward=jnp.asarray(reward, dtype),
            terminal=jnp.asarray(terminal),
            gamma=jnp.asarray(gamma, dtype),
        )

    def _check_precision(self, gamma, dtype):
        """PrecisionWarning if the map is deeper than `dtype` resolves (see
        mfpt_jax.precision); the search runs only if S - 1 exceeds the limit."""
        if not _checks.is_concrete(gamma):
            return
        rule = dict(
            gamma=gamma,
            goal_reward=self.goal_reward,
            step_reward=self.step_reward,
            slip=self.slip,
            ndim=self.ndim,
        )
        limit = precision.max_reliable_depth(dtype=dtype, **rule)
        if self.num_states - 1 <= limit:
            return
        depth = precision.grid_goal_depth(
            self.free, self.cell_of(self.goal), self.moves, stop_after=limit
        )
        precision.check_depth(depth, dtype, "GridWorld.to_mdp: ", stacklevel=3, **rule)

    def to_ascii(self) -> str:
        """The map as text (layers bottom first, separated by blank lines)."""
        chars = np.where(self.free, ".", "#").astype("<U1")
        chars[tuple(self.cells[self.start])] = "S"
        chars[tuple(self.cells[self.goal])] = "G"
        if self.ndim == 2:
            return "\n".join("".join(r) for r in chars)
        return "\n\n".join("\n".join("".join(r) for r in layer) for layer in chars)
