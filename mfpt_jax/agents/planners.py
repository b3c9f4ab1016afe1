"""Planners on the learned model: Dyna replay, MFPT-VI sweeps and prioritized
sweeping, all on one agent's packed table.

Hot-loop layout. An agent keeps ONE float table `tab [S, A, C]`: column 0 is
Q(s, a); model-based agents add the outcome counts of every successor slot
(columns 1..K) and their reward sums (K+1..2K); prioritized sweeping adds the
queue priority (column 2K+1). A real transition then rewrites one row
`tab[s, a, :]`. This is about XLA:CPU, not style: a loop body of at most 8 thunks
(roughly, fusions) runs sequentially, a longer one goes through the asynchronous
executor, which costs ~1 us per iteration (measured: the Q-learning body plus
separate count arrays ran 10-20x slower). Counts are stored in the table's float
dtype (exact up to 2^24 per pair in float32).

Every planner reads the true model's support only (`next_state`, `terminal`,
`gamma`), never its probabilities or rewards, and never backs up an untried pair.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from mfpt_jax.agents import _random
from mfpt_jax.agents.model import LearnedModel, learned_mdp
from mfpt_jax.mdp import TabularMDP
from mfpt_jax.solvers.mfpt import _default_tol, _mfpt, mfpt_order

# Planning loops of at most this many steps are unrolled into the step's body: a
# short nested loop becomes an XLA:CPU "small call" that copies the whole table in
# and out each time (measured 3x slower for 10 Dyna replays).
UNROLL_MAX = 16


class Layout(NamedTuple):
    """Columns of the packed table (static)."""

    K: int  # successor slots
    model: bool  # count statistics present
    prio: bool  # prioritized-sweeping priority present

    @property
    def C(self) -> int:
        return 1 + (2 * self.K if self.model else 0) + (1 if self.prio else 0)

    @property
    def n0(self) -> int:  # first count column
        return 1

    @property
    def r0(self) -> int:  # first reward-sum column
        return 1 + self.K

    @property
    def p(self) -> int:  # priority column
        return 1 + 2 * self.K


def counts_of(tab, lay: Layout):
    """float [..., K] outcome counts from (a slice of) the table."""
    return tab[..., lay.n0 : lay.n0 + lay.K]


def rsums_of(tab, lay: Layout):
    return tab[..., lay.r0 : lay.r0 + lay.K]


def model_of(tab, lay: Layout) -> LearnedModel:
    """The table's count statistics as a `LearnedModel`."""
    return LearnedModel(counts_of(tab, lay).astype(jnp.int32), rsums_of(tab, lay))


def tried_of(tab, lay: Layout):
    """bool [S, A] (or [A] for one state's rows): pairs observed at least once."""
    return counts_of(tab, lay).sum(-1) > 0


# ----------------------------------------------------------------------------------
# Dyna-Q replay (Sutton 1990; paper Alg. 2, l. 9-13)


def note_state(seen, n_seen, s, new_state):
    """Appends s to the list of observed states when `new_state`."""
    at = jnp.minimum(n_seen, seen.shape[0] - 1)
    return seen.at[at].set(jnp.where(new_state, s, seen[at]))


def nth_true(mask, j):
    """Index of the j-th True entry of a small bool vector (no cumsum: a rank
    matrix keeps it inside one fusion)."""
    n = mask.shape[0]
    below = jnp.arange(n)[None, :] < jnp.arange(n)[:, None]
    rank = jnp.sum(jnp.where(below, mask[None, :], False), -1)
    return jnp.argmax(mask & (rank == j)).astype(jnp.int32)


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


# ----------------------------------------------------------------------------------
# MFPT-VI on the learned model (paper Alg. 1, l. 8-15)


def model_greedy(q, was_tried):
    """Greedy action among the tried ones (action 0 where none is tried)."""
    return jnp.argmax(jnp.where(was_tried, q, -jnp.inf), -1).astype(jnp.int32)


def mfpt_of_model(
    q, model: LearnedModel, support: TabularMDP, target, *, method, max_iters=1_000
):
    """MFPT [S] of the learned model's chain under the greedy policy of Q over the
    tried actions. Untried pairs stay in place, so a state with no tried way
    towards the target gets inf (never NaN). The plan only needs the ranking, so
    the iterative solve is capped at `max_iters` sweeps as in `mfpt_vi` (an early
    greedy policy can have huge finite passage times that no stationary iteration
    resolves; the inf pattern is exact regardless)."""
    lm = learned_mdp(model, support)
    policy = model_greedy(q, model.counts.sum(-1) > 0)
    tol = _default_tol(support.dtype)
    return _mfpt(lm, policy, target, tol, method=method, max_iters=max_iters)


def gs_sweeps(q, model: LearnedModel, support: TabularMDP, order, sweeps: int):
    """Gauss-Seidel sweeps of Q in `order` on the learned model, in place.

    Equals::

        V = max_a Q (0 on terminal states)
        for _ in range(sweeps):
            for s in order:
                Q[s, a] = sum_k p_hat (r_hat + gamma V[s'_k])   for tried a
                V[s] = max_a Q[s, a]

    Returns:
      (q [S, A], backups: tried non-terminal pairs x sweeps).
    """
    n = model.counts.astype(q.dtype)
    total = n.sum(-1, keepdims=True)
    prob = n / jnp.maximum(total, 1)
    reward = model.reward_sum.astype(q.dtype) / jnp.maximum(n, 1)
    terminal, ns, gamma = support.terminal, support.next_state, support.gamma
    upd = (total[..., 0] > 0) & ~terminal[:, None]
    v = jnp.where(terminal, 0.0, q.max(-1))

    def one(carry, s):
        q, v = carry
        qs = jnp.sum(prob[s] * (reward[s] + gamma * v[ns[s]]), -1)
        new = jnp.where(upd[s], qs, q[s])
        q = q.at[s].set(new)
        v = v.at[s].set(jnp.where(terminal[s], 0.0, new.max()))
        return (q, v), None

    def sweep(carry, _):
        return lax.scan(one, carry, order)[0], None

    (q, v), _ = lax.scan(sweep, (q, v), None, length=sweeps)
    return q, (jnp.sum(upd) * sweeps).astype(jnp.int32)


def mfpt_plan(
    tab, lay: Layout, order, fresh, support: TabularMDP, target, *, method, sweeps
):
    """One MFPT-VI plan: a fresh MFPT order of the learned model's greedy policy
    when `fresh`, then `sweeps` Gauss-Seidel sweeps of Q in that order.

    Returns:
      (tab, order, backups).
    """
    q = tab[..., 0]
    model = model_of(tab, lay)

    def new_order():
        return mfpt_order(mfpt_of_model(q, model, support, target, method=method))

    order = lax.cond(fresh, new_order, lambda: order)
    q, n = gs_sweeps(q, model, support, order, sweeps)
    return tab.at[..., 0].set(q), order, n


# ----------------------------------------------------------------------------------
# Prioritized sweeping (Moore & Atkeson 1993)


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


def backup_from(cnt, rs, nxt, gamma, v_next):
    """sum_k p_hat (r_hat + gamma V[s'_k]) of a pair from its counts [..., K],
    reward sums [..., K] and successor values [..., K]."""
    total = jnp.maximum(cnt.sum(-1, keepdims=True), 1)
    r = rs / jnp.maximum(cnt, 1)
    del nxt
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
            counts_of(row_s[a], lay), rsums_of(row_s[a], lay), nxt, gamma, sv[nxt, 1]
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
        back = backup_from(cnt, rs, pn, gamma, sv[pn, 1])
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
