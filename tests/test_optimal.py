"""Optimal values and proper optimal policies (mfpt_jax.solvers.optimal), gamma <= 1.

Oracles: FrozenLake's own transition table (breadth-first search, a linear
program with scipy.optimize.linprog, rollouts of the Gymnasium env), NumPy value
iteration on random models, breadth-first distances on grids.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import can_reach, chain_of, oracle_policy_value, oracle_vi

import mfpt_jax as mj
from mfpt_jax.solvers import optimal

gym = pytest.importorskip("gymnasium")
linprog = pytest.importorskip("scipy.optimize").linprog


def frozen_lake(slippery):
    env = gym.make("FrozenLake-v1", is_slippery=slippery)
    return env, mj.TabularMDP.from_gymnasium(env.unwrapped, gamma=1.0)


def table_arrays(table, S, A):
    """Dense P [S, A, S] (terminated entries dropped: nothing is bootstrapped),
    expected reward [S, A] and the states entered with terminated=True."""
    P = np.zeros((S, A, S))
    r = np.zeros((S, A))
    done = np.zeros(S, bool)
    for s in range(S):
        for a in range(A):
            for p, t, rew, term in table[s][a]:
                r[s, a] += p * rew
                if term:
                    done[t] |= p > 0
                else:
                    P[s, a, t] += p
    return P, r, done


def rollout_returns(env, policy, episodes, seed, max_steps=10_000):
    """Undiscounted returns of `policy` in the Gymnasium env itself (unwrapped:
    no 100-step time limit)."""
    env = env.unwrapped
    out = []
    for i in range(episodes):
        s, _ = env.reset(seed=seed + i)
        total = 0.0
        for _ in range(max_steps):
            s, r, term, trunc, _ = env.step(int(policy[s]))
            total += r
            if term or trunc:
                break
        out.append(total)
    return np.array(out)


def test_deterministic_frozen_lake_at_gamma_1_is_one_wherever_the_goal_is_reachable():
    env, mdp = frozen_lake(slippery=False)
    table = env.unwrapped.P
    S, A = 16, 4
    goal = 15
    # "can reach the goal": breadth-first search over the table's moves; nothing
    # leaves a hole or the goal
    stops = np.array([c in b"HG" for c in env.unwrapped.desc.ravel()])
    P = np.zeros((S, S))
    for s in np.flatnonzero(~stops):
        for a in range(A):
            for p, t, _, _ in table[s][a]:
                P[s, t] = max(P[s, t], float(p > 0))
    reach = can_reach(P, np.arange(S) == goal) & ~stops
    v = np.asarray(mj.optimal_values(mdp))
    np.testing.assert_array_equal(v, np.where(reach, 1.0, 0.0))

    pi = np.asarray(mj.optimal_policy(mdp))
    returns = rollout_returns(env, pi, episodes=1, seed=0, max_steps=100)
    assert returns.tolist() == [1.0]  # deterministic: one rollout decides
    mu = np.asarray(mj.mfpt(mdp, jnp.asarray(pi), mdp.terminal))
    assert mu[0] == 6.0  # the shortest path: 6 moves on the 4x4 map


def test_slippery_frozen_lake_at_gamma_1_matches_a_linear_program():
    env, mdp = frozen_lake(slippery=True)
    S, A = 16, 4
    P, r, _ = table_arrays(env.unwrapped.P, S, A)
    # V* is the least V >= 0 with V >= r + P V for every pair (rewards >= 0)
    A_ub = (P - np.eye(S)[:, None, :]).reshape(S * A, S)
    lp = linprog(
        np.ones(S),
        A_ub=A_ub,
        b_ub=-r.reshape(-1),
        bounds=[(0, None)] * S,
        method="highs",
    )
    assert lp.success
    v = np.asarray(mj.optimal_values(mdp))
    np.testing.assert_allclose(v, lp.x, atol=1e-8)
    assert v[0] > 0.8  # the known ~0.82 success probability of the 4x4 map

    # the policy attains V* (exact linear solve) and ends every episode
    pi = np.asarray(mj.optimal_policy(mdp))
    Pp = chain_of(P, pi)
    live = Pp.sum(1) > 0
    vpi = np.zeros(S)
    vpi[live] = np.linalg.solve(
        np.eye(live.sum()) - Pp[np.ix_(live, live)], r[np.arange(S), pi][live]
    )
    np.testing.assert_allclose(vpi, lp.x, atol=1e-8)
    returns = rollout_returns(env, pi, episodes=1500, seed=1)
    se = np.sqrt(lp.x[0] * (1 - lp.x[0]) / returns.size)
    assert abs(returns.mean() - lp.x[0]) < 4 * se


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_discounted_models_match_numpy_value_iteration(seed):
    from conftest import random_dense_mdp

    rng = np.random.default_rng(seed)
    P, R, terminal = random_dense_mdp(rng, 7, 3, max_succ=3, n_terminal=2)
    gamma = 0.9
    mdp = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=gamma)
    want = oracle_vi(P, R, terminal, gamma)
    np.testing.assert_allclose(mj.optimal_values(mdp), want, atol=1e-9)
    pi = np.asarray(mj.optimal_policy(mdp))
    np.testing.assert_allclose(
        oracle_policy_value(P, R, terminal, gamma, pi), want, atol=1e-9
    )


GRID = """
S...#..
.##.#.#
.#..###
...#..G
"""


def bfs_moves(world):
    """Fewest moves from every state to the goal (inf if none), from the map."""
    cells = [c for c in np.ndindex(world.free.shape) if world.free[c]]
    index = {c: i for i, c in enumerate(cells)}
    dist = np.full(len(cells), np.inf)
    dist[world.goal] = 0
    frontier = [cells[world.goal]]
    d = 0
    while frontier:
        d += 1
        nxt = []
        for r, c in frontier:
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    j = index.get((r + dr, c + dc))
                    if j is not None and dist[j] == np.inf:
                        dist[j] = d
                        nxt.append(cells[j])
        frontier = nxt
    return dist


def test_undiscounted_grid_is_minus_inf_in_walled_off_cells_and_takes_shortest_paths():
    world = mj.GridWorld.from_ascii(GRID)
    mdp = world.to_mdp(gamma=1.0)
    d = bfs_moves(world)
    # d moves: d - 1 steps at -1, then the goal's +100; walled-off cells loop at -1
    want = np.where(np.isfinite(d), 100.0 - (d - 1), -np.inf)
    want[world.goal] = 0.0
    v = np.asarray(mj.optimal_values(mdp))
    np.testing.assert_allclose(v, want, atol=1e-9)
    assert np.isneginf(v).sum() == 3
    mu = np.asarray(mj.mfpt(mdp, mj.optimal_policy(mdp), mdp.terminal))
    np.testing.assert_array_equal(mu, d)


def test_a_zero_reward_task_that_cannot_terminate_is_worth_zero_not_minus_inf():
    # 0 <-> 1 on zero reward (no way out); 2 may pay -1 to end in 3 or stay for 0;
    # 4 pays +1 to enter 3 or bumps a wall for 0: the bump ties but never ends
    P = np.zeros((5, 2, 5))
    P[0, :, 1] = P[1, :, 0] = 1.0
    P[2, 0, 3] = P[2, 1, 2] = 1.0
    P[3, :, 3] = 1.0
    P[4, 0, 4] = P[4, 1, 3] = 1.0
    R = np.zeros((5, 2))
    R[2, 0] = -1.0
    R[4, 1] = 1.0
    mdp = mj.TabularMDP.from_dense(P, R, terminal=np.arange(5) == 3, gamma=1.0)
    assert np.asarray(mj.optimal_values(mdp)).tolist() == [0, 0, 0, 0, 1]
    pi = np.asarray(mj.optimal_policy(mdp))
    assert pi[2] == 1 and pi[4] == 1  # stay for 0 beats -1; 4 moves on, not bumps


def test_optimal_values_refuse_a_traced_model():
    _, mdp = frozen_lake(slippery=False)
    with pytest.raises(TypeError, match="concrete"):
        jax.jit(optimal.optimal_values)(mdp)
