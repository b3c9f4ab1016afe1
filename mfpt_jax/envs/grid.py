"""2D and 3D grid worlds with obstacles, a start, a goal and optional slip.

2D maps have shape (rows, cols), row 0 at the top (north). Actions: with
`connectivity=8` (the default) the 9 king moves N, NE, E, SE, S, SW, W, NW, stay;
with `connectivity=4` the 5 moves N, E, S, W, stay. `stay=False` drops the stay
action (8 or 4 actions). 3D maps have shape (layers, rows, cols), layer 0 at the
bottom; 7 actions: N, E, S, W, up, down, stay (6 without stay).

States are the free cells, numbered row-major (layer-major in 3D). A move into an
obstacle or off the grid leaves the agent where it is; with `corner_cutting=False`
so does a diagonal move unless both orthogonal neighbours it passes are free. With
probability 1 - slip the chosen action is executed; with probability slip an action
drawn uniformly from all actions is executed instead.

Rewards. `step_reward` is one number, or one number per action (in
`action_names` order), paid for the action actually executed. Entering the goal
pays `goal_reward` instead, or `goal_reward` plus the move's step reward with
`pay_step_into_goal=True` (path-cost worlds: goal_reward = 0 and every move,
including the one into the goal, costs its step reward). The goal is terminal.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from mfpt_jax import _checks
from mfpt_jax.envs import _gridtools as _tools
from mfpt_jax.envs._gridtools import ACTIONS_2D, ACTIONS_3D, MOVES_2D, MOVES_3D
from mfpt_jax.mdp import TabularMDP

__all__ = ["ACTIONS_2D", "ACTIONS_3D", "MOVES_2D", "MOVES_3D", "GridWorld"]


@dataclasses.dataclass(frozen=True, eq=False)
class GridWorld:
    """A grid world. Build it with `from_ascii`, `from_array`, `random`,
    `dyna_maze` or `from_movingai`.

    Attributes:
      free: bool (rows, cols) or (layers, rows, cols): True where there is no
        obstacle.
      start: state index of the start cell.
      goal: state index of the goal cell.
      slip: probability that a uniformly random action replaces the chosen one.
      goal_reward: reward for entering the goal.
      step_reward: reward of every other transition: a float, or a tuple of one
        float per action (the executed action's is paid).
      connectivity: 2D: 8 (king moves) or 4; 3D: 6. None means the default.
      stay: whether there is a stay action (the last one).
      corner_cutting: whether a diagonal move may pass a blocked orthogonal
        neighbour.
      pay_step_into_goal: whether entering the goal pays the move's step reward
        on top of `goal_reward`.
    """

    free: np.ndarray
    start: int
    goal: int
    slip: float = 0.0
    goal_reward: float = 100.0
    step_reward: float | tuple[float, ...] = -1.0
    connectivity: int | None = None
    stay: bool = True
    corner_cutting: bool = True
    pay_step_into_goal: bool = False

    # -- construction ---------------------------------------------------------------

    @classmethod
    def from_array(
        cls,
        free,
        start,
        goal,
        *,
        slip=0.0,
        goal_reward=100.0,
        step_reward=-1.0,
        connectivity=None,
        stay=True,
        corner_cutting=True,
        pay_step_into_goal=False,
    ) -> GridWorld:
        """From a bool array of free cells and start/goal *cells* (coordinates).

        Args:
          free: bool (rows, cols) or (layers, rows, cols).
          start, goal: cells (sequences of ints), free and distinct.
          slip: in [0, 1].
          goal_reward: finite float.
          step_reward: finite float, or a sequence of one per action.
          connectivity: 2D: 8 (default) or 4; 3D: 6 (default).
          stay: include the stay action.
          corner_cutting: allow diagonal moves past a blocked orthogonal neighbour.
          pay_step_into_goal: the move into the goal also pays its step reward.
        """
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
            cell = _tools.cell(cell, name, free.shape)
            if not free[cell]:
                raise ValueError(f"{name} cell {cell} is an obstacle")
            cells[name] = cell
        if cells["start"] == cells["goal"]:
            raise ValueError(f"start and goal must differ, both are {cells['start']}")
        conn = _tools.geometry(
            free.ndim, connectivity, stay, corner_cutting, pay_step_into_goal
        )
        names = _tools.TABLES[(free.ndim, conn, bool(stay))][0]
        slip, goal_reward, step_reward = _tools.rewards(
            slip, goal_reward, step_reward, names
        )
        index = np.cumsum(free.ravel()) - 1
        flat = lambda c: int(np.ravel_multi_index(c, free.shape))  # noqa: E731
        return cls(
            free=free.copy(),
            start=int(index[flat(cells["start"])]),
            goal=int(index[flat(cells["goal"])]),
            slip=slip,
            goal_reward=goal_reward,
            step_reward=step_reward,
            connectivity=conn,
            stay=bool(stay),
            corner_cutting=bool(corner_cutting),
            pay_step_into_goal=bool(pay_step_into_goal),
        )

    @classmethod
    def from_ascii(cls, text: str, **options) -> GridWorld:
        """Parses a map: `#` obstacle, `.` free, `S` start, `G` goal.

        A 3D map is a list of 2D layers, bottom first, separated by blank lines.
        Leading and trailing blank lines and surrounding spaces are ignored.
        `options` are `from_array`'s keywords (slip, rewards, connectivity, ...).
        """
        free, start, goal = _tools.parse_ascii(text)
        return cls.from_array(free, start, goal, **options)

    @classmethod
    def random(
        cls,
        shape,
        obstacle_density: float = 0.2,
        seed: int = 0,
        *,
        start=None,
        goal=None,
        max_tries: int = 100,
        **options,
    ) -> GridWorld:
        """A random map with i.i.d. obstacles and a guaranteed start-to-goal path.

        Args:
          shape: (rows, cols) or (layers, rows, cols).
          obstacle_density: probability that a cell is an obstacle, in [0, 1).
          seed: NumPy seed (maps are built on the host).
          start, goal: cells (default: the first and the last cell of the grid);
            they are always kept free.
          max_tries: maps drawn before giving up with a ValueError.
          **options: `from_array`'s keywords (slip, rewards, connectivity, ...);
            the path exists under the chosen moves.
        """
        shape, density = _tools.random_args(shape, obstacle_density, seed)
        max_tries = _checks.positive_int(max_tries, "max_tries")
        last = tuple(n - 1 for n in shape)
        start = (
            (0,) * len(shape) if start is None else _tools.cell(start, "start", shape)
        )
        goal = last if goal is None else _tools.cell(goal, "goal", shape)
        rng = np.random.default_rng(seed)
        for _ in range(max_tries):
            free = rng.random(shape) >= density
            free[start] = True
            free[goal] = True
            env = cls.from_array(free, start, goal, **options)
            if env.connected():
                return env
        raise ValueError(
            f"GridWorld.random: no map out of max_tries={max_tries} with "
            f"obstacle_density={density} connects start {start} and goal {goal}; "
            "lower obstacle_density or raise max_tries"
        )

    @classmethod
    def dyna_maze(cls, scale: int = 1, slip=0.0, **options) -> GridWorld:
        """Sutton & Barto's Dyna maze (Example 8.1, Fig. 8.2), optionally scaled.

        6 x 9 cells, start at (row 2, col 0), goal at (0, 8), walls in column 2
        rows 1-3, column 5 row 4 and column 7 rows 0-2; 4 actions N, E, S, W (no
        stay); reward 0 on every transition and +1 on entering the goal, which is
        terminal. With `to_mdp(gamma=0.95)` this is the book's task; the shortest
        path takes 14 steps, so V*(start) = 0.95^13.

        `scale=k` is the higher-resolution maze of Example 8.4: every cell becomes
        a k x k block (as `extend_maze` in ShangtongZhang's reproduction of the
        book's figures). The start and the goal are the top-left cells of their
        blocks, so the shortest path takes 14 k steps. (`extend_maze` makes the
        whole goal block terminal, which shortens its path to 13 k + 1 steps.)

        Args:
          scale: block side k >= 1.
          slip: as in `from_array`.
          **options: `from_array` keywords replacing the defaults above
            (connectivity=4, stay=False, goal_reward=1.0, step_reward=0.0).
        """
        k = _checks.positive_int(scale, "scale")
        free, start, goal = _tools.parse_ascii(_tools.DYNA_MAZE)
        free = free.repeat(k, 0).repeat(k, 1)
        opts = dict(connectivity=4, stay=False, goal_reward=1.0, step_reward=0.0)
        opts.update(options)
        return cls.from_array(
            free,
            tuple(int(c) * k for c in start),
            tuple(int(c) * k for c in goal),
            slip=slip,
            **opts,
        )

    @classmethod
    def from_movingai(cls, map_path, scen_path=None, scenario: int = 0, **options):
        """A Moving AI benchmark map (octile, no corner cutting, sqrt(2) diagonals):
        see `mfpt_jax.envs.movingai.load`, which takes the same arguments."""
        from mfpt_jax.envs import movingai

        return movingai.load(map_path, scen_path, scenario, **options)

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

    def _table(self):
        conn = self.connectivity or _tools.CONNECTIVITY[self.ndim][-1]
        return _tools.TABLES[(self.ndim, conn, bool(self.stay))]

    @property
    def action_names(self) -> tuple[str, ...]:
        return self._table()[0]

    @property
    def moves(self) -> np.ndarray:
        """[A, ndim] cell offset of each action."""
        return self._table()[1]

    @property
    def step_rewards(self) -> np.ndarray:
        """float64 [A]: the step reward of each action."""
        return np.broadcast_to(
            np.asarray(self.step_reward, np.float64), (self.num_actions,)
        )

    def reward_of(self, action: int, next_state: int) -> float:
        """The reward of executing `action` and landing in `next_state`."""
        step = float(self.step_rewards[action])
        if next_state != self.goal:
            return step
        return self.goal_reward + step if self.pay_step_into_goal else self.goal_reward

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
        return _tools.successors(self.free, self.moves, self.corner_cutting)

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
        steps = self.step_rewards
        bound = [self.goal_reward, *steps]
        if self.pay_step_into_goal:
            bound += list(self.goal_reward + steps)
        _checks.reward_bound(bound, dtype, "goal_reward/step_reward")
        _tools.check_precision(self, gamma, dtype)
        succ = self.successors()
        S, A = succ.shape
        if self.slip == 0.0:
            next_state = succ[:, :, None]
            prob = np.ones((S, A, 1), dtype)
            step = steps[None, :, None]  # the chosen action is executed
        else:
            next_state = np.broadcast_to(succ[:, None, :], (S, A, A))
            prob = np.full((S, A, A), self.slip / A, dtype)
            prob[:, np.arange(A), np.arange(A)] += 1.0 - self.slip
            step = steps[None, None, :]  # slot k: action k is executed
        if np.ndim(self.step_reward) == 0:
            step = self.step_reward
        into = self.goal_reward + step if self.pay_step_into_goal else self.goal_reward
        reward = np.where(next_state == self.goal, into, step)
        terminal = np.zeros(S, bool)
        terminal[self.goal] = True
        return TabularMDP(
            next_state=jnp.asarray(next_state, jnp.int32),
            prob=jnp.asarray(prob, dtype),
            reward=jnp.asarray(reward, dtype),
            terminal=jnp.asarray(terminal),
            gamma=jnp.asarray(gamma, dtype),
        )

    def to_ascii(self) -> str:
        """The map as text (layers bottom first, separated by blank lines); the
        move set and rewards are not part of it."""
        chars = np.where(self.free, ".", "#").astype("<U1")
        chars[tuple(self.cells[self.start])] = "S"
        chars[tuple(self.cells[self.goal])] = "G"
        if self.ndim == 2:
            return "\n".join("".join(r) for r in chars)
        return "\n\n".join("\n".join("".join(r) for r in layer) for layer in chars)
