"""Prioritized sweeping (Moore & Atkeson 1993): a planner component.

A priority queue of pairs by |TD error| through the learned model; after each
real transition, `planning_steps` pops of the highest-priority pair, each a full
backup through the model followed by pushes of the predecessors of the backed-up
state. The queue lives in the packed table's priority column (`Layout.p`) and in
the component's state: per-state max priority and V = max_a Q. The reverse index
of predecessors is built on the host from a known successor structure (the
`support`), so this planner needs one.

Interface: `init(q, terminal, pred)`, `priority(...)` (the real pair's push, inside
its row write), `on_step(...)` (push, then the pops), and the pieces below.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from mfpt_jax.agents.dyna import UNROLL_MAX
from mfpt_jax.agents.table import Layout, counts_of, rsums_of


class Predecessors(NamedTuple):
    """Fixed-size reverse index of the support: pairs that can lead to each s."""

    pair: jax.Array  # int32 [S, P] flat pair index s_bar * A + a_bar
    slot: jax.Array  # int32 [S, P] the (canonical) slot of that pair leading to s
    valid: jax.Array  # bool [S, P]


def _canon_np(ns):
    K = ns.shape[-1]
    canon = np.broadcast_to(np.arange(K), ns.shape).copy()
    for k in range(K - 1, -1, -1):
        canon = np.where(ns == ns[..., k : k + 1], k, canon)
    return canon


def predecessors(next_state, terminal) -> Predecessors:
    """Builds the reverse index on the host from concrete support arrays (the true
    successor lists; no probabilities). Duplicate slots are merged."""
    ns = np.asarray(next_state)
    term = np.asarray(terminal)
    S, A, K = ns.shape
    canon = _canon_np(ns)
    sb, ab, kb = np.nonzero((canon == np.arange(K)) & ~term[:, None, None])
    dest = ns[sb, ab, kb]
    order = np.argsort(dest, kind="stable")
    sb, ab, kb, dest = sb[order], ab[order], kb[order], dest[order]
    count = np.bincount(dest, minlength=S)
    P = max(int(count.max()) if count.size else 1, 1)
    first = np.concatenate([[0], np.cumsum(count)[:-1]])
    rank = np.arange(dest.size) - first[dest]
    pair = np.zeros((S, P), np.int32)
    slot = np.zeros((S, P), np.int32)
    valid = np.zeros((S, P), bool)
    pair[dest, rank] = sb * A + ab
    slot[dest, rank] = kb
    valid[dest, rank] = True
    return Predecessors(jnp.asarray(pair), jnp.asarray(slot), jnp.asarray(valid))


def init_sv(q, terminal):
    """float [S, 2]: per-state max priority (0) and V = max_a Q (0 if terminal)."""
    v = jnp.where(terminal, 0.0, q.max(-1))
    return jnp.stack([jnp.zeros_like(v), v], -1)


def backup_from(cnt, rs, gamma, v_next):
    """sum_k p_hat (r_hat + gamma V[s'_k]) of a pair from its counts [..., K],
    reward sums [..., K] and successor values [..., K]."""
    total = jnp.maximum(cnt.sum(-1, keepdims=True), 1)
    r = rs / jnp.maximum(cnt, 1)
    return jnp.sum(cnt / total * (r + gamma * v_next), -1)


def ps_sweep(
    tab, sv, lay: Layout, pred: Predecessors, next_state, gamma, theta, steps: int
):
    """`steps` pops of the highest-priority pair, each a full backup through the
    learned model followed by pushes of the predecessors of the backed-up state
    (Moore & Atkeson 1993; Sutton & Barto, Section 8.4, the planning loop of the
    box "Prioritized sweeping for a deterministic environment", with the expected
    update of the learned model for stochastic worlds).

    Equals::

        for _ in range(steps):
            (s, a) = argmax prio (ties: lowest s, then lowest a)
            if prio[s, a] <= theta: skip
            prio[s, a] = 0; Q[s, a] = backup(s, a); V[s] = max_a Q[s, a]
            for (sb, ab) observed to lead to s:
                prio[sb, ab] = max(prio[sb, ab], |backup(sb, ab) - Q[sb, ab]|
                                   if above theta)

    A pair already queued keeps the higher of its priorities, as in the book's
    queue. The queue is the priority column of `tab` and its per-state maximum
    `sv[:, 0]`; a pop finds the top state through block maxima of `sv[:, 0]`
    (blocks of ~sqrt(S) states, built once per call and kept exact), so it reads
    O(sqrt(S)) priorities instead of all S (measured ~2x more sweeps per second
    at 2,859 states), with the same choice as a plain argmax.

    Returns:
      (tab, sv, number of backups).
    """
    S, A = tab.shape[:2]
    p_col = lay.p
    B = max(1, int(np.ceil(np.sqrt(S))))  # block size (static)
    nb = -(-S // B)
    prio = jnp.pad(sv[:, 0], (0, nb * B - S))  # [nb * B] per-state max priority
    top = prio.reshape(nb, B).max(-1)  # [nb] block maxima

    def one(carry):
        tab, sv, prio, top, n = carry
        b = jnp.argmax(top)
        s = b * B + jnp.argmax(lax.dynamic_slice(prio, (b * B,), (B,)))
        go = top[b] > theta
        row_s = lax.dynamic_index_in_dim(tab, s, 0, keepdims=False)  # [A, C]
        a = jnp.argmax(row_s[:, p_col])
        nxt = next_state[s, a]
        new = backup_from(
            counts_of(row_s[a], lay), rsums_of(row_s[a], lay), gamma, sv[nxt, 1]
        )
        row = row_s[a]
        row = row.at[0].set(jnp.where(go, new, row[0]))
        row = row.at[p_col].set(jnp.where(go, 0.0, row[p_col]))
        rows = row_s.at[a].set(row)
        tab = lax.dynamic_update_slice(tab, rows[None], (s, 0, 0))
        ps = jnp.where(go, rows[:, p_col].max(), prio[s])
        sv = sv.at[s].set(jnp.where(go, jnp.stack([ps, rows[:, 0].max()]), sv[s]))
        prio = prio.at[s].set(ps)
        top = top.at[b].set(lax.dynamic_slice(prio, (b * B,), (B,)).max())
        # Predecessors of s that were observed to lead to it.
        pp, pk, pv = pred.pair[s], pred.slot[s], pred.valid[s]
        sb, ab = pp // A, pp % A
        prow = tab[sb, ab]  # [P, C]
        cnt, rs = counts_of(prow, lay), rsums_of(prow, lay)
        seen = pv & (jnp.take_along_axis(cnt, pk[:, None], 1)[:, 0] > 0) & go
        pn = next_state[sb, ab]  # [P, K]
        back = backup_from(cnt, rs, gamma, sv[pn, 1])
        p = jnp.where(seen, jnp.abs(back - prow[:, 0]), 0.0)
        p = jnp.where(p > theta, p, 0.0)
        tab = tab.at[sb, ab, p_col].max(p)
        sv = sv.at[sb, 0].max(p)
        prio = prio.at[sb].max(p)
        top = top.at[sb // B].max(p)  # pushes only raise priorities
        return tab, sv, prio, top, n + go.astype(jnp.int32)

    carry = (tab, sv, prio, top, jnp.zeros((), jnp.int32))
    if steps <= UNROLL_MAX:
        for _ in range(steps):
            carry = one(carry)
    else:
        carry = lax.fori_loop(0, steps, lambda _, c: one(c), carry)
    tab, sv, _, _, n = carry
    return tab, sv, n


class SweepState(NamedTuple):
    """The queue's per-state summary and the support's reverse index."""

    sv: jax.Array  # float [S, 2] per-state max priority and V = max_a Q
    pred: Predecessors  # reverse index (constant)


def init(q, terminal, pred: Predecessors) -> SweepState:
    return SweepState(init_sv(q, terminal), pred)


def priority(blk, row, a, s, nxt, sv, lay: Layout, gamma, theta):
    """The real pair's priority: its error through the updated model against the
    value Q[s, a] had *before* this step's update (Moore & Atkeson; Sutton & Barto's
    box computes P = |R + gamma max_a Q(S', a) - Q(S, A)| before any update of
    Q(S, A)). Measured after the direct update instead, it is 0 whenever
    alpha = 1 on a deterministic world, and the queue would never start.

    Equals::

        p = |backup(s, a) with the old V - Q_old[s, a]|, or 0 when p <= theta
        prio[s, a] = max(prio[s, a], p)

    Args:
      blk: float [A, C] rows of s before the step; row: float [C] the new row of
        (s, a); nxt: int32 [K] successor of each slot of (s, a); sv: [S, 2] the
        queue's per-state summary before the step.

    Returns:
      (row with its priority raised, (V(s) after the step, p) to push in
      `on_step`).
    """
    back = backup_from(counts_of(row, lay), rsums_of(row, lay), gamma, sv[nxt, 1])
    p = jnp.abs(back - blk[a, 0])
    p = jnp.where(p > theta, p, 0.0)
    v_s = blk[:, 0].at[a].set(row[0]).max()
    return row.at[lay.p].max(p), (v_s, p)


def on_step(
    tab, state: SweepState, s, push, lay: Layout, next_state, gamma, theta, steps: int
):
    """Pushes the real pair's priority into the queue, then `ps_sweep`.

    Returns:
      (tab, state, number of backups).
    """
    v_s, p = push
    sv = state.sv
    sv = sv.at[s].set(jnp.stack([jnp.maximum(sv[s, 0], p), v_s]))
    tab, sv, n = ps_sweep(tab, sv, lay, state.pred, next_state, gamma, theta, steps)
    return tab, state._replace(sv=sv), n


__all__ = [
    "Predecessors",
    "SweepState",
    "backup_from",
    "init",
    "init_sv",
    "on_step",
    "predecessors",
    "priority",
    "ps_sweep",
]
