"""The "levels" plan order of MFPT-Q (`agents.level_plan`) against a plain NumPy
breadth-first search, the plan with it against a NumPy loop of its docstring,
its config validation, and every order's plan (swept by `ordered_sweeps`)
against the plain composition `plan_order` then `gs_sweeps`, bitwise.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_planner_components import RTOL, numpy_gs

from mfpt_jax.agents import AgentConfig, _random, level_plan, mfpt_planner
from mfpt_jax.agents.config import split_config
from mfpt_jax.agents.model import LearnedModel
from mfpt_jax.agents.table import Layout
from mfpt_jax.mdp import TabularMDP
from mfpt_jax.solvers.mfpt import mfpt_order


def world(seed, S=40, A=4, K=2, directed=False):
    """A random support with walls (slots that stay put), duplicate slots,
    untried pairs, one target, a non-target terminal state (a trap) and a few
    states with nothing tried (so unreachable). `directed`: Q ranks each action
    by the hops to the target of its most counted outcome (ties kept)."""
    rng = np.random.default_rng(seed)
    ns = rng.integers(0, S, size=(S, A, K))
    walls = rng.random((S, A, K)) < 0.2
    ns = np.where(walls, np.arange(S)[:, None, None], ns)
    terminal = np.zeros(S, bool)
    terminal[[0, 1]] = True  # 0: the target; 1: a trap
    target = np.zeros(S, bool)
    target[0] = True
    first = np.array(
        [
            [[min(j for j in range(K) if ns[s, a, j] == ns[s, a, k]) for k in range(K)]]
            for s in range(S)
            for a in range(A)
        ]
    ).reshape(S, A, K)
    counts = rng.integers(0, 5, size=(S, A, K)) * (first == np.arange(K))
    counts[rng.random((S, A)) < 0.4] = 0  # untried pairs
    counts[terminal] = 0
    counts[rng.choice(np.arange(2, S), 4, replace=False)] = 0  # nothing tried
    rsum = counts * rng.normal(size=(S, A, K))
    q = rng.normal(size=(S, A)).round(1)  # rounding makes greedy ties
    if directed:  # greedy towards the target: -(hops of the most counted outcome)
        hops = np.full(S, S)
        hops[0] = 0
        for _ in range(S):
            for s in range(2, S):
                for a in range(A):
                    if counts[s, a].sum():
                        t = ns[s, a, np.argmax(counts[s, a])]
                        hops[s] = min(hops[s], hops[t] + 1)
        best = ns[np.arange(S)[:, None], np.arange(A), np.argmax(counts, -1)]
        q = -hops[best] + 0.0
    q[terminal] = 0.0
    return ns, terminal, target, counts, rsum, q


def support_of(ns, terminal, gamma=0.9):
    z = jnp.zeros(ns.shape)
    return TabularMDP(jnp.asarray(ns), z, z, jnp.asarray(terminal), jnp.asarray(gamma))


def numpy_greedy(q, tried, u):
    """Uniform tie-break among the tried maxima (`policy.random_argmax`'s
    formula); action 0 where nothing is tried."""
    S, A = q.shape
    pol = np.zeros(S, np.int32)
    for s in range(S):
        acts = [a for a in range(A) if tried[s, a]]
        if not acts:
            continue
        best = max(q[s, a] for a in acts)
        ties = [a for a in acts if q[s, a] == best]
        j = int(np.floor(np.float32(u[s]) * np.float32(len(ties))))
        pol[s] = ties[min(j, len(ties) - 1)]
    return pol


def numpy_levels(counts, ns, terminal, target, policy):
    """(order, level) by breadth-first search, written from `level_order`'s
    docstring. Ties within a level: the queue position of the state a state was
    found from, then that state's predecessor columns in order (column
    r * M + m: the r-th largest state index whose slot m leads to it)."""
    S, A, K = ns.shape
    M = A * K
    flat, cnt = ns.reshape(S, M), counts.reshape(S, M)
    edge = (cnt > 0) & (flat != np.arange(S)[:, None]) & ~terminal[:, None]
    main_slot = np.full(S, -1)
    for s in range(S):
        best = 0
        for k in range(K):
            c = counts[s, policy[s], k]
            if c > best and ns[s, policy[s], k] != s:
                best, main_slot[s] = c, policy[s] * K + k
    cols = {t: [] for t in range(S)}
    for m in range(M):
        for t in range(S):
            srcs = sorted(s for s in range(S) if edge[s, m] and flat[s, m] == t)
            for r, s in enumerate(srcs[::-1]):
                cols[t].append((r * M + m, s))
    for t in cols:
        cols[t].sort()
    level = {int(t): 0 for t in np.flatnonzero(target)}
    queue = list(level)

    def expand(ring, lev, tree):
        new = []
        for t in ring:
            for c, s in cols[t]:
                if s not in level and (not tree or main_slot[s] == c % M):
                    level[s] = lev
                    new.append(s)
        return new

    lev, ring = 1, list(queue)
    for tree in (True, False):
        if not tree:
            ring = list(queue)  # phase 2 starts from everything found
            n_tree = len(queue)
        while True:
            new = expand(ring, lev, tree)
            if not new:
                break
            queue += new
            ring, lev = new, lev + 1
    rest = [s for s in range(S) if s not in level]
    return np.array(queue + rest), level, len(queue) - n_tree


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("directed", [False, True])
def test_level_order_equals_a_numpy_breadth_first_search(seed, directed):
    ns, terminal, target, counts, _, q = world(seed, directed=directed)
    S = len(q)
    tried = counts.sum(-1) > 0
    u = np.random.default_rng(seed + 100).random(S).astype(np.float32)
    pol = numpy_greedy(q, tried, u)
    depth = level_plan.support_depth(ns, terminal)
    model = LearnedModel(jnp.asarray(counts, jnp.int32), jnp.zeros(counts.shape))
    f = jax.jit(level_plan.level_order, static_argnames="depth")
    got = np.asarray(
        f(model, support_of(ns, terminal), jnp.asarray(target), pol, depth=depth)
    )
    want, level, n_phase2 = numpy_levels(counts, ns, terminal, target, pol)
    np.testing.assert_array_equal(got, want)
    # the cases are there: both phases, and states left unranked (nothing tried,
    # the trap, states with no tried path)
    lv = np.array([level.get(s, -1) for s in range(S)])
    n_phase1 = (lv > 0).sum() - n_phase2
    assert (n_phase1 >= 12) if directed else (n_phase2 >= 20)
    assert (lv == -1).sum() >= 5
    assert depth >= 2  # several states share a slot into one state


def test_level_order_with_a_shallow_table_is_a_worse_permutation_never_invalid():
    ns, terminal, target, counts, _, q = world(1)
    S = len(q)
    pol = numpy_greedy(q, counts.sum(-1) > 0, np.zeros(S))
    model = LearnedModel(jnp.asarray(counts, jnp.int32), jnp.zeros(counts.shape))
    f = jax.jit(level_plan.level_order, static_argnames="depth")
    got = np.asarray(
        f(model, support_of(ns, terminal), jnp.asarray(target), pol, depth=1)
    )
    assert sorted(got.tolist()) == list(range(S))
    assert got[0] == 0  # the target first


def test_support_depth_counts_states_sharing_a_slot_into_one_state():
    ns = np.array([[[1]], [[2]], [[2]], [[2]]])  # S=4, A=K=1: 1 -> 2, 2 -> 2 self
    assert level_plan.support_depth(ns, np.zeros(4, bool)) == 2  # 1 and 3 -> 2
    assert level_plan.support_depth(ns, np.array([0, 1, 0, 0], bool)) == 1
    assert level_plan.support_depth(np.zeros((2, 1, 1), int), np.ones(2, bool)) == 1


def _plan(order, seed, sweeps=2, plan_tol=None, plans=0):
    ns, terminal, target, counts, rsum, q = world(seed)
    K = ns.shape[-1]
    lay = Layout(K=K, model=True, prio=False)
    tab = np.zeros(q.shape + (lay.C,))
    tab[..., 0] = q
    tab[..., lay.n0 : lay.n0 + K] = counts
    tab[..., lay.r0 : lay.r0 + K] = rsum
    kw = dict(algorithm="mfpt_q", plan_order=order, sweeps_per_plan=sweeps)
    cfg = AgentConfig(**kw) if plan_tol is None else AgentConfig.algorithm1(**kw)
    st, hyper = split_config(cfg)
    kp = _random.run_key(jax.random.key(seed))
    depth = level_plan.support_depth(ns, terminal)
    support = support_of(ns, terminal)
    S = len(q)
    state = mfpt_planner.MfptState(jnp.arange(S, dtype=jnp.int32))
    f = jax.jit(mfpt_planner.plan, static_argnames=("lay", "st", "depth"))
    out, new, n = f(
        jnp.asarray(tab),
        lay,
        state,
        plans,
        support,
        jnp.asarray(target),
        kp,
        st=st,
        plan_tol=jnp.asarray(hyper.plan_tol),
        depth=depth,
    )
    return (ns, terminal, target, counts, rsum, q), (kp, support, lay, st), out, new, n


@pytest.mark.parametrize("seed", [0, 3])
def test_a_levels_plan_equals_the_numpy_loop_of_its_docstring(seed):
    (ns, terminal, target, counts, rsum, q), (kp, *_), out, state, n = _plan(
        "levels", seed, plans=5
    )
    S = len(q)
    w = np.asarray(_random.plan_words(kp, 5, 0, S))
    u = np.asarray(_random.unit(jnp.asarray(w[:, 0])))
    pol = numpy_greedy(q, counts.sum(-1) > 0, u)
    order, _, _ = numpy_levels(counts, ns, terminal, target, pol)
    np.testing.assert_array_equal(np.asarray(state.order), order)
    ref = numpy_gs(q, counts, rsum, ns, terminal, 0.9, order, 2)
    np.testing.assert_allclose(np.asarray(out[..., 0]), ref, rtol=RTOL, atol=1e-14)
    assert np.sum(np.abs(ref - q) > 1e-9) >= 10  # the plan changed Q
    tried_live = (counts.sum(-1) > 0) & ~terminal[:, None]
    assert int(n) == 2 * int(tried_live.sum())
    # the statistics are untouched
    lay = Layout(K=ns.shape[-1], model=True, prio=False)
    np.testing.assert_array_equal(
        np.asarray(out[..., lay.n0 : lay.n0 + ns.shape[-1]]), counts
    )


def test_ordered_sweeps_equal_gs_sweeps_bitwise_on_a_permutation():
    ns, terminal, target, counts, rsum, q = world(4)
    support = support_of(ns, terminal)
    model = LearnedModel(jnp.asarray(counts, jnp.int32), jnp.asarray(rsum))
    order = jnp.asarray(np.random.default_rng(0).permutation(len(q)), jnp.int32)
    q0 = jnp.asarray(q)

    @jax.jit
    def both(q0, order):
        ref = mfpt_planner.gs_sweeps(q0, model, support, order, 3)
        prob, reward, upd = mfpt_planner._sweep_arrays(q0, model, support)
        got = level_plan.ordered_sweeps(q0, prob, reward, upd, support, order, 3)
        return ref, got

    (ref_q, _, ref_d), (got_q, got_d) = both(q0, order)
    np.testing.assert_array_equal(np.asarray(got_q), np.asarray(ref_q))
    assert float(got_d) == float(ref_d)


@pytest.mark.parametrize(
    "order, plan_tol",
    [("mfpt", None), ("index", None), ("random", None), ("reverse", None)]
    + [("mfpt", 1e-9), ("random", 1e-9)],
)
def test_every_order_plans_exactly_as_plan_order_then_gs_sweeps(order, plan_tol):
    """The plain plan: `plan_order` (with the auto method) then `gs_sweeps`; for
    Algorithm 1, one such round per sweep until the change is <= plan_tol."""
    (ns, terminal, target, counts, rsum, q), (kp, support, lay, st), out, state, n = (
        _plan(order, 2, sweeps=3, plan_tol=plan_tol, plans=1)
    )
    model = LearnedModel(jnp.asarray(counts, jnp.int32), jnp.asarray(rsum))
    S = len(q)

    @jax.jit
    def plain_plan(q):
        n = jnp.zeros((), jnp.int32)
        o = jnp.arange(S, dtype=jnp.int32)
        ds = []
        for i in range(1 if plan_tol is None else 3):
            w = _random.plan_words(kp, 1, i, S)
            o = mfpt_planner.plan_order(
                q, model, support, jnp.asarray(target), w, order=order, method="dense"
            )
            q, m, d = mfpt_planner.gs_sweeps(
                q, model, support, o, 3 if plan_tol is None else 1
            )
            n, ds = n + m, ds + [d]
        return q, o, n, jnp.stack(ds)

    ref_q, ref_o, ref_n, ds = plain_plan(jnp.asarray(q))
    if plan_tol is not None:
        assert np.all(np.asarray(ds) > plan_tol)  # all three rounds ran in both
    np.testing.assert_array_equal(np.asarray(out[..., 0]), np.asarray(ref_q))
    np.testing.assert_array_equal(np.asarray(state.order), np.asarray(ref_o))
    assert int(n) == int(ref_n)
    if order == "mfpt":  # and it is the MFPT order
        assert np.asarray(ref_o)[0] == 0


def test_mfpt_order_helper_still_ranks_inf_last():
    o = np.asarray(mfpt_order(jnp.array([3.0, jnp.inf, 0.0, 3.0])))
    assert o.tolist() == [2, 0, 3, 1]


@pytest.mark.parametrize("bad", ["level", "LEVELS", "", None, 3])
def test_a_bad_plan_order_is_a_value_error_naming_it(bad):
    with pytest.raises(ValueError, match="plan_order"):
        AgentConfig(algorithm="mfpt_q", plan_order=bad)


@pytest.mark.slow
def test_train_with_the_levels_order_learns_a_small_grid():
    from mfpt_jax import agents
    from mfpt_jax import experiments as ex

    env, mdp = ex.make_mdp(ex.random_grid((8, 8), 0.2, 0))
    cfg = AgentConfig(algorithm="mfpt_q", plan_order="levels")
    r = agents.train(
        jax.random.PRNGKey(0),
        mdp,
        cfg,
        max_iterations=200_000,
        eval_every=1000,
        start=env.start,
        target=env.goal,
    )
    assert bool(r.converged) and int(r.plans) >= 1


def test_an_agent_with_learned_slots_plans_in_levels_order():
    """No support: the slots fill as successors are observed and the search's
    table has `LEARNED_DEPTH` layers; its order is a permutation, target first,
    then the states along the greedy main successors found from it."""
    from test_agent_api import drive
    from test_agent_api import world as api_world

    import mfpt_jax as mj

    env, mdp = api_world(0.2)
    S, A = mdp.num_states, mdp.num_actions
    cfg = AgentConfig(algorithm="mfpt_q", plan_every=3, plan_order="levels")
    agent = mj.Agent(cfg, num_states=S, num_actions=A, target=env.goal, gamma=0.95)
    assert agent.spec.plan_depth == level_plan.LEARNED_DEPTH
    state, _ = drive(agent, mdp, env.start, env.goal, 300)
    assert int(state.stats.plans) >= 1
    order = np.asarray(state.mfpt.order)
    assert sorted(order.tolist()) == list(range(S)) and order[0] == env.goal
    assert np.isfinite(np.asarray(agent.q(state))).all()
