"""Mean first passage times against analytic cases, a SciPy oracle and Monte Carlo."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    MOVES_2D,
    absorbing,
    chain_of,
    grid_move,
    grid_states,
    hit_probability,
    oracle_mfpt,
    oracle_vi,
    random_chain,
    random_dense_mdp,
)

import mfpt_jax as mj
from mfpt_jax.solvers import mfpt as mfpt_module

METHODS = ["dense", "block_gs"]
S_RAND, K_RAND = 12, 3  # one shape for every random chain: one compile per method


def chain_mdp(P, terminal=None, K=None, dtype=np.float64):
    """A one-action MDP whose only policy has the chain P [S, S]; successor lists
    padded to K slots (padding points at state 0 with probability 0)."""
    S = P.shape[0]
    K = K or int((P > 0).sum(1).max())
    nxt = np.zeros((S, 1, K), np.int64)
    prob = np.zeros((S, 1, K))
    for s in range(S):
        succ = np.flatnonzero(P[s])
        nxt[s, 0, : len(succ)] = succ
        prob[s, 0, : len(succ)] = P[s, succ]
    return mj.TabularMDP.from_successors(
        nxt, prob, np.zeros((S, 1, K)), terminal=terminal, gamma=1.0, dtype=dtype
    )


def zeros_policy(S):
    return jnp.zeros(S, jnp.int32)


# ----------------------------------------------------------------------------------
# analytic cases


@pytest.mark.parametrize("method", METHODS)
def test_mfpt_in_a_deterministic_corridor_is_the_distance_to_the_goal(method):
    env = mj.GridWorld.from_ascii("S......G")
    mdp = env.to_mdp(gamma=0.99)
    east = jnp.full(env.num_states, 2, jnp.int32)
    mu = mj.mfpt(mdp, east, env.goal, method=method)
    np.testing.assert_array_equal(mu, [7, 6, 5, 4, 3, 2, 1, 0])
    # walking west never arrives: inf everywhere but on the goal, no NaN
    west = jnp.full(env.num_states, 6, jnp.int32)
    mu = np.asarray(mj.mfpt(mdp, west, env.goal, method=method))
    assert mu.tolist() == [np.inf] * 7 + [0.0]


@pytest.mark.parametrize("method", METHODS)
def test_mfpt_on_an_open_grid_under_the_optimal_policy_is_the_king_move_distance(
    method,
):
    env = mj.GridWorld.from_ascii("S....\n.....\n.....\n....G")
    mdp = env.to_mdp(gamma=0.99)
    policy = mj.value_iteration(mdp, tol=1e-10).policy
    mu = mj.mfpt(mdp, policy, env.goal, method=method)
    gr, gc = env.cell_of(env.goal)
    want = [max(abs(r - gr), abs(c - gc)) for r, c in env.cells]
    np.testing.assert_array_equal(mu, want)


def trap_chain():
    """A hand-made chain with every case of docs/design.md, "MFPT and unreachable
    states".

    0 target; 1 -> 0; 2 -> {1, 2} (self-loop, sure); 3 absorbing trap;
    4 -> {0, 3} (hits with prob 1/2); 5 <-> 6 closed class; 7 -> {5, 2};
    8 -> {8 (0.9), 1 (0.1)}; 9 terminal in the MDP (absorbing though it points at
    0); 10 -> {9 (0.2), 0 (0.8)}; 11 -> 2.
    """
    P = np.zeros((12, 12))
    P[0, 0] = 1
    P[1, 0] = 1
    P[2, [1, 2]] = 0.5
    P[3, 3] = 1
    P[4, [0, 3]] = 0.5
    P[5, 6] = P[6, 5] = 1
    P[7, [5, 2]] = [0.3, 0.7]
    P[8, [8, 1]] = [0.9, 0.1]
    P[9, 0] = 1
    P[10, [9, 0]] = [0.2, 0.8]
    P[11, 2] = 1
    terminal = np.zeros(12, bool)
    terminal[9] = True
    return P, terminal


@pytest.mark.parametrize("method", METHODS)
def test_mfpt_is_inf_exactly_on_traps_closed_classes_and_partial_hits(method):
    P, terminal = trap_chain()
    mdp = chain_mdp(P, terminal, K=K_RAND)
    mu = np.asarray(mj.mfpt(mdp, zeros_policy(12), 0, method=method))
    inf = np.inf
    want = [0, 1, 3, inf, inf, inf, inf, inf, 11, inf, inf, 4]
    assert not np.isnan(mu).any()
    np.testing.assert_array_equal(np.isinf(mu), np.isinf(want))
    np.testing.assert_allclose(mu, want, rtol=1e-9)
    # and the oracle agrees with the hand calculation
    np.testing.assert_allclose(
        oracle_mfpt(absorbing(P, terminal | (np.arange(12) == 0)), np.arange(12) == 0),
        want,
        rtol=1e-12,
    )


# ----------------------------------------------------------------------------------
# random chains against the SciPy oracle


def random_cases(n=16, seed=0):
    """Random chains with traps: (P, terminal, target mask)."""
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(n):
        P = random_chain(rng, S_RAND, K_RAND)
        # plant an absorbing trap and a closed pair in half of the chains
        if i % 2:
            trap, a, b = rng.choice(S_RAND, size=3, replace=False)
            P[trap] = 0
            P[trap, trap] = 1
            P[[a, b]] = 0
            P[a, b] = P[b, a] = 1
        terminal = np.zeros(S_RAND, bool)
        terminal[rng.integers(S_RAND)] = rng.random() < 0.5
        target = np.zeros(S_RAND, bool)
        target[rng.choice(S_RAND, size=1 + i % 2, replace=False)] = True
        cases.append((P, terminal, target))
    return cases


@pytest.fixture(scope="module")
def cases():
    return random_cases()


@pytest.mark.parametrize("method", METHODS)
def test_mfpt_matches_scipy_spsolve_and_the_exact_inf_pattern_on_random_chains(
    cases, method
):
    kinds = set()
    for P, terminal, target in cases:
        mdp = chain_mdp(P, terminal, K=K_RAND)
        mu = np.asarray(
            mj.mfpt(mdp, zeros_policy(S_RAND), jnp.asarray(target), method=method)
        )
        Pa = absorbing(P, terminal | target)
        want = oracle_mfpt(Pa, target)
        h = hit_probability(Pa, target)
        assert not np.isnan(mu).any()
        # inf exactly where the target is hit with probability < 1
        np.testing.assert_array_equal(np.isinf(mu), h < 1 - 1e-12)
        np.testing.assert_array_equal(np.isinf(mu), np.isinf(want))
        fin = np.isfinite(want)
        np.testing.assert_allclose(mu[fin], want[fin], rtol=1e-8)
        assert np.all(mu[target] == 0)
        kinds |= {"inf"} if np.isinf(mu).any() else set()
        kinds |= {"partial"} if np.any((h > 1e-9) & (h < 1 - 1e-9)) else set()
        kinds |= {"finite"} if np.any(fin & ~target) else set()
    assert kinds == {"inf", "partial", "finite"}  # the cases exercise every branch


def test_mfpt_of_a_policy_in_a_many_action_mdp_matches_the_oracle():
    rng = np.random.default_rng(5)
    P, R, terminal = random_dense_mdp(rng, 9, 4, max_succ=3, n_terminal=1)
    mdp = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=0.9)
    target = np.zeros(9, bool)
    target[np.flatnonzero(~terminal)[0]] = True
    for _ in range(4):
        pol = rng.integers(0, 4, size=9)
        mu = np.asarray(mj.mfpt(mdp, jnp.asarray(pol, jnp.int32), jnp.asarray(target)))
        want = oracle_mfpt(absorbing(chain_of(P, pol), terminal | target), target)
        np.testing.assert_array_equal(np.isinf(mu), np.isinf(want))
        fin = np.isfinite(want)
        np.testing.assert_allclose(mu[fin], want[fin], rtol=1e-8)


@pytest.mark.parametrize("slip,shape", [(0.2, (6, 6)), (0.3, (3, 3, 4))])
def test_dense_block_gs_and_the_old_iterative_name_agree_on_slippery_grids(slip, shape):
    env = mj.GridWorld.random(shape, obstacle_density=0.2, seed=4, slip=slip)
    mdp = env.to_mdp(gamma=0.95)
    P, R = (np.asarray(x) for x in mdp.to_dense())
    vstar = oracle_vi(P, R, np.asarray(mdp.terminal), 0.95)
    policy = mj.greedy(mdp, jnp.asarray(vstar))
    dense = np.asarray(mj.mfpt(mdp, policy, env.goal, method="dense"))
    it = np.asarray(mj.mfpt(mdp, policy, env.goal, method="block_gs"))
    with pytest.warns(DeprecationWarning, match='use method="block_gs"'):
        alias = np.asarray(mj.mfpt(mdp, policy, env.goal, method="iterative"))
    target = np.arange(env.num_states) == env.goal
    want = oracle_mfpt(absorbing(chain_of(P, np.asarray(policy)), target), target)
    fin = np.isfinite(want)
    assert fin.sum() > env.num_states // 2
    for mu in (dense, it, alias):  # the deprecated alias still works
        np.testing.assert_array_equal(np.isinf(mu), np.isinf(want))
        np.testing.assert_allclose(mu[fin], want[fin], rtol=1e-8)


def test_auto_picks_the_iterative_method_above_the_dense_limit(monkeypatch):
    calls = []
    real = mfpt_module._mfpt

    def spy(*args, method, **kw):
        calls.append(method)
        return real(*args, method=method, **kw)

    monkeypatch.setattr(mfpt_module, "_mfpt", spy)
    P, terminal = trap_chain()
    mdp = chain_mdp(P, terminal, K=K_RAND)
    mj.mfpt(mdp, zeros_policy(12), 0)
    monkeypatch.setattr(mfpt_module.chain, "DENSE_MAX_STATES", 11)
    mj.mfpt(mdp, zeros_policy(12), 0)
    assert calls == ["dense", "block_gs"]


# ----------------------------------------------------------------------------------
# Monte Carlo


def simulate_first_passage(free, start_cell, goal_cell, slip, policy_of_cell, n, rng):
    """First passage times of n walks, sampled from the grid's definition."""
    moves = MOVES_2D
    A = len(moves)
    cells, index = grid_states(free)
    # next-cell table from the definition: nxt[s, b] = state after executing b
    nxt = np.array([[index[grid_move(free, c, m)] for m in moves] for c in cells])
    goal = index[tuple(goal_cell)]
    pol = np.array([policy_of_cell[c] for c in cells])
    pos = np.full(n, index[tuple(start_cell)])
    steps = np.zeros(n, np.int64)
    alive = pos != goal
    while alive.any():
        idx = np.flatnonzero(alive)
        act = pol[pos[idx]]
        slipped = rng.random(idx.size) < slip
        act = np.where(slipped, rng.integers(0, A, idx.size), act)
        pos[idx] = nxt[pos[idx], act]
        steps[idx] += 1
        alive = pos != goal
        assert steps.max() < 100_000
    return steps


def test_mfpt_agrees_with_monte_carlo_walks_on_a_slippery_grid():
    env = mj.GridWorld.from_ascii("S...\n.##.\n....\n#..G", slip=0.4)
    mdp = env.to_mdp(gamma=0.95)
    policy = np.asarray(mj.value_iteration(mdp, tol=1e-10).policy)
    mu = np.asarray(mj.mfpt(mdp, jnp.asarray(policy), env.goal))
    rng = np.random.default_rng(0)
    pol_of_cell = {env.cell_of(s): policy[s] for s in range(env.num_states)}
    z = 3.29  # two-sided 99.9 %
    for s in (env.start, env.state_of((2, 0)), env.state_of((0, 3))):
        steps = simulate_first_passage(
            env.free,
            env.cell_of(s),
            env.cell_of(env.goal),
            0.4,
            pol_of_cell,
            20_000,
            rng,
        )
        half = z * steps.std(ddof=1) / np.sqrt(steps.size)
        assert abs(steps.mean() - mu[s]) < half, (s, steps.mean(), mu[s], half)
        assert half < 0.05 * mu[s]  # the interval is tight enough to mean something


# ----------------------------------------------------------------------------------
# targets, order, dtypes, vmap, jit


def test_target_index_and_one_hot_mask_give_the_same_mfpt():
    P, terminal = trap_chain()
    mdp = chain_mdp(P, terminal, K=K_RAND)
    a = mj.mfpt(mdp, zeros_policy(12), 0)
    b = mj.mfpt(mdp, zeros_policy(12), jnp.arange(12) == 0)
    c = mj.mfpt(mdp, zeros_policy(12), np.int64(0))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)


def test_mfpt_order_sorts_by_mfpt_with_inf_last_and_ties_by_index():
    mu = jnp.array([3.0, jnp.inf, 1.0, 3.0, 0.0, jnp.inf, 1.0])
    order = mj.mfpt_order(mu)
    assert order.dtype == jnp.int32
    assert order.tolist() == [4, 2, 6, 0, 3, 1, 5]


def test_float32_mfpt_is_close_to_the_float64_oracle():
    env = mj.GridWorld.random((6, 6), obstacle_density=0.2, seed=4, slip=0.2)
    m64 = env.to_mdp(gamma=0.95)
    m32 = env.to_mdp(gamma=0.95, dtype=jnp.float32)
    policy = mj.value_iteration(m64, tol=1e-10).policy
    want = np.asarray(mj.mfpt(m64, policy, env.goal, method="dense"))
    fin = np.isfinite(want)
    for method in METHODS:
        mu = mj.mfpt(m32, policy, env.goal, method=method)
        assert mu.dtype == jnp.float32
        np.testing.assert_array_equal(np.isinf(mu), ~fin)
        np.testing.assert_allclose(np.asarray(mu)[fin], want[fin], rtol=1e-4)


def test_vmap_of_mfpt_over_chains_equals_a_loop(cases):
    mdps = [chain_mdp(P, t, K=K_RAND) for P, t, _ in cases[:4]]
    targets = jnp.stack([jnp.asarray(g) for _, _, g in cases[:4]])
    batch = jax.tree.map(lambda *x: jnp.stack(x), *mdps)
    pol = jnp.zeros((4, S_RAND), jnp.int32)
    for method in METHODS:
        got = jax.vmap(lambda m, p, g, k=method: mj.mfpt(m, p, g, method=k))(
            batch, pol, targets
        )
        for i, m in enumerate(mdps):
            want = mj.mfpt(m, pol[i], targets[i], method=method)
            np.testing.assert_allclose(got[i], want, rtol=1e-12)


def test_mfpt_traces_once_per_shape(cases):
    fn = mfpt_module._mfpt
    before = fn._cache_size()
    for (P, terminal, target), tol in zip(cases[:3], (1e-9, 1e-10, 1e-11), strict=True):
        mdp = chain_mdp(P, terminal, K=K_RAND + 1)  # a shape no other test uses
        mj.mfpt(
            mdp, zeros_policy(S_RAND), jnp.asarray(target), method="block_gs", tol=tol
        )
    assert fn._cache_size() == before + 1
