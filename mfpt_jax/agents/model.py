"""The learned model: count statistics over successor slots.

Each state-action pair has K successor slots, `next_state [S, A, K]`. Either
they are given by a *support* (the successor lists of a known `TabularMDP`, e.g.
a grid's neighbour structure; never its probabilities or rewards), or the agent
fills them itself in the order successors are observed (-1 marks an empty slot;
`find_slot`). It counts the outcomes it sees, `counts[s, a, k]`, and sums their
rewards; the learned model is their normalisation (paper Sec. IV-A, "count
statistics"):

    prob_hat[s, a, k]   = counts[s, a, k] / sum_k counts[s, a, k]
    reward_hat[s, a, k] = reward_sum[s, a, k] / counts[s, a, k]

Slots that name the same successor are merged into the first of them (the agent
sees s', not which slot produced it). A pair (s, a) never tried has no model:
`learned_mdp` makes it a self-loop, so in an MFPT chain such a state stays in place
and starts unreachable (mu = inf, paper Fig. 1c), and planners never back it up.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mfpt_jax.mdp import TabularMDP


class LearnedModel(NamedTuple):
    """Count statistics of one agent."""

    counts: jax.Array  # int32 [S, A, K] observed outcomes per successor slot
    reward_sum: jax.Array  # float [S, A, K] sum of their rewards


def canonical_slots(next_state: jax.Array) -> jax.Array:
    """int32 [S, A, K]: the first slot k' with the same successor as slot k."""
    K = next_state.shape[-1]
    canon = jnp.broadcast_to(jnp.arange(K, dtype=jnp.int32), next_state.shape)
    for k in range(K - 1, -1, -1):  # K is small and static; the first match wins
        canon = jnp.where(next_state == next_state[..., k : k + 1], k, canon)
    return canon


def find_slot(successors_sa, s2, *, learned: bool):
    """The count slot of an observed successor s2 of one pair.

    A support's slots are fixed: s2 goes to the first slot naming it (its
    canonical slot). Learned slots fill in the order successors are observed: s2
    goes to its slot if it has one, else to the first empty one (-1).

    Args:
      successors_sa: int32 [K] successor of each slot of the pair (-1: empty).
      s2: int32 [] the observed successor.
      learned: append unseen successors (else they find no slot).

    Returns:
      (slot int32 [], ok bool []: s2 has (or got) a slot, successors_sa after
      the append).
    """
    match = successors_sa == s2
    found = jnp.any(match)
    if not learned:
        return jnp.argmax(match).astype(jnp.int32), found, successors_sa
    empty = successors_sa < 0
    slot = jnp.where(found, jnp.argmax(match), jnp.argmax(empty)).astype(jnp.int32)
    ok = found | jnp.any(empty)
    filled = successors_sa.at[slot].set(jnp.where(ok, s2, successors_sa[slot]))
    return slot, ok, filled


def init_model(mdp: TabularMDP) -> LearnedModel:
    """An empty model over the successor slots of `mdp`."""
    shape = mdp.next_state.shape
    return LearnedModel(jnp.zeros(shape, jnp.int32), jnp.zeros(shape, mdp.dtype))


def observe(model: LearnedModel, s, a, k, r) -> LearnedModel:
    """Counts one transition (s, a) -> slot k (already canonical) with reward r."""
    return LearnedModel(
        model.counts.at[s, a, k].add(1),
        model.reward_sum.at[s, a, k].add(r.astype(model.reward_sum.dtype)),
    )


def tried(model: LearnedModel) -> jax.Array:
    """bool [S, A]: pairs with at least one observed transition."""
    return model.counts.sum(-1) > 0


def estimate(model: LearnedModel, dtype=None):
    """(prob_hat [S, A, K], reward_hat [S, A, K], tried [S, A]).

    Untried pairs get prob 0 everywhere; use `learned_mdp` for a proper MDP.
    """
    dtype = model.reward_sum.dtype if dtype is None else dtype
    n = model.counts.astype(dtype)
    total = n.sum(-1, keepdims=True)
    prob = n / jnp.maximum(total, 1)
    reward = model.reward_sum.astype(dtype) / jnp.maximum(n, 1)
    return prob, reward, total[..., 0] > 0


def learned_mdp(model: LearnedModel, support: TabularMDP) -> TabularMDP:
    """The learned model as a `TabularMDP` (reads only `support.next_state`,
    `support.terminal` and `support.gamma`, never its prob or reward).

    Untried pairs become a self-loop with reward 0 (slot 0, prob 1).
    """
    prob, reward, was_tried = estimate(model, support.dtype)
    S, _, K = prob.shape
    own = jnp.broadcast_to(jnp.arange(S, dtype=jnp.int32)[:, None, None], prob.shape)
    loop = jnp.zeros((K,), prob.dtype).at[0].set(1)
    keep = was_tried[..., None]
    return TabularMDP(
        next_state=jnp.where(keep, support.next_state, own),
        prob=jnp.where(keep, prob, loop),
        reward=jnp.where(keep, reward, 0),
        terminal=support.terminal,
        gamma=support.gamma,
    )


__all__ = [
    "LearnedModel",
    "canonical_slots",
    "estimate",
    "find_slot",
    "init_model",
    "learned_mdp",
    "observe",
    "tried",
]
