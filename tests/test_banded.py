"""Banded Gauss-Seidel and hop-level sweep orders against NumPy loops, Python
breadth-first search, the exact one-state-at-a-time sweep and analytic cases."""

import functools
from collections import deque

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import grid_dense, oracle_q, oracle_vi, random_dense_mdp

import mfpt_jax as mj
from mfpt_jax.solvers import backup, levels, sweeps, vi

S, A, K, GAMMA = 8, 3, 3, 0.9


@pytest.fixture(scope="module")
def random_mdp():
    P, R, terminal = random_dense_mdp(np.random.default_rng(5), S, A, K)
    return (
        P,
        R,
        terminal,
        mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=GAMMA),
    )


def maze():
    free = np.ones((6, 7), bool)
    free[1, 1:5] = free[3, 2:6] = free[4:6, 4] = False
    env = mj.GridWorld.from_array(free, (0, 0), (5, 6), slip=0.1)
    P, R, terminal = grid_dense(free, (5, 6), 0.1, 100.0, -1.0)
    return env, P, R, terminal


def numpy_block_sweep(P, R, terminal, gamma, V, order, size):
    """One sweep over `order` in blocks of `size`: each block is backed up from
    the values before it (earlier blocks new, its own and later ones old)."""
    V = V.copy()
    for lo in range(0, len(order), size):
        block = order[lo : lo + size]
        V[block] = oracle_q(P, R, terminal, gamma, V)[block].max(1)
    return V


def python_bfs(P, target):
    """Hops from each state to `target` in the graph of every action (-1: none)."""
    n = P.shape[0]
    preds = [set() for _ in range(n)]
    for s, _, t in zip(*np.nonzero(P), strict=True):
        if s != t and s != target:
            preds[t].add(s)
    dist = np.full(n, -1)
    dist[target] = 0
    todo = deque([target])
    while todo:
        t = todo.popleft()
        for s in preds[t]:
            if dist[s] < 0:
                dist[s] = dist[t] + 1
                todo.append(s)
    return dist


# ----------------------------------------------------------------------------------
# the banded kernel


@pytest.mark.parametrize("size", [1, 3, S])
def test_banded_gauss_seidel_backs_up_each_block_from_the_values_before_it(
    random_mdp, size
):
    P, R, terminal, mdp = random_mdp
    order = np.random.default_rng(2).permutation(S)
    V = np.zeros(S)
    for _ in range(3):
        V = numpy_block_sweep(P, R, terminal, GAMMA, V, order, size)
    sol = mj.gauss_seidel(mdp, order=order, max_sweeps=3, tol=1e-300, band_size=size)
    np.testing.assert_allclose(sol.values, V, atol=1e-12)


@pytest.mark.parametrize("gamma", [0.95, 1.0])
def test_banded_sweeps_with_state_rewards_back_up_each_block_as_the_oracle(gamma):
    # grid rewards depend on the state entered only: the sweep carries
    # rho + gamma V instead of V, and reads V and |dV| back from it
    env, P, R, terminal = maze()
    mdp = env.to_mdp(gamma=gamma)
    assert backup.model_info(mdp)[0].state_reward
    n = env.num_states
    order = np.random.default_rng(4).permutation(n)
    v0 = np.linspace(-30.0, 60.0, n) * ~terminal
    for size in (2, 7, n):
        V = v0.copy()
        for _ in range(3):
            V = numpy_block_sweep(P, R, terminal, gamma, V, order, size)
        sol = mj.gauss_seidel(
            mdp, order=order, max_sweeps=3, tol=1e-300, band_size=size, v0=v0
        )
        np.testing.assert_allclose(sol.values, V, atol=1e-10, err_msg=str(size))
        # the stopping test reads |dV| back from the carried vector
        last = numpy_block_sweep(P, R, terminal, gamma, V, order, size)
        one_more = mj.gauss_seidel(
            mdp, order=order, max_sweeps=4, tol=1e-300, band_size=size, v0=v0
        )
        np.testing.assert_allclose(
            float(one_more.residual), np.max(np.abs(last - V)), rtol=1e-6
        )


def test_banded_gauss_seidel_leaves_states_missing_from_the_order_alone(random_mdp):
    P, R, terminal, mdp = random_mdp
    order = np.array([6, 1, 4, 0, 2])  # 3, 5 and 7 are never updated
    v0 = np.linspace(-3.0, 4.0, S) * ~terminal
    want = numpy_block_sweep(P, R, terminal, GAMMA, v0, order, 2)
    sol = mj.gauss_seidel(
        mdp, order=order, max_sweeps=1, tol=1e-300, band_size=2, v0=v0
    )
    np.testing.assert_allclose(sol.values, want, atol=1e-12)


def test_banded_prioritized_vi_blocks_each_sweep_by_the_last_changes(random_mdp):
    P, R, terminal, mdp = random_mdp
    V, priority = np.zeros(S), np.zeros(S)
    for _ in range(3):
        order = np.argsort(-priority, kind="stable")
        new = numpy_block_sweep(P, R, terminal, GAMMA, V, order, 3)
        V, priority = new, np.abs(new - V)
    sol = mj.prioritized_vi(mdp, max_sweeps=3, tol=1e-300, band_size=3)
    np.testing.assert_allclose(sol.values, V, atol=1e-12)


# ----------------------------------------------------------------------------------
# hop levels


@functools.partial(jax.jit, static_argnames=("window", "colours"))
def _search_levels(bk, target, policy, window, colours):
    n = target.shape[0]
    g = levels.graph(bk, target, 1)
    if policy is None:  # no main successors: the model's graph only
        main = (jnp.full(n + 1, n, jnp.int32), jnp.full(n + 1, -1, jnp.int32))
    else:
        main = levels.main_successor(bk, policy)
    b, level, _ = levels.level_bands(
        g,
        main,
        window=window,
        colours=colours,
        num_windows=sweeps.num_windows(n, window, colours),
        search_window=window,
        num_slots=levels.slots(bk)[0].shape[0],
    )
    return b, level[:n], main


def search_levels(env, policy=None, window=4, colours=1000):
    """(bands, level [S], main successors) of the maze's hop-level order."""
    mdp = env.to_mdp(gamma=0.95)
    bk = backup.prepare(mdp, *backup.model_info(mdp))
    target = jnp.arange(env.num_states) == env.goal
    if policy is not None:
        policy = jnp.asarray(policy, jnp.int32)
    b, level, main = _search_levels(bk, target, policy, window, colours)
    return b, np.asarray(level), main


def windows_of(b):
    starts = np.asarray(b.starts)[: int(b.count) + 1]
    order = np.asarray(b.order)
    return [order[a:e] for a, e in zip(starts[:-1], starts[1:], strict=True)]


def test_level_bands_are_the_breadth_first_distances_of_the_model_graph():
    env, P, _, _ = maze()
    dist = python_bfs(P, env.goal)
    b, level, _ = search_levels(env)
    reach = dist >= 0
    np.testing.assert_array_equal(level[reach], dist[reach])
    order = np.asarray(b.order)
    assert sorted(order) == list(range(env.num_states))
    key = np.where(reach, dist, dist.max() + 1)[order]  # unreachable ones last
    assert np.all(np.diff(key) >= 0)
    for w in windows_of(b):  # a window is part of one level, at most 4 states
        assert 0 < len(w) <= 4 and len(set(key[np.isin(order, w)])) == 1


def test_colour_bands_group_levels_modulo_c_and_reverse_reverses_them():
    env, P, _, _ = maze()
    dist = python_bfs(P, env.goal)
    b, _, _ = search_levels(env, colours=3)
    colour = {s: (d % 3 if d >= 0 else 3) for s, d in enumerate(dist)}
    seq = [colour[s] for s in np.asarray(b.order)]
    assert seq == sorted(seq)
    for w in windows_of(b):
        assert len({colour[s] for s in w}) == 1
    r = levels.reverse(b)
    np.testing.assert_array_equal(r.order, np.asarray(b.order)[::-1])
    assert [sorted(w) for w in windows_of(r)] == [sorted(w) for w in windows_of(b)][
        ::-1
    ]


def test_levels_follow_the_main_successor_of_the_policy_first():
    env, P, R, terminal = maze()
    vstar = oracle_vi(P, R, terminal, 0.95)
    policy = oracle_q(P, R, terminal, 0.95, vstar).argmax(1)
    a, b = env.state_of((0, 0)), env.state_of((0, 1))
    policy[a], policy[b] = 2, 6  # east, west: a cycle, so these follow later
    _, level, main = search_levels(env, policy)
    main = np.asarray(main[0][:-1])

    def hops(s):  # along the main successors, or None if they do not get there
        seen = set()
        n = 0
        while s != env.goal:
            if s in seen or s == env.num_states:
                return None
            seen.add(s)
            s, n = main[s], n + 1
        return n

    chain = [hops(s) for s in range(env.num_states)]
    on_tree = [s for s, h in enumerate(chain) if h is not None]
    assert len(on_tree) > env.num_states // 2
    assert all(level[s] == chain[s] for s in on_tree)
    others = [s for s, h in enumerate(chain) if h is None]
    assert others and level[others].min() > max(chain[s] for s in on_tree)


# ----------------------------------------------------------------------------------
# MFPT-VI: orders, fixed point, sweeps


def tol_bound(tol, gamma):
    """||V - V*|| <= gamma / (1 - gamma) * (last change) for any gamma-contraction
    sweep (Jacobi, Gauss-Seidel, banded)."""
    return tol * gamma / (1 - gamma) + 1e-9


@pytest.mark.slow  # six compiles
def test_every_sweep_order_and_band_size_reaches_the_same_fixed_point():
    env, P, R, terminal = maze()
    mdp = env.to_mdp(gamma=0.95)
    vstar = oracle_vi(P, R, terminal, 0.95)
    q_star = oracle_q(P, R, terminal, 0.95, vstar)
    tol = 1e-8
    vi_sol = mj.value_iteration(mdp, tol=tol)
    runs = {
        "mfpt": mj.mfpt_vi(mdp, env.goal, tol=tol),
        "reverse": mj.mfpt_vi(mdp, env.goal, tol=tol, order="reverse"),
        "index": mj.mfpt_vi(mdp, env.goal, tol=tol, order="index"),
        "random": mj.mfpt_vi(
            mdp, env.goal, tol=tol, order="random", key=jax.random.key(3)
        ),
        "exact": mj.mfpt_vi(mdp, env.goal, tol=tol, band_size=1),
        "blocks": mj.mfpt_vi(mdp, env.goal, tol=tol, band_size=4),
    }
    for name, sol in runs.items():
        assert bool(sol.converged), name
        np.testing.assert_allclose(
            sol.values, vstar, atol=tol_bound(tol, 0.95), err_msg=name
        )
        # the greedy action is optimal (equal-valued actions may differ from VI's)
        taken = q_star[np.arange(len(vstar)), np.asarray(sol.policy)]
        assert np.all(taken >= q_star.max(1) - 2 * tol_bound(tol, 0.95)), name
    assert int(runs["mfpt"].sweeps) < int(vi_sol.sweeps)


def test_mfpt_order_settles_a_corridor_in_one_sweep_and_reverse_needs_its_length():
    length = 12
    env = mj.GridWorld.from_ascii("S" + "." * (length - 2) + "G")
    mdp = env.to_mdp(gamma=0.9)
    # from the lower bound, a sweep from the goal outwards gives every cell its
    # value from the cell before it: one sweep settles, a second one confirms;
    # from the far end each sweep moves the news one cell on
    forward = mj.mfpt_vi(mdp, env.goal, tol=1e-12)
    backward = mj.mfpt_vi(mdp, env.goal, tol=1e-12, order="reverse")
    d = np.arange(length - 1, 0, -1)
    want = -(1 - 0.9 ** (d - 1)) / (1 - 0.9) + 0.9 ** (d - 1) * 100.0
    np.testing.assert_allclose(forward.values[:-1], want, atol=1e-9)
    np.testing.assert_allclose(backward.values[:-1], want, atol=1e-9)
    assert int(forward.sweeps) == 2
    assert int(backward.sweeps) >= length - 1


@pytest.mark.slow  # four compiles
def test_mfpt_order_needs_fewer_sweeps_than_reverse_or_jacobi_on_a_slippery_grid():
    env = mj.GridWorld.from_array(np.ones((16, 16), bool), (0, 0), (15, 15), slip=0.1)
    mdp = env.to_mdp(gamma=0.99)
    forward = mj.mfpt_vi(mdp, env.goal, tol=1e-6)
    backward = mj.mfpt_vi(mdp, env.goal, tol=1e-6, order="reverse")
    jacobi = mj.value_iteration(mdp, tol=1e-6)
    exact = mj.mfpt_vi(mdp, env.goal, tol=1e-6, band_size=1)
    assert int(forward.sweeps) < int(backward.sweeps)
    assert int(forward.sweeps) < int(jacobi.sweeps)
    # the bands give up little propagation against the exact sweep
    assert int(forward.sweeps) <= int(exact.sweeps) + 5
    bound = 2 * tol_bound(1e-6, 0.99)
    np.testing.assert_allclose(forward.values, exact.values, atol=bound)
    np.testing.assert_allclose(forward.values, jacobi.values, atol=bound)


def test_the_exact_index_order_is_plain_gauss_seidel_in_index_order(random_mdp):
    _, _, terminal, mdp = random_mdp
    target = int(np.flatnonzero(terminal)[0])
    v0 = np.linspace(-2.0, 2.0, S)
    a = mj.mfpt_vi(mdp, target, order="index", band_size=1, tol=1e-10, v0=v0)
    b = mj.gauss_seidel(mdp, tol=1e-10, v0=v0)
    assert int(a.sweeps) == int(b.sweeps)
    np.testing.assert_allclose(a.values, b.values, atol=1e-12)


def test_a_random_order_is_reproducible_by_key_and_depends_on_it():
    env, *_ = maze()
    mdp = env.to_mdp(gamma=0.95)

    def one(seed):
        return mj.mfpt_vi(
            mdp,
            env.goal,
            order="random",
            key=jax.random.key(seed),
            max_sweeps=1,
            band_size=1,
            tol=1e-300,
        ).values

    np.testing.assert_array_equal(one(0), one(0))
    assert not np.allclose(one(0), one(1))


def test_the_default_start_is_a_lower_bound_of_v_star(random_mdp):
    P, R, terminal, mdp = random_mdp
    vstar = oracle_vi(P, R, terminal, GAMMA)
    bk = backup.prepare(mdp, *backup.model_info(mdp))
    low = np.asarray(sweeps.lower_start(bk))
    assert np.all(low <= vstar + 1e-12)
    assert np.all(low[terminal] == 0)
    # the worst expected reward of a step from a live state
    worst = min(0.0, np.einsum("sat,sat->sa", P, R)[~terminal].min())
    np.testing.assert_allclose(low[~terminal], worst / (1 - GAMMA))
    at_one = sweeps.lower_start(bk._replace(gamma=jnp.array(1.0)))
    assert np.all(np.asarray(at_one) == 0)


# ----------------------------------------------------------------------------------
# bad input


@pytest.fixture
def no_tracing(monkeypatch):
    def traced(*args, **kwargs):
        raise AssertionError("reached the jitted core before validation failed")

    for name in ("_gauss_seidel", "_prioritized_vi", "_mfpt_vi"):
        monkeypatch.setattr(vi, name, traced)


def test_sweep_options_are_checked_before_tracing(random_mdp, no_tracing):
    *_, mdp = random_mdp
    with pytest.raises(ValueError, match="order must be one of"):
        mj.mfpt_vi(mdp, 0, order="sideways")
    with pytest.raises(ValueError, match="order='random' needs a key"):
        mj.mfpt_vi(mdp, 0, order="random")
    with pytest.raises(TypeError, match="key must be a jax.random.key"):
        mj.mfpt_vi(mdp, 0, order="random", key=np.zeros(3, np.uint32))
    with pytest.raises(ValueError, match="band_size must be an int >= 1"):
        mj.mfpt_vi(mdp, 0, band_size=0)
    with pytest.raises(TypeError, match="band_size must be an int"):
        mj.gauss_seidel(mdp, band_size=2.0)
    with pytest.raises(ValueError, match="band_size must be an int >= 1"):
        mj.prioritized_vi(mdp, band_size=-1)
    with pytest.raises(ValueError, match="lists each state at most once"):
        mj.gauss_seidel(mdp, order=np.array([0, 1, 1]), band_size=2)
    with pytest.raises(ValueError, match="mfpt_every must be an int >= 1"):
        mj.mfpt_vi(mdp, 0, mfpt_every=0)
