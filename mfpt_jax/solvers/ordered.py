"""The jitted loops of the ordered solvers: Gauss-Seidel in a given order,
prioritized sweeps and MFPT-VI (their public entry points, with the argument
checks, are in `solvers.vi`).

Each has an exact path (one state at a time: the in-place sweep, the reference)
and a banded path (`solvers.banded`: blocks of the order, or the hop levels of
`solvers.levels`, backed up as one vectorised step each).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax

from mfpt_jax.mdp import TabularMDP
from mfpt_jax.solvers import backup, banded, levels, sweeps
from mfpt_jax.solvers.mfpt import _mfpt, mfpt_order
from mfpt_jax.solvers.solution import finish

# ----------------------------------------------------------------------------------
# the one-state-at-a-time sweep (the reference)


def expected_reward(mdp: TabularMDP) -> jax.Array:
    """sum_k prob * reward: [S, A]. The sweeps read it instead of `reward`
    (measured 4x faster Jacobi sweeps at 10^5 states with K = 9)."""
    return jnp.sum(mdp.prob * mdp.reward, -1)


def _backup_and_old(mdp, rbar, v, s):
    # One gather reads the successors' values AND v[s]: with a separate read of
    # v[s], XLA CPU copied the whole of V on every step of the scan (measured
    # 4.5 us instead of ~0.15 us per state at 10^4 states).
    nxt = mdp.next_state[s]  # [A, K]
    vals = jnp.take(v, jnp.append(nxt.reshape(-1), s), mode="clip")
    succ = vals[:-1].reshape(nxt.shape)
    q = rbar[s] + mdp.gamma * jnp.sum(mdp.prob[s] * succ, -1)
    return jnp.where(mdp.terminal[s], 0.0, q.max()), vals[-1]


def gs_sweep(mdp: TabularMDP, v: jax.Array, order: jax.Array, rbar=None):
    """One in-place Gauss-Seidel sweep over `order` (later states see earlier
    updates), one state at a time: the reference the faster sweeps are tested
    against. `rbar` is `expected_reward(mdp)` if the caller has it.

    Equals::

        for s in order:
            new = max_a Q(s, a; V); change[s] = |new - V[s]|; V[s] = new

    Returns:
      (V [S], change [S]: |dV| of each state in this sweep).
    """

    rbar = expected_reward(mdp) if rbar is None else rbar

    def step(carry, s):
        v, change = carry
        new, old = _backup_and_old(mdp, rbar, v, s)
        v = lax.dynamic_update_index_in_dim(v, new, s, 0)
        change = lax.dynamic_update_index_in_dim(change, jnp.abs(new - old), s, 0)
        return (v, change), None

    (v, change), _ = lax.scan(step, (v, jnp.zeros_like(v)), order)
    return v, change


# ----------------------------------------------------------------------------------
# Gauss-Seidel in a given order


@functools.partial(jax.jit, static_argnames=("max_sweeps", "band_size", "layout"))
def _gauss_seidel(
    mdp, v0, order, tol, rho=None, *, max_sweeps, band_size=1, layout=backup.GENERAL
):
    if band_size > 1:
        bk = backup.prepare(mdp, layout, rho)
        bands = sweeps.given_bands(order, mdp.num_states, band_size)
        L = banded.layout(bk, bands, band_size)
        x = banded.to_positions(v0, bands, band_size)
        v, n, delta = sweeps.run(bk, L, x, bands, tol, max_sweeps, band_size)
        return finish(mdp, v, n, delta, tol, backup.q_columns(bk, v).T)
    rbar = expected_reward(mdp)

    def cond(c):
        return (c[1] < max_sweeps) & (c[2] > tol)

    def body(c):
        v, n, _ = c
        v, change = gs_sweep(mdp, v, order, rbar)
        return v, n + 1, change.max()

    inf = jnp.array(jnp.inf, v0.dtype)
    v, n, delta = lax.while_loop(cond, body, (v0, jnp.array(0), inf))
    return finish(mdp, v, n, delta, tol)


# ----------------------------------------------------------------------------------
# prioritized sweeps


@functools.partial(jax.jit, static_argnames=("max_sweeps", "band_size", "layout"))
def _prioritized_vi(
    mdp, v0, tol, rho=None, *, max_sweeps, band_size=1, layout=backup.GENERAL
):
    S = mdp.num_states
    bk = backup.prepare(mdp, layout, rho)
    A = mdp.num_actions
    if band_size == 1:
        rw = backup.rows_of(bk)
        window = backup.window_of(S)

    def sweep(v, order):
        if band_size == 1:
            return backup.gs_sweep(rw, v, order, banded.inverse(order), window=window)
        bands = banded.block_bands(order, band_size)
        L = banded.layout(bk, bands, band_size)
        x = banded.encode(L, banded.to_positions(v, bands, band_size))
        x = banded.sweep(L, x, bands, window=band_size, num_actions=A)
        new = banded.to_states(banded.decode(L, x), bands)
        return new, jnp.abs(new - v)

    def cond(c):
        return (c[1] < max_sweeps) & (c[2] > tol)

    def body(c):
        v, n, _, priority = c
        order = jnp.argsort(-priority, stable=True).astype(jnp.int32)
        v, change = sweep(v, order)
        return v, n + 1, change.max(), change

    inf = jnp.array(jnp.inf, v0.dtype)
    first = jnp.zeros(S, v0.dtype)  # first sweep in index order
    v, n, delta, _ = lax.while_loop(cond, body, (v0, jnp.array(0), inf, first))
    return finish(mdp, v, n, delta, tol, backup.q_columns(bk, v).T)


# ----------------------------------------------------------------------------------
# MFPT-VI


@functools.partial(
    jax.jit,
    static_argnames=(
        "max_sweeps",
        "mfpt_every",
        "method",
        "max_iters",
        "layout",
        "order",
        "band_size",
        "window",
        "colours",
        "depth",
    ),
)
def _mfpt_vi(
    mdp,
    v0,
    target,
    tol,
    mfpt_tol,
    rho=None,
    key=None,
    *,
    max_sweeps,
    mfpt_every,
    method,
    max_iters,
    layout=backup.GENERAL,
    order="mfpt",
    band_size=1,
    window=1,
    colours=1,
    depth=1,
):
    S = mdp.num_states
    bk = backup.prepare(mdp, layout, rho)
    v0 = sweeps.lower_start(bk) if v0 is None else v0
    ids = jnp.arange(S, dtype=jnp.int32)

    def exact_order(v, n):
        if order == "index":
            return ids
        if order == "random":
            return jax.random.permutation(jax.random.fold_in(key, n), S).astype(
                jnp.int32
            )
        policy = sweeps.greedy(bk, v)
        mu = _mfpt(mdp, policy, target, mfpt_tol, method=method, max_iters=max_iters)
        o = mfpt_order(mu)
        return o if order == "mfpt" else o[::-1]

    if band_size == 0 and order in ("mfpt", "reverse"):  # hop-level bands
        nw = sweeps.num_windows(S, window, colours)
        live = ~mdp.terminal
        num_slots = levels.slots(bk)[0].shape[0]

        def main_of(v):
            return levels.main_successor(bk, sweeps.greedy(bk, v))

        def build(v, n, token):
            b, level, g = levels.level_bands(
                token[1],
                main_of(v),
                window=window,
                colours=colours,
                num_windows=nw,
                search_window=sweeps.search_window(S),
                num_slots=num_slots,
            )
            fresh = jnp.array(S + 1, jnp.int32)  # no check since this build
            return (b if order == "mfpt" else levels.reverse(b)), (level, g, fresh)

        def check(v, n, token):  # rebuild only if the levels no longer fit
            level, g, before = token
            bad = levels.inconsistent(level, main_of(v)[0], live).astype(jnp.int32)
            slow = bad.astype(jnp.float32) >= sweeps.REBUILD_SHRINK * before
            stuck = (bad > S // sweeps.REBUILD_FRACTION) & slow
            return stuck, (level, g, bad)

        def first(token):  # a sweep moves values C levels on: check when through
            return -(-levels.depth(token[0]) // colours)

        token = (
            jnp.full(S + 1, levels.BIG, jnp.int32),
            levels.graph(bk, target, depth),
            jnp.array(S + 1, jnp.int32),
        )
        v, n, delta = sweeps.reordered(
            bk, v0, tol, max_sweeps, window, build, mfpt_every, token, check, first
        )
    elif band_size != 1:  # blocks of the exact order (index / random: of W)
        size = window if band_size == 0 else band_size

        def build(v, n, token):
            return banded.block_bands(exact_order(v, n), size), token

        every = mfpt_every if order != "index" else max_sweeps + 1
        v, n, delta = sweeps.reordered(
            bk, v0, tol, max_sweeps, size, build, every, jnp.zeros(0)
        )
    else:  # the exact sweep, one state at a time
        rw = backup.rows_of(bk)
        win = backup.window_of(S)

        def fresh(v, n):
            o = exact_order(v, n)
            return o, banded.inverse(o)

        def cond(c):
            return (c[1] < max_sweeps) & (c[2] > tol)

        def body(c):
            v, n, _, o, pos = c
            recompute = (n == 0) | (sweeps.next_due(n - 1, mfpt_every, 1) == n)
            o, pos = lax.cond(recompute, fresh, lambda v, n: (o, pos), v, n)
            v, change = backup.gs_sweep(rw, v, o, pos, window=win)
            return v, n + 1, change.max(), o, pos

        inf = jnp.array(jnp.inf, v0.dtype)
        init = (v0, jnp.array(0), inf, ids, ids)
        v, n, delta, _, _ = lax.while_loop(cond, body, init)
    return finish(mdp, v, n, delta, tol, backup.q_columns(bk, v).T)
