"""Large-S machinery at small sizes against independent oracles.

Exact reachability (pointer doubling + BFS steps), the block Gauss-Seidel chain
solve, the "block_gs" and "jacobi" MFPT methods, the column-layout backups and the
windowed Gauss-Seidel sweep, each checked against plain Python/NumPy/SciPy written
from the definitions (conftest.py) or against the straightforward code path they
replace.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    absorbing,
    can_reach,
    chain_of,
    grid_dense,
    hit_probability,
    oracle_mfpt,
    oracle_q,
    oracle_vi,
    random_chain,
    random_dense_mdp,
    successor_lists,
)

import mfpt_jax as mj
from mfpt_jax import chain
from mfpt_jax.solvers import backup, vi

S, K = 40, 4  # random chains: one shape, one compile per routine

reach_levels = jax.jit(chain.reach_levels)
almost_sure_levels = jax.jit(chain.almost_sure_levels)
solve_ordered = jax.jit(
    chain.solve_ordered, static_argnames=("tol", "max_iters", "chunks")
)


def trap_chains(n=10, seed=0):
    """Random chains, half of them with an absorbing trap, and a target set."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        P = random_chain(rng, S, K)
        if i % 2:
            for t in rng.choice(S, size=2, replace=False):
                P[t] = 0
                P[t, t] = 1
        target = np.zeros(S, bool)
        target[rng.choice(S, size=1 + i % 3, replace=False)] = True
        yield P, target


def corridor_chain(n, p_back):
    """A 1-D corridor that drifts to state 0: deep (n levels) and thin."""
    P = np.zeros((n, n))
    P[0, 0] = 1
    for s in range(1, n):
        P[s, s - 1] = 1 - p_back
        P[s, min(s + 1, n - 1)] += p_back
    return P


# ----------------------------------------------------------------------------------
# reachability


def test_reach_levels_marks_exactly_the_states_a_breadth_first_search_finds():
    for P, target in trap_chains():
        nxt, prob = successor_lists(P, K)
        marked, level = reach_levels(nxt, prob, jnp.asarray(target))
        np.testing.assert_array_equal(marked, can_reach(P, target))
        assert np.all(np.asarray(level)[np.asarray(target)] == 0)


def test_every_level_is_the_length_of_a_real_path_into_the_seed():
    for P, target in trap_chains(seed=1):
        nxt, prob = successor_lists(P, K)
        marked, level = (np.asarray(x) for x in reach_levels(nxt, prob, target))
        nx, pr = np.asarray(nxt), np.asarray(prob)
        for s in np.flatnonzero(marked & ~target):
            succ = nx[s][pr[s] > 0]
            assert np.any(marked[succ] & (level[succ] == level[s] - 1)), s


def test_blocked_states_are_never_marked_through_their_successors():
    P = corridor_chain(S, 0.2)
    nxt, prob = successor_lists(P, K)
    seed = jnp.arange(S) == 0
    blocked = jnp.arange(S) == 10
    marked, _ = reach_levels(nxt, prob, seed, blocked)
    # 1..9 reach 0 directly; 10 is blocked, so 11.. reach 0 only through 10
    assert np.asarray(marked).tolist() == [True] * 10 + [False] * (S - 10)


def test_almost_sure_set_is_exact_where_floating_point_cannot_tell():
    # A trap at the far end of a corridor that drifts to 0: every state can fall
    # in, but near 0 the probability is ~(3/7)^30 ~ 1e-11, so a hitting
    # probability computed in float64 looks like 1. The graph analysis is exact.
    P = corridor_chain(S, 0.3)
    P[S - 1] = 0
    P[S - 1, S - 1] = 1
    target = np.arange(S) == 0
    P = absorbing(P, target)
    nxt, prob = successor_lists(P, K)
    sure, level = almost_sure_levels(nxt, prob, jnp.asarray(target))
    want = ~can_reach(P, ~can_reach(P, target))  # no path into the doomed set
    assert want.tolist() == [True] + [False] * (S - 1)
    np.testing.assert_array_equal(sure, want)
    assert np.asarray(level)[1 : S - 1].tolist() == list(range(1, S - 1))
    # and where the trap is unreachable, everything is sure
    P2 = absorbing(corridor_chain(S, 0.3), target)
    sure2, _ = almost_sure_levels(*successor_lists(P2, K), jnp.asarray(target))
    h = hit_probability(P2, target)
    np.testing.assert_array_equal(sure2, h > 1 - 1e-9)
    assert bool(np.all(sure2))


# ----------------------------------------------------------------------------------
# the block Gauss-Seidel chain solve


@pytest.mark.parametrize("chunks", [1, 3])
def test_solve_ordered_matches_a_dense_solve_and_its_residual_bound(chunks):
    rng = np.random.default_rng(2)
    for P, _ in trap_chains(n=4, seed=3):
        nxt, prob = successor_lists(P, K)
        active = rng.random(S) < 0.8
        b = rng.normal(size=S)
        c = 0.95
        A = np.eye(S) - c * np.where(active[:, None], P, 0)
        want = np.linalg.solve(A, np.where(active, b, 0))
        level = jnp.asarray(rng.integers(0, 5, S))  # any order converges
        x, sweeps, res = solve_ordered(
            nxt,
            prob,
            jnp.asarray(b),
            jnp.asarray(active),
            c,
            level,
            tol=1e-12,
            max_iters=10_000,
            chunks=chunks,
        )
        np.testing.assert_allclose(x, want, rtol=1e-10, atol=1e-10)
        assert 0 < int(sweeps) < 10_000
        assert float(res) <= 1e-12 * max(1.0, np.abs(b).max()) * 1.01
        assert np.all(np.asarray(x)[~active] == 0)


def test_solve_ordered_error_is_within_tol_times_mu_state_by_state():
    # |mu_hat - mu| <= tol * mu on every state (N >= 0, N 1 = mu), here with a
    # loose tol so the bound is tight enough to fail if it were wrong.
    P = corridor_chain(S, 0.45)  # slow: a near-symmetric walk
    Pa = absorbing(P, np.arange(S) == 0)
    nxt, prob = successor_lists(Pa, K)
    active = jnp.arange(S) > 0
    target = np.arange(S) == 0
    mu = oracle_mfpt(Pa, target)
    for tol in (1e-3, 1e-6):
        x, _, _ = solve_ordered(
            nxt,
            prob,
            jnp.ones(S),
            active,
            1.0,
            jnp.arange(S),
            tol=tol,
            max_iters=1_000_000,
            chunks=3,
        )
        err = np.abs(np.asarray(x) - mu)[1:]
        assert np.all(err <= tol * mu[1:]), (tol, np.max(err / mu[1:]))


def test_solve_ordered_handles_wide_successor_lists():
    rng = np.random.default_rng(4)
    n, k = S, 20  # K > 16: the block-gather path of chain.pdot
    P = random_chain(rng, n, k)
    nxt, prob = successor_lists(P, K=k)
    active = jnp.arange(n) > 0
    x, _, _ = solve_ordered(
        nxt,
        prob,
        jnp.ones(n),
        active,
        0.9,
        jnp.zeros(n, jnp.int32),
        tol=1e-12,
        max_iters=10_000,
        chunks=3,
    )
    A = np.eye(n) - 0.9 * np.where(np.asarray(active)[:, None], P, 0)
    np.testing.assert_allclose(
        x, np.linalg.solve(A, np.asarray(active, float)), rtol=1e-10
    )


# ----------------------------------------------------------------------------------
# MFPT methods against SciPy


def chain_mdp(P, K=K):
    nxt, prob = successor_lists(P, K)
    n = P.shape[0]
    return mj.TabularMDP.from_successors(
        np.asarray(nxt)[:, None],
        np.asarray(prob)[:, None],
        np.zeros((n, 1, K)),
        gamma=1.0,
    )


@pytest.mark.parametrize("method", ["block_gs", "jacobi"])
def test_iterative_mfpt_matches_scipy_with_the_exact_inf_pattern(method):
    for P, target in trap_chains(seed=5):
        mdp = chain_mdp(P)
        mu = np.asarray(
            mj.mfpt(mdp, jnp.zeros(S, jnp.int32), jnp.asarray(target), method=method)
        )
        want = oracle_mfpt(absorbing(P, target), target)
        assert not np.isnan(mu).any()
        np.testing.assert_array_equal(np.isinf(mu), np.isinf(want))
        fin = np.isfinite(want)
        np.testing.assert_allclose(mu[fin], want[fin], rtol=1e-8)


@pytest.mark.parametrize("shape,slip", [((9, 11), 0.1), ((4, 5, 3), 0.3)])
def test_iterative_mfpt_on_slippery_grids_matches_scipy(shape, slip):
    env = mj.GridWorld.random(shape, obstacle_density=0.2, seed=1, slip=slip)
    mdp = env.to_mdp(gamma=0.95)
    P, R, terminal = grid_dense(env.free, env.cell_of(env.goal), slip, 100.0, -1.0)
    vstar = oracle_vi(P, R, terminal, 0.95)
    target = np.arange(env.num_states) == env.goal
    policy = np.argmax(oracle_q(P, R, terminal, 0.95, vstar), 1)
    mu = np.asarray(
        mj.mfpt(mdp, jnp.asarray(policy, jnp.int32), env.goal, method="block_gs")
    )
    Pc = absorbing(chain_of(P, policy), target)
    want = oracle_mfpt(Pc, target)
    np.testing.assert_array_equal(np.isinf(mu), np.isinf(want))
    np.testing.assert_array_equal(np.isinf(mu), can_reach(Pc, ~can_reach(Pc, target)))
    fin = np.isfinite(want)
    assert fin.sum() > env.num_states // 2
    np.testing.assert_allclose(mu[fin], want[fin], rtol=1e-8)


def test_iterative_mfpt_under_jit_and_vmap_equals_a_loop():
    cases = list(trap_chains(n=4, seed=6))
    mdps = [chain_mdp(P) for P, _ in cases]
    targets = jnp.stack([jnp.asarray(t) for _, t in cases])
    batch = jax.tree.map(lambda *x: jnp.stack(x), *mdps)
    pol = jnp.zeros((4, S), jnp.int32)
    f = jax.jit(jax.vmap(functools.partial(mj.mfpt, method="block_gs")))
    got = np.asarray(f(batch, pol, targets))
    for i, m in enumerate(mdps):
        want = np.asarray(mj.mfpt(m, pol[i], targets[i], method="block_gs"))
        np.testing.assert_array_equal(np.isinf(got[i]), np.isinf(want))
        fin = np.isfinite(want)
        np.testing.assert_allclose(got[i][fin], want[fin], rtol=1e-9)


# ----------------------------------------------------------------------------------
# column-layout backups and windowed Gauss-Seidel sweeps


def grid_mdp(shape=(7, 8), slip=0.2, seed=0):
    env = mj.GridWorld.random(shape, obstacle_density=0.2, seed=seed, slip=slip)
    return env, env.to_mdp(gamma=0.95)


def random_mdp(seed=0, n=12, A=3, k=3):
    rng = np.random.default_rng(seed)
    P, R, terminal = random_dense_mdp(rng, n, A, max_succ=k, n_terminal=1)
    return P, R, terminal, mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=0.9)


def test_layout_of_finds_the_structure_of_grids_and_none_in_random_models():
    _, mdp = grid_mdp()
    assert backup.layout_of(mdp) == backup.Layout(True, True, True, True)
    *_, rnd = random_mdp()
    assert backup.layout_of(rnd) == backup.GENERAL
    # one state with different slip probabilities: no shared probabilities
    p = np.asarray(mdp.prob).copy()
    p[3] = np.roll(p[3], 1, axis=-1)
    other = mdp._replace(prob=jnp.asarray(p))
    assert backup.layout_of(other) == backup.Layout(True, False, False, True)
    # a reward that depends on the action: no state rewards
    r = np.asarray(mdp.reward).copy()
    r[2, 1] -= 1.0
    assert not backup.layout_of(mdp._replace(reward=jnp.asarray(r))).state_reward


ALL_LAYOUTS = [
    backup.Layout(True, True, True, True),
    backup.Layout(True, True, True, False),
    backup.Layout(True, True, False, True),
    backup.Layout(True, False, False, False),
    backup.GENERAL,
]


@pytest.mark.parametrize("layout", ALL_LAYOUTS)
def test_every_valid_layout_backs_up_like_the_numpy_oracle(layout):
    env, mdp = grid_mdp()
    P, R, terminal = grid_dense(env.free, env.cell_of(env.goal), 0.2, 100.0, -1.0)
    v = np.random.default_rng(1).normal(size=env.num_states) * 50
    bk = backup.prepare(mdp, layout)
    want = oracle_q(P, R, terminal, 0.95, v)
    np.testing.assert_allclose(
        backup.q_columns(bk, jnp.asarray(v)).T, want, rtol=1e-12, atol=1e-10
    )
    np.testing.assert_allclose(
        backup.backup(bk, jnp.asarray(v)), want.max(1), rtol=1e-12, atol=1e-10
    )


def test_windowed_sweep_is_the_plain_gauss_seidel_sweep():
    rng = np.random.default_rng(7)
    env, grid = grid_mdp(seed=2)
    *_, rnd = random_mdp(seed=3)
    plain = jax.jit(vi.gs_sweep)
    windowed = jax.jit(backup.gs_sweep, static_argnames="window")
    for mdp in (grid, rnd):
        n = mdp.num_states
        rw = backup.rows_of(backup.prepare(mdp, backup.layout_of(mdp)))
        for window in (5, n):  # windows that split the sweep, and one window
            v = jnp.asarray(rng.normal(size=n) * 10)
            order = jnp.asarray(rng.permutation(n).astype(np.int32))
            pos = jnp.zeros(n, jnp.int32).at[order].set(jnp.arange(n, dtype=jnp.int32))
            want_v, want_c = plain(mdp, v, order)
            got_v, got_c = windowed(rw, v, order, pos, window=window)
            np.testing.assert_allclose(got_v, want_v, rtol=1e-12, atol=1e-10)
            np.testing.assert_allclose(got_c, want_c, rtol=1e-10, atol=1e-10)


def test_structured_value_iteration_reaches_the_numpy_fixed_point():
    env, mdp = grid_mdp(shape=(6, 9), slip=0.1, seed=4)
    P, R, terminal = grid_dense(env.free, env.cell_of(env.goal), 0.1, 100.0, -1.0)
    vstar = oracle_vi(P, R, terminal, 0.95)
    solutions = (
        mj.value_iteration(mdp, tol=1e-11),
        mj.mfpt_vi(mdp, env.goal, tol=1e-11),
    )
    for sol in solutions:
        assert bool(sol.converged)
        np.testing.assert_allclose(sol.values, vstar, atol=1e-8)
        np.testing.assert_allclose(
            sol.q, oracle_q(P, R, terminal, 0.95, vstar), atol=1e-8
        )
