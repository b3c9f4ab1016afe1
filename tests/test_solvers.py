"""Exact solvers against NumPy value iteration, analytic cases and plain loops."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    absorbing,
    chain_of,
    oracle_mfpt,
    oracle_policy_value,
    oracle_q,
    oracle_vi,
    random_dense_mdp,
)

import mfpt_jax as mj
from mfpt_jax.solvers import vi

S, A, K, GAMMA = 8, 3, 3, 0.9  # the random-MDP shape: one compile per solver


def padded_mdp(P, R, terminal, gamma=GAMMA):
    """from_dense, padded to K successors so every random MDP has one shape."""
    m = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=gamma)
    pad = K - m.num_successors
    widen = lambda x: jnp.pad(x, ((0, 0), (0, 0), (0, pad)))  # noqa: E731
    return m._replace(
        next_state=widen(m.next_state), prob=widen(m.prob), reward=widen(m.reward)
    )


@pytest.fixture(scope="module")
def random_mdps():
    rng = np.random.default_rng(0)
    out = []
    for _ in range(4):
        P, R, terminal = random_dense_mdp(rng, S, A, max_succ=K, n_terminal=1)
        out.append((P, R, terminal, padded_mdp(P, R, terminal)))
    return out


def solve_all(mdp, target, tol):
    return {
        "value_iteration": mj.value_iteration(mdp, tol=tol),
        "gauss_seidel": mj.gauss_seidel(mdp, tol=tol),
        "prioritized_vi": mj.prioritized_vi(mdp, tol=tol),
        "mfpt_vi": mj.mfpt_vi(mdp, target, tol=tol),
        "mfpt_vi_every_3": mj.mfpt_vi(mdp, target, tol=tol, mfpt_every=3),
    }


# ----------------------------------------------------------------------------------
# agreement with the NumPy oracle


def test_every_solver_agrees_with_numpy_value_iteration_on_random_mdps(random_mdps):
    for P, R, terminal, mdp in random_mdps:
        vstar = oracle_vi(P, R, terminal, GAMMA)
        target = int(np.flatnonzero(terminal)[0])
        for name, sol in solve_all(mdp, target, tol=1e-11).items():
            assert bool(sol.converged), name
            np.testing.assert_allclose(sol.values, vstar, atol=1e-8, err_msg=name)
            np.testing.assert_allclose(
                sol.q, oracle_q(P, R, terminal, GAMMA, vstar), atol=1e-8, err_msg=name
            )
            # the greedy policy is optimal
            v_pi = oracle_policy_value(P, R, terminal, GAMMA, np.asarray(sol.policy))
            np.testing.assert_allclose(v_pi, vstar, atol=1e-8, err_msg=name)


GRIDS = {
    "2d": ("S..#.\n.#...\n.#.#.\n...#G", 0.1),
    "3d": ("S..\n.#.\n...\n\n.#.\n##.\n...\n\n...\n.#.\n..G", 0.2),
}


@pytest.mark.parametrize("name", sorted(GRIDS))
def test_every_solver_agrees_with_numpy_value_iteration_on_slippery_grids(name):
    text, slip = GRIDS[name]
    env = mj.GridWorld.from_ascii(text, slip=slip)
    mdp = env.to_mdp(gamma=0.95)
    P, R = (np.asarray(x) for x in mdp.to_dense())
    terminal = np.asarray(mdp.terminal)
    vstar = oracle_vi(P, R, terminal, 0.95)
    for solver, sol in solve_all(mdp, env.goal, tol=1e-10).items():
        assert bool(sol.converged), solver
        np.testing.assert_allclose(sol.values, vstar, atol=1e-7, err_msg=solver)
        v_pi = oracle_policy_value(P, R, terminal, 0.95, np.asarray(sol.policy))
        np.testing.assert_allclose(v_pi, vstar, atol=1e-7, err_msg=solver)


def test_float32_solvers_are_close_to_the_float64_oracle_and_find_the_optimal_policy():
    text, slip = GRIDS["2d"]
    env = mj.GridWorld.from_ascii(text, slip=slip)
    m64 = env.to_mdp(gamma=0.95)
    m32 = env.to_mdp(gamma=0.95, dtype=jnp.float32)
    P, R = (np.asarray(x) for x in m64.to_dense())
    terminal = np.asarray(m64.terminal)
    vstar = oracle_vi(P, R, terminal, 0.95)
    for solver, sol in solve_all(m32, env.goal, tol=1e-4).items():
        assert sol.values.dtype == jnp.float32 and sol.q.dtype == jnp.float32
        assert bool(sol.converged), solver
        np.testing.assert_allclose(sol.values, vstar, rtol=1e-4, atol=3e-3)
        v_pi = oracle_policy_value(P, R, terminal, 0.95, np.asarray(sol.policy))
        np.testing.assert_allclose(v_pi, vstar, atol=1e-6, err_msg=solver)


def test_value_iteration_in_a_corridor_gives_the_discounted_return_in_closed_form():
    env = mj.GridWorld.from_ascii("S.....G", goal_reward=10.0, step_reward=-1.0)
    gamma = 0.9
    sol = mj.value_iteration(env.to_mdp(gamma=gamma), tol=1e-12)
    # d steps from the goal: d - 1 step rewards, then the goal reward
    d = np.arange(6, 0, -1)
    want = -(1 - gamma ** (d - 1)) / (1 - gamma) + gamma ** (d - 1) * 10.0
    np.testing.assert_allclose(sol.values[:-1], want, atol=1e-10)
    assert sol.values[-1] == 0
    # in a one-row corridor NE and SE leave the grid and stay: E is the only way
    assert np.asarray(sol.policy[:-1]).tolist() == [2] * 6


# ----------------------------------------------------------------------------------
# the solvers' loops against plain NumPy loops


def numpy_sweep(P, R, terminal, gamma, V, order):
    V = V.copy()
    change = np.zeros_like(V)
    for s in order:
        new = (
            0.0 if terminal[s] else np.max(gamma * (P[s] @ V) + np.sum(P[s] * R[s], 1))
        )
        change[s] = abs(new - V[s])
        V[s] = new
    return V, change


def test_gauss_seidel_sweeps_in_place_in_the_given_order(random_mdps):
    P, R, terminal, mdp = random_mdps[0]
    order = np.random.default_rng(1).permutation(S)
    V = np.zeros(S)
    for n in (1, 2, 3):
        V, change = numpy_sweep(P, R, terminal, GAMMA, V, order)
        if n == 2:
            continue  # each max_sweeps is a compile
        sol = mj.gauss_seidel(mdp, order=jnp.asarray(order), max_sweeps=n, tol=1e-300)
        np.testing.assert_allclose(sol.values, V, atol=1e-13)
        assert int(sol.sweeps) == n
        np.testing.assert_allclose(sol.residual, change.max(), atol=1e-13)


def test_prioritized_vi_orders_each_sweep_by_the_last_changes(random_mdps):
    P, R, terminal, mdp = random_mdps[1]
    V, priority = np.zeros(S), np.zeros(S)
    for n in (1, 2, 3, 4):
        order = np.argsort(-priority, kind="stable")
        V, priority = numpy_sweep(P, R, terminal, GAMMA, V, order)
        if n in (2, 3):
            continue  # each max_sweeps is a compile
        sol = mj.prioritized_vi(mdp, max_sweeps=n, tol=1e-300)
        np.testing.assert_allclose(sol.values, V, atol=1e-13)


def test_mfpt_vi_sweeps_in_increasing_mfpt_order_of_the_greedy_policy(random_mdps):
    P, R, terminal, mdp = random_mdps[2]
    target = np.zeros(S, bool)
    target[np.flatnonzero(terminal)[0]] = True
    V = np.zeros(S)
    for n in (1, 2, 3, 4):
        pol = oracle_q(P, R, terminal, GAMMA, V).argmax(1)
        mu = oracle_mfpt(absorbing(chain_of(P, pol), terminal | target), target)
        order = np.argsort(mu, kind="stable")
        V, _ = numpy_sweep(P, R, terminal, GAMMA, V, order)
        if n in (2, 3):
            continue  # each max_sweeps is a compile
        sol = mj.mfpt_vi(
            mdp,
            jnp.asarray(target),
            max_sweeps=n,
            tol=1e-300,
            v0=np.zeros(S),
            band_size=1,  # the exact sweep
            mfpt_every=1,
        )
        np.testing.assert_allclose(sol.values, V, atol=1e-12)


# ----------------------------------------------------------------------------------
# analytic: one MFPT-ordered sweep solves a deterministic grid


@pytest.mark.parametrize(
    "text,v0",
    [
        ("S....\n.....\n....G", 0.0),  # V* > 0 everywhere: v0 = 0 is a lower bound
        ("S.#......\n..#.####.\n..#....#.\n....##.#G", -1e3),  # deep maze, v0 low
    ],
)
def test_one_mfpt_ordered_gauss_seidel_sweep_reaches_v_star_on_a_deterministic_grid(
    text, v0
):
    env = mj.GridWorld.from_ascii(text)
    mdp = env.to_mdp(gamma=0.99)
    P, R = (np.asarray(x) for x in mdp.to_dense())
    terminal = np.asarray(mdp.terminal)
    vstar = oracle_vi(P, R, terminal, 0.99)
    assert vstar.min() >= v0
    policy = mj.greedy(mdp, jnp.asarray(vstar))
    mu = mj.mfpt(mdp, policy, env.goal)
    assert np.isfinite(np.asarray(mu)).all()
    v0 = jnp.full(env.num_states, v0)
    one = mj.gauss_seidel(mdp, order=mj.mfpt_order(mu), max_sweeps=1, v0=v0)
    np.testing.assert_allclose(one.values, vstar, atol=1e-10)
    # ... which index order does not do
    plain = mj.gauss_seidel(mdp, max_sweeps=1, v0=v0)
    assert np.max(np.abs(np.asarray(plain.values) - vstar)) > 1.0


# ----------------------------------------------------------------------------------
# Solution bookkeeping


def test_solution_counts_sweeps_and_backups_and_reports_non_convergence(random_mdps):
    P, R, terminal, mdp = random_mdps[0]
    live = int((~terminal).sum())
    for name, sol in solve_all(mdp, int(np.flatnonzero(terminal)[0]), 1e-9).items():
        assert int(sol.backups) == int(sol.sweeps) * live * A, name
        assert float(sol.residual) <= 1e-9
    cut = mj.value_iteration(mdp, tol=1e-9, max_sweeps=3)
    assert int(cut.sweeps) == 3 and not bool(cut.converged)
    assert float(cut.residual) > 1e-9
    np.testing.assert_allclose(
        cut.q, oracle_q(P, R, terminal, GAMMA, cut.values), atol=1e-13
    )
    assert np.asarray(cut.policy).tolist() == np.asarray(cut.q).argmax(1).tolist()


def test_a_warm_start_at_v_star_converges_in_one_sweep(random_mdps):
    P, R, terminal, mdp = random_mdps[3]
    vstar = oracle_vi(P, R, terminal, GAMMA, tol=1e-15)
    for fn in (mj.value_iteration, mj.gauss_seidel, mj.prioritized_vi):
        sol = fn(mdp, tol=1e-9, v0=jnp.asarray(vstar))
        assert int(sol.sweeps) == 1
    sol = mj.mfpt_vi(mdp, int(np.flatnonzero(terminal)[0]), tol=1e-9, v0=vstar)
    assert int(sol.sweeps) == 1


# ----------------------------------------------------------------------------------
# vmap and jit


def test_vmap_of_each_public_solver_over_mdps_equals_a_loop(random_mdps):
    mdps = [m for *_, m in random_mdps]
    targets = jnp.array([int(np.flatnonzero(t)[0]) for _, _, t, _ in random_mdps])
    batch = jax.tree.map(lambda *x: jnp.stack(x), *mdps)
    solvers = {
        "value_iteration": lambda m, g: mj.value_iteration(m, tol=1e-10),
        "gauss_seidel": lambda m, g: mj.gauss_seidel(m, tol=1e-10),
        "prioritized_vi": lambda m, g: mj.prioritized_vi(m, tol=1e-10),
        "mfpt_vi": lambda m, g: mj.mfpt_vi(m, g, tol=1e-10),
    }
    for name, fn in solvers.items():
        got = jax.vmap(fn)(batch, targets)
        for i, m in enumerate(mdps):
            want = fn(m, targets[i])
            for field in ("values", "q", "policy", "sweeps", "backups", "converged"):
                np.testing.assert_allclose(
                    getattr(got, field)[i],
                    getattr(want, field),
                    atol=1e-12,
                    err_msg=f"{name}.{field}",
                )


def test_vmap_of_the_internal_loop_over_a_batched_mdp_equals_a_loop(random_mdps):
    mdps = [m for *_, m in random_mdps]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *mdps)
    v0 = jnp.zeros(S)
    run = lambda m: vi._value_iteration(m, v0, 1e-10, max_sweeps=10_000)  # noqa: E731
    got = jax.vmap(run)(batch)
    for i, m in enumerate(mdps):
        np.testing.assert_allclose(got.values[i], run(m).values, atol=1e-12)


def test_solvers_trace_once_per_shape(random_mdps):
    # a shape no other test uses: S = 8, A = 3, K = 4
    widen = lambda x: jnp.pad(x, ((0, 0), (0, 0), (0, 1)))  # noqa: E731
    mdps = [
        m._replace(
            next_state=widen(m.next_state), prob=widen(m.prob), reward=widen(m.reward)
        )
        for *_, m in random_mdps[:3]
    ]
    jitted = [vi._value_iteration, vi._gauss_seidel, vi._prioritized_vi, vi._mfpt_vi]
    before = [f._cache_size() for f in jitted]
    for m, tol in zip(mdps, (1e-6, 1e-8, 1e-10), strict=True):
        target = int(np.flatnonzero(np.asarray(m.terminal))[0])
        mj.value_iteration(m, tol=tol)
        mj.gauss_seidel(m, tol=tol)
        mj.prioritized_vi(m, tol=tol)
        mj.mfpt_vi(m, target, tol=tol)
    assert [f._cache_size() for f in jitted] == [b + 1 for b in before]
