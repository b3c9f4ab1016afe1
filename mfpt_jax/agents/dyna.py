"""Dyna-Q replay (Sutton 1990; paper Alg. 2, l. 9-13): a planner component.

After each real transition, `planning_steps` replayed Q-learning updates of
previously seen pairs, their outcomes drawn from the learned model. The
component's state is the list of observed states, in order of first visit; its
length is the agent's `Counters.seen`.

Interface: `init(S)`, `on_step(...)` (note the real transition's state, then
replay), and the pieces `note_state`, `sample_slot`, `dyna_replay`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from mfpt_jax.agents import _random
from mfpt_jax.agents.policy import nth_true
from mfpt_jax.agents.table import Layout, counts_of, rsums_of, tried_of

# Planning loops of at most this many steps are unrolled into the step's body: a
# short nested loop becomes an XLA:CPU "small call" that copies the whole table in
# and out each time (measured 3x slower for 10 Dyna replays).
UNROLL_MAX = 16


class DynaState(NamedTuple):
    """Dyna's own state (its length, n_seen, is `Counters.seen`)."""

    seen: jax.Array  # int32 [S] observed states in order of first visit


def init(num_states: int) -> DynaState:
    return DynaState(jnp.zeros(num_states, jnp.int32))


def words_per_step(K: int) -> int:
    """uint32 words one replay consumes (2 when the model has one slot)."""
    return 2 if K == 1 else 4


def note_state(seen, n_seen, s, new_state):
    """Appends s to the list of observed states when `new_state`."""
    at = jnp.minimum(n_seen, seen.shape[0] - 1)
    return seen.at[at].set(jnp.where(new_state, s, seen[at]))


def sample_slot(counts_sa, w):
    """Slot of one simulated outcome, with probability counts / sum (float
    counts of integral value)."""
    K = counts_sa.shape[0]
    upto = jnp.arange(K)[None, :] <= jnp.arange(K)[:, None]
    cum = jnp.sum(jnp.where(upto, counts_sa[None, :], 0), -1)
    j = _random.below(w, cum[-1].astype(jnp.int32)).astype(cum.dtype)
    return jnp.minimum(jnp.sum(cum <= j), K - 1).astype(jnp.int32)


def dyna_replay(tab, lay: Layout, seen, n_seen, next_state, terminal, gamma, alpha, w):
    """Replayed Q-learning updates of previously seen pairs through the model.

    Equals::

        for m in range(planning_steps):
            s = random observed state; a = random action tried in s
            s', r ~ learned model(s, a)
            Q[s, a] += alpha * (r + gamma * max_a' Q[s', a'] - Q[s, a])

    Args:
      tab: [S, A, C] packed table.
      seen: int32 [S] observed states, the first `n_seen` valid (n_seen >= 1).
      next_state: int32 [S, A, K] successor of each count slot.
      terminal: bool [S] states whose value is 0.
      w: uint32 [planning_steps, 2 or 4] random words (4 when K > 1).

    Returns:
      tab with updated Q column.
    """
    K = lay.K

    def one(tab, wm):
        s = seen[_random.below(wm[0], n_seen)]
        blk = tab[s]  # [A, C]: one gather, everything else from it
        tried = counts_of(blk, lay).sum(-1) > 0
        a = nth_true(tried, _random.below(wm[1], jnp.sum(tried)))
        row = blk[a]
        cnt = counts_of(row, lay)
        k = sample_slot(cnt, wm[2]) if K > 1 else 0
        s2 = next_state[s, a, k]
        r = rsums_of(row, lay)[k] / jnp.maximum(cnt[k], 1)
        boot = jnp.where(terminal[s2], 0.0, tab[s2, :, 0].max())
        qsa = row[0]
        return tab.at[s, a, 0].set(qsa + alpha * (r + gamma * boot - qsa)), None

    if w.shape[0] <= UNROLL_MAX:
        for m in range(w.shape[0]):
            tab = one(tab, w[m])[0]
        return tab
    return lax.scan(one, tab, w)[0]


def on_step(
    tab,
    lay: Layout,
    state: DynaState,
    n_seen,
    blk,
    row,
    s,
    a,
    next_state,
    terminal,
    gamma,
    alpha,
    w,
):
    """Dyna's part of one real step, after its row `row` of (s, a) is written.

    Equals::

        if s was never observed before: seen.append(s)
        dyna_replay(...)

    Args:
      blk: float [A, C] the rows of s before the step; row: float [C] the new
        row of (s, a).
      w: uint32 [planning_steps, words_per_step(K)].

    Returns:
      (tab, state, n_seen).
    """
    tried_s = tried_of(blk.at[a].set(row), lay)  # [A], after update
    new_pair = counts_of(row, lay).sum() == 1
    new_state = new_pair & (tried_s.sum() == 1)
    seen = note_state(state.seen, n_seen, s, new_state)
    n_seen = n_seen + new_state.astype(jnp.int32)
    tab = dyna_replay(tab, lay, seen, n_seen, next_state, terminal, gamma, alpha, w)
    return tab, DynaState(seen), n_seen


__all__ = [
    "DynaState",
    "UNROLL_MAX",
    "dyna_replay",
    "init",
    "note_state",
    "on_step",
    "sample_slot",
    "words_per_step",
]
