"""The cheap plan of MFPT-Q / MFPT-DYNA (`AgentConfig(plan_order="levels")`):
hop levels instead of mean first passage times, and a sweep that carries only V.

Order. The learned model's greedy policy (ties at random, as for the MFPT order)
gives every state a *main successor*: the successor of its greedy action with the
most counts, other than itself (none where the greedy action is untried). States
are ranked by their number of hops to the target along main successors, found by
the breadth-first search of `solvers.levels` (backward from the target, over the
queue of found states, never over all S states per level): O(S A K) per plan,
against an MFPT solve (dense O(S^3), or block Gauss-Seidel to a sweep cap) for
`plan_order="mfpt"`. In a deterministic chain the level is exactly the MFPT, so
the two orders agree up to ties. They differ where the model is stochastic:

  * a level counts hops along the most frequent outcome, the MFPT averages all
    outcomes (so two states of one level can have different MFPTs);
  * a state whose main-successor path reaches the target but whose chain can
    also fall into a trap has a finite level (its MFPT is inf: last);
  * states whose main-successor path does not reach the target (an early greedy
    policy walking into a wall, or an untried greedy action) follow, by hop
    distance along any tried pair from the states already ranked (MFPT: inf, by
    index);
  * states with no tried path to the target come last, by index (as inf MFPTs).

Ties within a level are broken by the search's queue order (deterministic).

Sweeps. `ordered_sweeps` computes the same Gauss-Seidel sweeps as
`mfpt_planner.gs_sweeps` with the per-state rows gathered into sweep order
before the scan and only V [S] carried through it: the scan of `gs_sweeps`
carries the whole Q [S, A] and was measured to cost ~4-160 us per state at
10^3-3 * 10^4 states (it grows with S), this one ~0.2-0.9 us.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import lax

from mfpt_jax.agents.model import LearnedModel
from mfpt_jax.mdp import TabularMDP
from mfpt_jax.solvers import levels, sweeps
from mfpt_jax.solvers.backup import Backup

# Predecessor-table depth of an agent whose slots are learned (no support to
# bound it with): edges beyond it are left out of the search, which places the
# states they would have found later (the order is then worse, never invalid).
LEARNED_DEPTH = 4


def support_depth(next_state, terminal) -> int:
    """Static depth of the levels order's predecessor table for a concrete
    support: the most non-terminal states whose same slot (a, k) leads to one
    other state (>= 1). A learned model's edges are a subset of its support's,
    so the table then holds every edge."""
    ns = np.asarray(next_state)
    S, A, K = ns.shape
    flat = ns.reshape(S, A * K).astype(np.int64)
    ok = (flat != np.arange(S)[:, None]) & ~np.asarray(terminal, bool)[:, None]
    m = np.broadcast_to(np.arange(A * K), flat.shape)
    count = np.bincount((m * S + flat)[ok], minlength=1)
    return max(1, int(count.max(initial=0)))


def _model_graph(model: LearnedModel, support: TabularMDP) -> Backup:
    """The learned model's graph in the layout `solvers.levels` reads: slots
    [A, K, S] of the support, weighted by their counts (a slot is an edge where
    its count is positive; untried pairs have none). Rewards are not read."""
    succ = jnp.transpose(support.next_state, (1, 2, 0)).astype(jnp.int32)
    prob = jnp.transpose(model.counts, (1, 2, 0)).astype(jnp.float32)
    return Backup(
        succ, prob, jnp.zeros(0), ~support.terminal, support.gamma, jnp.zeros(0)
    )


def level_order(model: LearnedModel, support: TabularMDP, target, policy, *, depth):
    """States by hop level of the learned model's greedy graph: int32 [S].

    Equals::

        main[s] = argmax_k counts[s, policy[s], k] over slots with a positive
                  count and a successor != s (none if there is no such slot)
        level 0 = target states (by index)
        phase 1: level l + 1 = {s unranked, non-terminal: main[s] has level l}
        phase 2: level l + 1 = {s unranked, non-terminal: some tried (s, a)
                                has a counted successor of level l}
        order = ranked states by level (queue order within one), then the
                unranked ones by index

    Args:
      model: the counts; support: `next_state` names each slot's successor
        (`terminal` is read, probabilities and rewards are not).
      target: bool [S]; policy: int32 [S] the greedy action of each state.
      depth: static predecessor-table depth (`support_depth`).
    """
    bk = _model_graph(model, support)
    A, K, S = bk.succ.shape
    main = levels.main_successor(bk, policy)
    g = levels.graph(bk, target, depth)
    s = levels.search(
        g.table,
        main,
        g.seeds,
        g.n_seeds,
        window=sweeps.search_window(S),
        colours=1,
        num_slots=A * K,
    )
    rest, n_rest = levels.compact(s.level[:S] == levels.BIG)
    n_found = S - n_rest
    i = jnp.arange(S, dtype=jnp.int32)
    tail = rest[jnp.clip(i - n_found, 0, S - 1)]
    return jnp.where(i < n_found, s.queue[:S], tail).astype(jnp.int32)


def ordered_sweeps(q, prob, reward, upd, support: TabularMDP, order, num_sweeps):
    """`mfpt_planner.gs_sweeps` (same "Equals::" loop, same arithmetic) for an
    `order` that is a permutation of the states, carrying only V through the scan.

    Args:
      q: float [S, A]; prob, reward: float [S, A, K] the learned model;
      upd: bool [S, A] tried non-terminal pairs; order: int32 [S].

    Returns:
      (q [S, A], delta: the sup-norm change of V in the last sweep).
    """
    terminal, ns, gamma = support.terminal, support.next_state, support.gamma
    S, A, K = ns.shape
    own = jnp.arange(S, dtype=ns.dtype)[:, None]
    # per step: the successors' slots and s itself (one gather reads both)
    idx = jnp.concatenate([ns.reshape(S, A * K), own], 1)[order]
    xs = (idx, prob[order], reward[order], upd[order], terminal[order])
    v = jnp.where(terminal, 0.0, q.max(-1))

    def one(c, x):
        v, d = c
        i, p, r, u, t, q_old, s = x
        vals = jnp.take(v, i, mode="clip")
        qs = jnp.sum(p * (r + gamma * vals[:-1].reshape(A, K)), -1)
        new = jnp.where(u, qs, q_old)
        vs = jnp.where(t, 0.0, new.max())
        d = jnp.maximum(d, jnp.abs(vs - vals[-1]))
        return (lax.dynamic_update_index_in_dim(v, vs, s, 0), d), new

    def sweep(c, _):
        q, v, _ = c
        zero = jnp.zeros((), q.dtype)
        (v, d), rows = lax.scan(one, (v, zero), xs + (q[order], order))
        return (q.at[order].set(rows), v, d), None

    init = (q, v, jnp.zeros((), q.dtype))
    (q, _, d), _ = lax.scan(sweep, init, None, length=num_sweeps)
    return q, d


__all__ = ["LEARNED_DEPTH", "level_order", "ordered_sweeps", "support_depth"]
