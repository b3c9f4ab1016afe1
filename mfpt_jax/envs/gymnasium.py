"""Adapters to and from Gymnasium (the optional `gym` extra).

Gymnasium in: `from_transition_table` / `from_gymnasium` read the toy-text transition
table `P[s][a] = [(prob, next_state, reward, terminated), ...]` that FrozenLake,
CliffWalking and Taxi expose on `env.unwrapped`, and build a `TabularMDP`.

Terminal states. Gymnasium flags *transitions* (`terminated`: the episode ends on
entering `next_state`, nothing is bootstrapped from it); a `TabularMDP` flags
*states*. The rule used here:

  * a state is terminal iff at least one positive-probability entry of the table
    leads into it with `terminated=True`, and no positive-probability entry leads
    into it with `terminated=False`. Zero-probability entries are ignored.
    FrozenLake: holes and the goal (every step into them is flagged, and their own
    rows are flagged self-loops). CliffWalking: the goal, state 47 (its own rows are
    ordinary moves; as for every terminal state they are kept but never backed up).
    A cliff cell is never entered: stepping on it teleports to the start, unflagged.
  * a state entered both with and without the flag ("mixed": Taxi's states with the
    passenger at the destination, entered by the final drop-off and by moves among
    them) cannot be terminal without changing the values of the unflagged moves.
    The flagged entries into such states are redirected to one extra absorbing
    terminal state appended at index S (reward kept, value 0), so the model has
    S + 1 states and states 0..S-1 keep the environment's numbering. Without mixed
    states the model has exactly S states.

With this rule Q(s, a) = sum p (r + gamma (1 - terminated) V(s')) of the table equals
`q_values` of the built model exactly. Duplicate successors of one (s, a) (FrozenLake's
corner cells) are merged: probabilities add, the reward is their probability-weighted
mean (which leaves every expected value unchanged).

Gymnasium out: `GridWorldEnv` wraps a `GridWorld` as a `gymnasium.Env` with discrete
observations (the state index) and actions, slip drawn from `np_random`, and
`render_mode` "rgb_array" (an H x W x 3 uint8 image; 3D maps as a row of layers,
bottom first) or "ansi" (the map as text).

This module imports gymnasium; `mfpt_jax` itself never does at import time.
"""

from __future__ import annotations

import numbers

import jax.numpy as jnp
import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover - depends on the installed extras
    raise ImportError(
        "mfpt_jax.envs.gymnasium needs gymnasium: pip install 'mfpt-jax[gym]'"
    ) from e

from mfpt_jax import _checks, _toytext, precision
from mfpt_jax.envs.grid import GridWorld
from mfpt_jax.envs.registration import ENV_ID, register_envs
from mfpt_jax.mdp import TabularMDP

__all__ = ["ENV_ID", "GridWorldEnv", "from_gymnasium", "from_transition_table"]


# -- Gymnasium in ------------------------------------------------------------------


def from_transition_table(
    P, gamma=0.99, *, dtype=None, num_states=None, num_actions=None
) -> TabularMDP:
    """A `TabularMDP` from a toy-text table `P[s][a] = [(p, s', r, done), ...]`.

    Terminal states follow the rule of the module docstring (flagged entries into a
    "mixed" state go to an extra absorbing state at index S).

    Args:
      P: dict (or list) over states 0..S-1 of dicts (or lists) over actions 0..A-1
        of lists of (probability, next_state, reward, terminated) tuples.
      gamma: discount in (0, 1].
      dtype: float dtype of the model (default: jax's default float).
      num_states, num_actions: expected S and A (e.g. from the env's spaces).

    Returns:
      The model, with S or S + 1 states.

    Raises:
      TypeError: P or an entry has the wrong type.
      ValueError: inconsistent sizes, out-of-range states, negative or
        non-normalised probabilities, NaN/inf rewards.
    """
    arrays = _toytext.successor_arrays(P, num_states, num_actions)
    dtype = _checks.float_dtype(dtype, jnp.zeros(()))
    mdp = TabularMDP.from_successors(*arrays, gamma, dtype)
    precision.check_mdp(mdp, stacklevel=3)
    return mdp


def from_gymnasium(env, gamma=0.99, *, dtype=None) -> TabularMDP:
    """Builds a `TabularMDP` from a Gymnasium env exposing a toy-text table `P`.

    Wrappers are looked through (`env.unwrapped`). See the module docstring for
    how terminal states are found.

    Args:
      env: e.g. `gymnasium.make("FrozenLake-v1")`, "CliffWalking-v1", "Taxi-v3".
      gamma: discount in (0, 1].
      dtype: float dtype (default: jax's default float).

    Raises:
      TypeError: the env has no transition table `P`.
      ValueError: the table is inconsistent with the env's spaces or invalid.
    """
    P, sizes = _toytext.env_table(env)
    return from_transition_table(P, gamma, dtype=dtype, **sizes)


# -- Gymnasium out -----------------------------------------------------------------

_COLORS = {
    "free": (235, 235, 235),
    "obstacle": (40, 40, 40),
    "start": (70, 170, 80),
    "goal": (210, 50, 50),
    "agent": (40, 90, 220),
    "gap": (255, 255, 255),
}


class GridWorldEnv(gymnasium.Env):
    """A `GridWorld` as a Gymnasium environment.

    Observations are state indices (`Discrete(S)`), actions are the world's actions
    (`Discrete(A)`, A = `world.num_actions`: 9 in 2D, 7 in 3D by default). An
    episode starts at `world.start` (or a uniformly random non-goal state with
    `random_start=True`, or `reset(options={"state": s})`) and terminates on
    entering the goal; truncate it with `gymnasium.wrappers.TimeLimit`. As in
    Gymnasium's own environments, `step` after the episode terminated is a
    mistake: the first such call warns (`gymnasium.logger.warn`, a UserWarning
    telling to call `reset()`), and every such call leaves the agent on the goal
    (absorbing, like a terminal state of `world.to_mdp()`) with reward 0 and
    `terminated=True`. Each step
    executes the chosen action with probability 1 - slip and a uniformly random
    action otherwise, drawn from `self.np_random`: the dynamics of
    `world.to_mdp()`.

    Args:
      world: the grid world.
      render_mode: None, "rgb_array" or "ansi".
      cell_pixels: side of one cell in the rendered image.
      random_start: start episodes at a random non-goal state.
    """

    metadata = {"render_modes": ["rgb_array", "ansi"], "render_fps": 4}

    def __init__(
        self,
        world: GridWorld,
        render_mode: str | None = None,
        *,
        cell_pixels: int = 16,
        random_start: bool = False,
    ):
        if not isinstance(world, GridWorld):
            raise TypeError(f"world must be a GridWorld, got {type(world).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of "
                f"{self.metadata['render_modes']}, got {render_mode!r}"
            )
        if isinstance(cell_pixels, bool) or not isinstance(
            cell_pixels, numbers.Integral
        ):
            raise TypeError(f"cell_pixels must be an int, got {cell_pixels!r}")
        if not 1 <= cell_pixels <= 256:
            raise ValueError(f"cell_pixels must lie in [1, 256], got {cell_pixels}")
        self.world = world
        self.render_mode = render_mode
        self.cell_pixels = int(cell_pixels)
        self.random_start = bool(random_start)
        self._succ = world.successors()
        self._cells = world.cells
        self.observation_space = spaces.Discrete(world.num_states)
        self.action_space = spaces.Discrete(world.num_actions)
        self._state = world.start
        self._steps_after_end = None  # None while the episode runs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        S = self.world.num_states
        state = None if options is None else options.get("state")
        if state is not None:
            if isinstance(state, bool) or not isinstance(state, numbers.Integral):
                raise TypeError(f"options['state'] must be an int, got {state!r}")
            if not 0 <= state < S:
                raise ValueError(f"options['state'] must lie in [0, {S}), got {state}")
            self._state = int(state)
        elif self.random_start:
            s = int(self.np_random.integers(S - 1))
            self._state = s + (s >= self.world.goal)  # uniform over non-goal states
        else:
            self._state = self.world.start
        self._steps_after_end = 0 if self._state == self.world.goal else None
        return self._state, {}

    def step(self, action):
        if not self.action_space.contains(action):
            raise ValueError(
                f"action must lie in [0, {self.action_space.n}), got {action!r}"
            )
        w = self.world
        if self._steps_after_end is not None:
            if self._steps_after_end == 0:
                gymnasium.logger.warn(
                    "You are calling 'step()' even though this environment has "
                    "already returned terminated = True. You should always call "
                    "'reset()' once you receive 'terminated = True': the agent "
                    "stays on the goal with reward 0."
                )
            self._steps_after_end += 1
            return self._state, 0.0, True, False, {}
        a = int(action)
        if w.slip > 0 and self.np_random.random() < w.slip:
            a = int(self.np_random.integers(self.action_space.n))
        self._state = int(self._succ[self._state, a])
        terminated = self._state == w.goal
        reward = w.reward_of(a, self._state)
        if terminated:
            self._steps_after_end = 0
        return self._state, float(reward), bool(terminated), False, {}

    def render(self):
        if self.render_mode == "rgb_array":
            return self._image()
        if self.render_mode == "ansi":
            chars = np.where(self.world.free, ".", "#").astype("<U1")
            chars[tuple(self._cells[self.world.goal])] = "G"
            chars[tuple(self._cells[self._state])] = "A"
            if chars.ndim == 2:
                return "\n".join("".join(r) for r in chars) + "\n"
            return (
                "\n\n".join("\n".join("".join(r) for r in layer) for layer in chars)
                + "\n"
            )
        return None

    def _image(self):
        w, c = self.world, self.cell_pixels
        free = w.free if w.ndim == 3 else w.free[None]
        L, H, W = free.shape
        rgb = np.empty((L, H, W, 3), np.uint8)
        rgb[...] = _COLORS["obstacle"]
        rgb[free] = _COLORS["free"]
        cells = (
            self._cells
            if w.ndim == 3
            else np.c_[np.zeros(len(self._cells), int), self._cells]
        )
        rgb[tuple(cells[w.start])] = _COLORS["start"]
        rgb[tuple(cells[w.goal])] = _COLORS["goal"]
        big = rgb.repeat(c, 1).repeat(c, 2)  # [L, H*c, W*c, 3]
        l, i, j = cells[self._state]
        m = max(c // 4, 0)
        big[l, i * c + m : (i + 1) * c - m, j * c + m : (j + 1) * c - m] = _COLORS[
            "agent"
        ]
        if L == 1:
            return big[0]
        gap = np.empty((H * c, max(c // 2, 1), 3), np.uint8)
        gap[...] = _COLORS["gap"]
        parts = []
        for layer in big:
            parts += [layer, gap]
        return np.concatenate(parts[:-1], axis=1)


register_envs()  # gymnasium.make(ENV_ID, world=...): see envs/registration.py
