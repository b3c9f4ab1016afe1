"""The planner components of mfpt_jax.agents, each against a plain NumPy loop
that spells out its "Equals::" docstring: Dyna replay (`dyna`), prioritized
sweeping (`sweeping`), Gauss-Seidel sweeps and the MFPT plan (`mfpt_planner`).

The NumPy loops draw their random choices from the same 32-bit words with the
documented formulas (`below(w, n) = floor(w * n / 2^32)`), so every choice is
the same; values agree to rounding (XLA may fuse a multiply-add).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mfpt_jax.agents import _random, dyna, mfpt_planner, sweeping
from mfpt_jax.agents.model import LearnedModel
from mfpt_jax.agents.table import Layout
from mfpt_jax.mdp import TabularMDP

RTOL = 1e-12  # float64


def below(w, n):
    return int((int(w) * int(n)) >> 32)


@functools.cache
def learned(seed=0, S=7, A=3, K=3, prio=False):
    """A random support (duplicate successors allowed), partly tried counts,
    reward sums and a Q table, packed as an agent's table."""
    rng = np.random.default_rng(seed)
    ns = rng.integers(0, S, size=(S, A, K))
    terminal = np.zeros(S, bool)
    terminal[S - 1] = True
    canon = np.array(
        [
            [
                [
                    next(j for j in range(K) if ns[s, a, j] == ns[s, a, k])
                    for k in range(K)
                ]
                for a in range(A)
            ]
            for s in range(S)
        ]
    )
    counts = rng.integers(0, 4, size=(S, A, K)) * (canon == np.arange(K))
    counts[rng.random((S, A)) < 0.3] = 0
    counts[terminal] = 0
    counts[0, 0, 0] = max(counts[0, 0, 0], 1)  # state 0 tried
    rsum = counts * rng.normal(size=(S, A, K))
    q = rng.normal(size=(S, A))
    q[terminal] = 0.0
    lay = Layout(K=K, model=True, prio=prio)
    tab = np.zeros((S, A, lay.C))
    tab[..., 0] = q
    tab[..., lay.n0 : lay.n0 + K] = counts
    tab[..., lay.r0 : lay.r0 + K] = rsum
    if prio:
        tab[..., lay.p] = rng.random((S, A)) * (counts.sum(-1) > 0)
    return ns, terminal, counts, rsum, q, lay, tab


# -- Dyna replay --------------------------------------------------------------------


def numpy_dyna(q, counts, rsum, seen, n_seen, ns, terminal, gamma, alpha, words):
    q = q.copy()
    K = counts.shape[-1]
    for wm in words:
        s = seen[below(wm[0], n_seen)]
        tried = np.flatnonzero(counts[s].sum(-1) > 0)
        a = tried[below(wm[1], len(tried))]
        cnt = counts[s, a]
        k = 0
        if K > 1:
            cum = np.cumsum(cnt)
            k = min(int(np.sum(cum <= below(wm[2], cum[-1]))), K - 1)
        s2 = ns[s, a, k]
        r = rsum[s, a, k] / max(cnt[k], 1)
        boot = 0.0 if terminal[s2] else q[s2].max()
        q[s, a] += alpha * (r + gamma * boot - q[s, a])
    return q


@pytest.mark.parametrize("steps", [5, dyna.UNROLL_MAX + 4])  # unrolled and scanned
def test_dyna_replay_equals_the_numpy_loop_of_its_docstring(steps):
    ns, terminal, counts, rsum, q, lay, tab = learned()
    tried_states = np.flatnonzero(counts.sum((1, 2)) > 0)
    seen = np.zeros(len(q), np.int32)
    seen[: len(tried_states)] = np.random.default_rng(1).permutation(tried_states)
    n_seen = len(tried_states)
    kp = _random.run_key(jax.random.key(3))
    w = _random.words(kp, jnp.zeros((), jnp.uint32), steps, (0, 1))
    gamma, alpha = 0.9, 0.3
    out = jax.jit(dyna.dyna_replay, static_argnums=1)(
        jnp.asarray(tab),
        lay,
        jnp.asarray(seen),
        n_seen,
        jnp.asarray(ns),
        jnp.asarray(terminal),
        gamma,
        alpha,
        w,
    )
    ref = numpy_dyna(
        q, counts, rsum, seen, n_seen, ns, terminal, gamma, alpha, np.asarray(w)
    )
    np.testing.assert_allclose(np.asarray(out[..., 0]), ref, rtol=RTOL, atol=1e-14)
    assert np.sum(np.abs(ref - q) > 1e-12) >= 3  # replays changed Q
    # Only Q moves: the statistics are untouched.
    np.testing.assert_array_equal(np.asarray(out[..., 1:]), tab[..., 1:])


def test_dyna_notes_each_state_once_at_its_first_tried_pair():
    S, A, K = 4, 2, 1
    lay = Layout(K=K, model=True, prio=False)
    tab = jnp.zeros((S, A, lay.C))
    state, n_seen = dyna.init(S), jnp.int32(0)
    ns = jnp.zeros((S, A, K), jnp.int32)
    term = jnp.zeros(S, bool)
    w = jnp.zeros((0, 2), jnp.uint32)
    visits = [(2, 0), (2, 1), (2, 0), (0, 1), (3, 0), (0, 0)]
    for s, a in visits:
        blk = tab[s]
        new = blk[a].at[lay.n0].add(1)
        tab = tab.at[s, a].set(new)
        tab, state, n_seen = dyna.on_step(
            tab, lay, state, n_seen, blk, new, s, a, ns, term, 0.9, 0.1, w
        )
    assert int(n_seen) == 3
    assert np.asarray(state.seen)[:3].tolist() == [2, 0, 3]


def test_sample_slot_draws_slots_in_proportion_to_their_counts():
    counts = jnp.array([3.0, 0.0, 1.0, 4.0])
    kp = _random.run_key(jax.random.key(0))
    w = _random.words(kp, jnp.zeros((), jnp.uint32), 40_000, (0,))[:, 0]
    k = np.asarray(jax.vmap(lambda x: dyna.sample_slot(counts, x))(w))
    freq = np.bincount(k, minlength=4) / k.size
    np.testing.assert_allclose(freq, [3 / 8, 0, 1 / 8, 4 / 8], atol=0.01)
    assert freq[1] == 0.0


# -- prioritized sweeping -----------------------------------------------------------


def numpy_backup(counts, rsum, v_next, gamma):
    total = max(counts.sum(), 1)
    r = rsum / np.maximum(counts, 1)
    return np.sum(counts / total * (r + gamma * v_next))


def numpy_ps(tab, sv, lay, ns, terminal, gamma, theta, steps):
    """The loop of `ps_sweep`'s docstring, with the reverse index brute-forced."""
    tab, sv = tab.copy(), sv.copy()
    S, A, K = ns.shape
    cnt = lambda s, a: tab[s, a, lay.n0 : lay.n0 + K]  # noqa: E731
    rs = lambda s, a: tab[s, a, lay.r0 : lay.r0 + K]  # noqa: E731
    n = 0
    for _ in range(steps):
        s = int(np.argmax(sv[:, 0]))
        if not sv[s, 0] > theta:
            continue
        a = int(np.argmax(tab[s, :, lay.p]))
        tab[s, a, 0] = numpy_backup(cnt(s, a), rs(s, a), sv[ns[s, a], 1], gamma)
        tab[s, a, lay.p] = 0.0
        sv[s] = tab[s, :, lay.p].max(), tab[s, :, 0].max()
        n += 1
        for sb in range(S):
            if terminal[sb]:
                continue
            for ab in range(A):
                ks = [k for k in range(K) if ns[sb, ab, k] == s]
                if not ks or cnt(sb, ab)[ks[0]] <= 0:
                    continue  # never observed to lead to s
                back = numpy_backup(cnt(sb, ab), rs(sb, ab), sv[ns[sb, ab], 1], gamma)
                p = abs(back - tab[sb, ab, 0])
                p = p if p > theta else 0.0
                tab[sb, ab, lay.p] = max(tab[sb, ab, lay.p], p)
                sv[sb, 0] = max(sv[sb, 0], p)
    return tab, sv, n


@pytest.mark.parametrize("steps", [4, 30])
def test_prioritized_sweeping_equals_the_numpy_loop_of_its_docstring(steps):
    ns, terminal, counts, rsum, q, lay, tab = learned(seed=2, prio=True)
    sv = np.stack([tab[..., lay.p].max(-1), np.where(terminal, 0.0, q.max(-1))], -1)
    pred = sweeping.predecessors(ns, terminal)
    gamma, theta = 0.9, 1e-3
    out_tab, out_sv, n = jax.jit(sweeping.ps_sweep, static_argnums=(2, 7))(
        jnp.asarray(tab),
        jnp.asarray(sv),
        lay,
        pred,
        jnp.asarray(ns),
        gamma,
        theta,
        steps,
    )
    ref_tab, ref_sv, ref_n = numpy_ps(tab, sv, lay, ns, terminal, gamma, theta, steps)
    assert int(n) == ref_n > 0
    np.testing.assert_allclose(np.asarray(out_tab), ref_tab, rtol=RTOL, atol=1e-14)
    np.testing.assert_allclose(np.asarray(out_sv), ref_sv, rtol=RTOL, atol=1e-14)


def test_the_reverse_index_lists_every_pair_that_can_lead_to_a_state_once():
    ns, terminal, *_ = learned(seed=4)
    pred = sweeping.predecessors(ns, terminal)
    S, A, K = ns.shape
    pair, slot, valid = (np.asarray(x) for x in pred)
    for s in range(S):
        got = sorted(
            (int(p) // A, int(p) % A, int(k))
            for p, k, ok in zip(pair[s], slot[s], valid[s], strict=True)
            if ok
        )
        want = sorted(
            (sb, ab, min(k for k in range(K) if ns[sb, ab, k] == s))
            for sb in range(S)
            for ab in range(A)
            if not terminal[sb] and s in ns[sb, ab]
        )
        assert got == want


# -- MFPT-VI plan -------------------------------------------------------------------


def numpy_gs(q, counts, rsum, ns, terminal, gamma, order, sweeps):
    q = q.copy()
    n = counts.astype(float)
    tot = n.sum(-1, keepdims=True)
    p, r = n / np.maximum(tot, 1), rsum / np.maximum(n, 1)
    tried = tot[..., 0] > 0
    v = np.where(terminal, 0.0, q.max(-1))
    for _ in range(sweeps):
        for s in order:
            for a in range(q.shape[1]):
                if tried[s, a] and not terminal[s]:
                    q[s, a] = np.sum(p[s, a] * (r[s, a] + gamma * v[ns[s, a]]))
            v[s] = 0.0 if terminal[s] else q[s].max()
    return q


def test_gauss_seidel_sweeps_equal_the_numpy_loop_of_their_docstring():
    ns, terminal, counts, rsum, q, lay, tab = learned(seed=5)
    S = len(q)
    support = TabularMDP(
        jnp.asarray(ns),
        jnp.zeros(ns.shape),
        jnp.zeros(ns.shape),
        jnp.asarray(terminal),
        jnp.asarray(0.9),
    )
    order = np.random.default_rng(0).permutation(S).astype(np.int32)
    model = LearnedModel(jnp.asarray(counts, jnp.int32), jnp.asarray(rsum))
    out, backups, _ = mfpt_planner.gs_sweeps(
        jnp.asarray(q), model, support, jnp.asarray(order), 3
    )
    ref = numpy_gs(q, counts, rsum, ns, terminal, 0.9, order, 3)
    np.testing.assert_allclose(np.asarray(out), ref, rtol=RTOL, atol=1e-14)
    tried_live = (counts.sum(-1) > 0) & ~terminal[:, None]
    assert int(backups) == 3 * int(tried_live.sum())
    # In place: a different order gives different values after one sweep.
    rev = mfpt_planner.gs_sweeps(
        jnp.asarray(q), model, support, jnp.asarray(order[::-1]), 1
    )
    assert not np.allclose(np.asarray(rev[0]), np.asarray(out))


def test_a_plan_recomputes_its_order_every_mfpt_every_plans_and_sweeps_in_it():
    from mfpt_jax.agents.config import AgentConfig, split_config

    ns, terminal, counts, rsum, q, lay, tab = learned(seed=6)
    S = len(q)
    support = TabularMDP(
        jnp.asarray(ns),
        jnp.zeros(ns.shape),
        jnp.zeros(ns.shape),
        jnp.asarray(terminal),
        jnp.asarray(0.9),
    )
    st, _ = split_config(
        AgentConfig(
            algorithm="mfpt_q", mfpt_every=2, sweeps_per_plan=2, plan_order="random"
        )
    )
    kp = _random.run_key(jax.random.key(0))
    target = jnp.asarray(terminal)
    stale = mfpt_planner.MfptState(jnp.arange(S, dtype=jnp.int32)[::-1])
    for plans in (0, 1):
        tab_out, state, n = mfpt_planner.plan(
            jnp.asarray(tab),
            lay,
            stale,
            plans,
            support,
            target,
            kp,
            st=st,
            plan_tol=0.0,
        )
        order = np.asarray(state.order)
        if plans == 1:  # not due: the old order is kept
            np.testing.assert_array_equal(order, np.asarray(stale.order))
        else:  # the "random" order of plan 0: a permutation keyed by the plan
            w = _random.plan_words(kp, 0, 0, S)
            np.testing.assert_array_equal(order, np.argsort(np.asarray(w[:, 1])))
        ref = numpy_gs(q, counts, rsum, ns, terminal, 0.9, order, 2)
        np.testing.assert_allclose(
            np.asarray(tab_out[..., 0]), ref, rtol=RTOL, atol=1e-14
        )
        assert int(n) == 2 * int(((counts.sum(-1) > 0) & ~terminal[:, None]).sum())
