"""A gymnax-style functional environment over a `TabularMDP` (e.g. a grid).

    env = TabularEnv.from_grid(world, max_steps=200)
    obs, env_state = env.reset(key)
    obs, env_state, reward, done, info = env.step(key, env_state, action)

The environment is a pytree (its model's arrays are leaves), so it can be an
argument of a jitted or vmapped function instead of a constant baked into it;
`reset` and `step` are pure functions of their arguments with the key first.
Observations are state indices (int32 []). As in gymnax, `step` resets
automatically when an episode ends: `obs` is then the next episode's first
state, while `info["next_obs"]` is the state the transition reached (what a
learner's update needs), `info["terminated"]` says the episode ended in a
terminal state (no bootstrap) and `info["truncated"]` that it hit `max_steps`.

The dynamics are the model's: s' is drawn with `prob[s, a]` over the successor
slots, the reward is `reward[s, a, k]`, and entering a terminal state ends the
episode. This module imports no Gymnasium.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mfpt_jax import _checks
from mfpt_jax.mdp import TabularMDP


class EnvState(NamedTuple):
    """One episode's state."""

    state: jax.Array  # int32 [] current state index
    time: jax.Array  # int32 [] steps taken in this episode


class TabularEnv(NamedTuple):
    """A functional environment sampling a `TabularMDP` (a pytree)."""

    mdp: TabularMDP  # the dynamics
    start: jax.Array  # int32 [] start state, or -1: a uniformly random
    #                   non-terminal state
    max_steps: jax.Array  # int32 [] steps after which an episode is truncated

    @classmethod
    def from_mdp(cls, mdp: TabularMDP, *, start=None, max_steps: int = 1000):
        """The environment of `mdp` (start None: random non-terminal states)."""
        _checks.mdp(mdp)
        S = mdp.num_states
        if start is None:
            start = -1
        elif isinstance(start, bool) or not isinstance(start, int):
            raise TypeError(f"start must be a state index (int) or None, got {start!r}")
        elif not 0 <= start < S:
            raise ValueError(f"start must be a state index in [0, {S}), got {start}")
        max_steps = _checks.positive_int(max_steps, "max_steps")
        return cls(
            mdp, jnp.asarray(start, jnp.int32), jnp.asarray(max_steps, jnp.int32)
        )

    @classmethod
    def from_grid(
        cls, world, *, max_steps: int = 1000, random_start: bool = False, gamma=0.99
    ):
        """A `GridWorld` as a functional environment (from `world.start`, or
        random non-goal states). `gamma` only labels the model: the environment
        does not discount."""
        mdp = world.to_mdp(gamma=gamma)
        start = None if random_start else int(world.start)
        return cls.from_mdp(mdp, start=start, max_steps=max_steps)

    @property
    def num_states(self) -> int:
        return self.mdp.num_states

    @property
    def num_actions(self) -> int:
        return self.mdp.num_actions

    def reset(self, key):
        """(obs int32 [], EnvState) of a new episode (the key is consumed)."""
        live = ~self.mdp.terminal
        drawn = jax.random.categorical(key, jnp.where(live, 0.0, -jnp.inf))
        s = jnp.where(self.start >= 0, self.start, drawn).astype(jnp.int32)
        return s, EnvState(s, jnp.zeros((), jnp.int32))

    def step(self, key, env_state: EnvState, action):
        """One step: (obs, env_state, reward, done, info); resets when done.

        Returns:
          obs int32 [] (the next episode's start when done), env_state, reward
          float [], done bool [], info {"next_obs": int32 [], "terminated": bool
          [], "truncated": bool []}.
        """
        k_move, k_reset = jax.random.split(key)
        m = self.mdp
        s, a = env_state.state, jnp.asarray(action, jnp.int32)
        p = m.prob[s, a]  # [K]
        K = p.shape[0]
        last = (K - 1) - jnp.argmax((p > 0)[::-1])  # the last positive slot
        cdf = jnp.where(jnp.arange(K) >= last, jnp.inf, jnp.cumsum(p))
        u = jax.random.uniform(k_move, (), p.dtype)
        k = jnp.sum(u >= cdf)
        s2 = m.next_state[s, a, k]
        reward = m.reward[s, a, k]
        t = env_state.time + 1
        terminated = m.terminal[s2]
        truncated = (t >= self.max_steps) & ~terminated
        done = terminated | truncated
        obs0, reset_state = self.reset(k_reset)
        obs = jnp.where(done, obs0, s2)
        new = EnvState(jnp.where(done, reset_state.state, s2), jnp.where(done, 0, t))
        info = {"next_obs": s2, "terminated": terminated, "truncated": truncated}
        return obs, new, reward, done, info


__all__ = ["EnvState", "TabularEnv"]
