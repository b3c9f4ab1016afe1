"""Chain reachability and linear solves against plain Python/NumPy."""

import jax
import jax.numpy as jnp
import numpy as np
from conftest import can_reach, hit_probability, random_chain, successor_lists

from mfpt_jax import chain

S, K = 10, 3

# jitted once here: eager calls would compile the while loops on every call
reaches = jax.jit(chain.reaches)
almost_sure = jax.jit(chain.almost_sure)
solve_dense = jax.jit(chain.solve_dense)
solve_iterative = jax.jit(chain.solve_iterative, static_argnames=("max_iters",))


def chains(n=12, seed=0):
    rng = np.random.default_rng(seed)
    for i in range(n):
        P = random_chain(rng, S, K)
        if i % 2:  # an absorbing trap
            t = rng.integers(S)
            P[t] = 0
            P[t, t] = 1
        seed_mask = np.zeros(S, bool)
        seed_mask[rng.choice(S, size=1 + i % 3, replace=False)] = True
        yield P, seed_mask


def test_reaches_matches_breadth_first_search():
    for P, seed_mask in chains():
        nxt, prob = successor_lists(P, K)
        got = np.asarray(reaches(nxt, prob, jnp.asarray(seed_mask)))
        np.testing.assert_array_equal(got, can_reach(P, seed_mask))


def test_reaches_ignores_padding_slots_with_zero_probability():
    P = np.eye(S)
    nxt, prob = successor_lists(P, K)
    nxt = nxt.at[:, 1:].set(0)  # padding points at state 0 with prob 0
    got = reaches(nxt, prob, jnp.arange(S) == 0)
    assert np.asarray(got).tolist() == [True] + [False] * (S - 1)


def test_almost_sure_is_where_the_hitting_probability_is_one():
    seen_partial = False
    for P, target in chains(seed=1):
        Pa = P.copy()
        Pa[target] = 0
        Pa[target, np.flatnonzero(target)] = 1  # target absorbing, as in mfpt
        h = hit_probability(Pa, target)
        nxt, prob = successor_lists(Pa, K)
        got = np.asarray(almost_sure(nxt, prob, jnp.asarray(target)))
        np.testing.assert_array_equal(got, h > 1 - 1e-12)
        seen_partial |= bool(np.any((h > 1e-9) & (h < 1 - 1e-9)))
    assert seen_partial


def test_dense_and_iterative_solves_match_numpy():
    rng = np.random.default_rng(2)
    for P, _ in chains(n=4, seed=3):
        nxt, prob = successor_lists(P, K)
        active = rng.random(S) < 0.7
        b = rng.normal(size=S)
        c = 0.9
        A = np.eye(S) - c * np.where(active[:, None], P, 0)
        want = np.linalg.solve(A, np.where(active, b, 0))
        act = jnp.asarray(active)
        dense = solve_dense(nxt, prob, jnp.asarray(b), act, c)
        np.testing.assert_allclose(dense, want, rtol=1e-12, atol=1e-12)
        x, iters, delta = solve_iterative(
            nxt, prob, jnp.asarray(b), act, c, tol=1e-13, max_iters=100_000
        )
        np.testing.assert_allclose(x, want, rtol=1e-10, atol=1e-10)
        assert 0 < int(iters) < 100_000 and float(delta) <= 1e-13
        assert float(chain.residual(nxt, prob, jnp.asarray(b), act, c, x)) < 1e-11
        assert np.all(np.asarray(x)[~active] == 0)
