"""Exact solvers: Jacobi value iteration, Gauss-Seidel in a given order,
prioritized sweeps and MFPT-VI (Gauss-Seidel in increasing-MFPT order).

All return a `Solution`. A *sweep* is one pass over the states; `backups` counts
state-action Bellman backups (S_nonterminal * A per full sweep), the paper's unit of
work. Every solver stops when the sup-norm change of V over one sweep is <= tol, or
after `max_sweeps` sweeps (then `converged` is False).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from mfpt_jax import _checks, chain
from mfpt_jax.mdp import TabularMDP, q_values
from mfpt_jax.solvers import backup
from mfpt_jax.solvers import mfpt as mfpt_module
from mfpt_jax.solvers.mfpt import _default_tol, _mfpt, mfpt_order


class Solution(NamedTuple):
    """Result of an exact solver."""

    values: jax.Array  # [S] state values
    q: jax.Array  # [S, A] action values of `values` (one more backup)
    policy: jax.Array  # int32 [S] greedy policy of `values`
    sweeps: jax.Array  # int [] sweeps performed
    backups: jax.Array  # int [] state-action backups performed
    residual: jax.Array  # float [] sup-norm change of V in the last sweep
    converged: jax.Array  # bool [] residual <= tol


def _finish(mdp, v, sweeps, delta, tol, q=None):
    q = q_values(mdp, v) if q is None else q
    policy = jnp.argmax(q, -1).astype(jnp.int32)
    per_sweep = jnp.sum(~mdp.terminal) * mdp.num_actions
    return Solution(v, q, policy, sweeps, sweeps * per_sweep, delta, delta <= tol)


def _init_values(mdp, v0):
    if v0 is None:
        return jnp.zeros(mdp.num_states, mdp.dtype)
    v0 = _checks.device_array(v0, "v0")
    if v0.shape != (mdp.num_states,):
        raise ValueError(f"v0 must have shape ({mdp.num_states},), got {v0.shape}")
    if v0.dtype.kind not in "iuf":
        raise TypeError(f"v0 must hold real numbers, got dtype {v0.dtype}")
    if _checks.is_concrete(v0) and not _checks.all_finite(v0):
        raise ValueError("v0 must be finite (found NaN or inf)")
    v0 = v0.astype(mdp.dtype)
    return jnp.where(mdp.terminal, 0, v0)


def _validate(mdp, tol, max_sweeps):
    _checks.mdp(mdp)
    tol = 1e-6 if tol is None else tol
    tol = _checks.positive_float(tol, "tol")
    max_sweeps = _checks.positive_int(max_sweeps, "max_sweeps")
    return tol, max_sweeps


# ----------------------------------------------------------------------------------
# Jacobi value iteration


@functools.partial(jax.jit, static_argnames=("max_sweeps", "layout"))
def _value_iteration(mdp, v0, tol, rho=None, *, max_sweeps, layout=backup.GENERAL):
    def cond(c):
        return (c[1] < max_sweeps) & (c[2] > tol)

    # The model transposed once into columns (and its structure used: shared
    # successors/probabilities, state rewards); see solvers/backup.py.
    bk = backup.prepare(mdp, layout, rho)

    def body(c):
        v, n, _ = c
        new = backup.backup(bk, v)
        return new, n + 1, jnp.max(jnp.abs(new - v))

    inf = jnp.array(jnp.inf, v0.dtype)
    v, n, delta = lax.while_loop(cond, body, (v0, jnp.array(0), inf))
    return _finish(mdp, v, n, delta, tol, backup.q_columns(bk, v).T)


def value_iteration(
    mdp: TabularMDP, tol: float | None = 1e-6, *, max_sweeps: int = 100_000, v0=None
) -> Solution:
    """Jacobi value iteration: V <- max_a sum_s' P (R + gamma V) (paper Eq. 1).

    Equals::

        while delta > tol:
            new = max_a Q(V); delta = max|new - V|; V = new
    """
    tol, max_sweeps = _validate(mdp, tol, max_sweeps)
    layout, rho = backup.model_info(mdp)
    return _value_iteration(
        mdp, _init_values(mdp, v0), tol, rho, max_sweeps=max_sweeps, layout=layout
    )


# ----------------------------------------------------------------------------------
# Gauss-Seidel sweeps


def expected_reward(mdp: TabularMDP) -> jax.Array:
    """sum_k prob * reward: [S, A]. The sweeps read it instead of `reward`
    (measured 4x faster Jacobi sweeps at 10^5 states with K = 9)."""
    return jnp.sum(mdp.prob * mdp.reward, -1)


def backup_state(mdp: TabularMDP, v: jax.Array, s, rbar=None) -> jax.Array:
    """max_a Q(s, a) of one state under the current values (0 if terminal)."""
    rbar = expected_reward(mdp) if rbar is None else rbar
    return _backup_and_old(mdp, rbar, v, s)[0]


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
    updates). `rbar` is `expected_reward(mdp)` if the caller has it.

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


def _check_order(order, S):
    order = _checks.device_array(order, "order")
    if order.ndim != 1 or not jnp.issubdtype(order.dtype, jnp.integer):
        raise ValueError(
            f"order must be a 1-D int array of state indices, got "
            f"{order.dtype} {order.shape}"
        )
    if _checks.is_concrete(order) and order.size:
        lo, hi = _checks.host_range(order)
        if lo < 0 or hi >= S:
            raise ValueError(f"order entries must lie in [0, {S})")
    return order


@functools.partial(jax.jit, static_argnames=("max_sweeps",))
def _gauss_seidel(mdp, v0, order, tol, *, max_sweeps):
    rbar = expected_reward(mdp)

    def cond(c):
        return (c[1] < max_sweeps) & (c[2] > tol)

    def body(c):
        v, n, _ = c
        v, change = gs_sweep(mdp, v, order, rbar)
        return v, n + 1, change.max()

    inf = jnp.array(jnp.inf, v0.dtype)
    v, n, delta = lax.while_loop(cond, body, (v0, jnp.array(0), inf))
    return _finish(mdp, v, n, delta, tol)


def gauss_seidel(
    mdp: TabularMDP,
    order=None,
    tol: float | None = 1e-6,
    *,
    max_sweeps: int = 100_000,
    v0=None,
) -> Solution:
    """Gauss-Seidel value iteration, sweeping the states in `order` in place.

    Args:
      mdp: the model.
      order: int [n] states in sweep order (default: 0..S-1). States left out are
        never updated, so a full solve needs every non-terminal state.
      tol: stop when the sup-norm change of V over one sweep is <= tol.
    """
    tol, max_sweeps = _validate(mdp, tol, max_sweeps)
    S = mdp.num_states
    order = jnp.arange(S, dtype=jnp.int32) if order is None else _check_order(order, S)
    v0 = _init_values(mdp, v0)
    return _gauss_seidel(mdp, v0, order, tol, max_sweeps=max_sweeps)


# ----------------------------------------------------------------------------------
# Prioritized sweeps


@functools.partial(jax.jit, static_argnames=("max_sweeps", "layout"))
def _prioritized_vi(mdp, v0, tol, rho=None, *, max_sweeps, layout=backup.GENERAL):
    S = mdp.num_states
    bk = backup.prepare(mdp, layout, rho)
    rw = backup.rows_of(bk)
    window = backup.window_of(S)

    def cond(c):
        return (c[1] < max_sweeps) & (c[2] > tol)

    def body(c):
        v, n, _, priority = c
        order = jnp.argsort(-priority, stable=True).astype(jnp.int32)
        v, change = backup.gs_sweep(rw, v, order, _inverse(order), window=window)
        return v, n + 1, change.max(), change

    inf = jnp.array(jnp.inf, v0.dtype)
    first = jnp.zeros(S, v0.dtype)  # first sweep in index order
    v, n, delta, _ = lax.while_loop(cond, body, (v0, jnp.array(0), inf, first))
    return _finish(mdp, v, n, delta, tol, backup.q_columns(bk, v).T)


def prioritized_vi(
    mdp: TabularMDP, tol: float | None = 1e-6, *, max_sweeps: int = 100_000, v0=None
) -> Solution:
    """Prioritized Gauss-Seidel sweeps: each sweep visits the states in decreasing
    order of how much their value changed in the previous sweep (paper Sec. III-A;
    Wingate & Seppi 2005). The priorities come free with the sweep, so the backups
    are those of plain Gauss-Seidel.

    Equals::

        priority = zeros(S)
        while delta > tol:
            V, change = gs_sweep(V, argsort(-priority)); priority = change
    """
    tol, max_sweeps = _validate(mdp, tol, max_sweeps)
    layout, rho = backup.model_info(mdp)
    return _prioritized_vi(
        mdp, _init_values(mdp, v0), tol, rho, max_sweeps=max_sweeps, layout=layout
    )


# ----------------------------------------------------------------------------------
# MFPT-VI


def _mfpt_method(method, S):
    _checks.choice(method, "mfpt_method", mfpt_module.METHODS)
    if method == "auto":
        return "dense" if S <= chain.DENSE_MAX_STATES else "iterative"
    return method


def _inverse(order):
    S = order.shape[0]
    return jnp.zeros(S, jnp.int32).at[order].set(jnp.arange(S, dtype=jnp.int32))


@functools.partial(
    jax.jit,
    static_argnames=("max_sweeps", "mfpt_every", "method", "max_iters", "layout"),
)
def _mfpt_vi(
    mdp,
    v0,
    target,
    tol,
    mfpt_tol,
    rho=None,
    *,
    max_sweeps,
    mfpt_every,
    method,
    max_iters,
    layout=backup.GENERAL,
):
    S = mdp.num_states
    # Whole-state backups (greedy policies) and windowed Gauss-Seidel sweeps on
    # the model laid out once (solvers/backup.py): the same sweeps as `gs_sweep`.
    bk = backup.prepare(mdp, layout, rho)
    rw = backup.rows_of(bk)
    window = backup.window_of(S)

    def order_of(v):
        policy = jnp.argmax(backup.q_columns(bk, v), 0).astype(jnp.int32)
        mu = _mfpt(mdp, policy, target, mfpt_tol, method=method, max_iters=max_iters)
        order = mfpt_order(mu)
        return order, _inverse(order)

    def cond(c):
        return (c[1] < max_sweeps) & (c[2] > tol)

    def body(c):
        v, n, _, order, pos = c
        order, pos = lax.cond(n % mfpt_every == 0, order_of, lambda _: (order, pos), v)
        v, change = backup.gs_sweep(rw, v, order, pos, window=window)
        return v, n + 1, change.max(), order, pos

    inf = jnp.array(jnp.inf, v0.dtype)
    ids = jnp.arange(S, dtype=jnp.int32)
    init = (v0, jnp.array(0), inf, ids, ids)
    v, n, delta, _, _ = lax.while_loop(cond, body, init)
    return _finish(mdp, v, n, delta, tol, backup.q_columns(bk, v).T)


def mfpt_vi(
    mdp: TabularMDP,
    target,
    tol: float | None = 1e-6,
    *,
    mfpt_every: int = 1,
    max_sweeps: int = 100_000,
    v0=None,
    mfpt_method: str = "auto",
    mfpt_tol: float | None = None,
    mfpt_max_iters: int = 1_000,
) -> Solution:
    """MFPT-VI: Gauss-Seidel sweeps in increasing-MFPT order (paper Alg. 1, l. 8-15).

    Equals::

        while delta > tol:
            if sweeps % mfpt_every == 0:
                order = argsort(mfpt(mdp, greedy(V), target))   # inf last
            V, change = gs_sweep(V, order); delta = max(change)

    Args:
      mdp: the model.
      target: goal state index or bool mask [S].
      tol: stop when the sup-norm change of V over one sweep is <= tol.
      mfpt_every: recompute the MFPT order every this many sweeps.
      max_sweeps: sweep cap (then `converged` is False).
      v0: [S] initial values (default 0).
      mfpt_method: how mu is solved, as `mfpt`'s `method` ("auto": dense up to
        `chain.DENSE_MAX_STATES` states, iterative above).
      mfpt_tol: tolerance of the iterative MFPT solve (default as `mfpt`).
      mfpt_max_iters: sweep cap of the iterative MFPT solve. The order only needs
        a ranking, and early greedy policies can have huge but finite MFPTs (a
        grid policy that walks into a wall and reaches the goal only by slipping:
        ~10^15 steps on a 30 x 30 grid with slip 0.1), which no stationary
        iteration resolves; capped, the solve ranks the states by a truncated
        passage time instead. Near-greedy-optimal policies converge far below the
        default cap (~80 sweeps on a 316 x 316 grid). The exact `inf` pattern comes
        from graph analysis and does not depend on the cap.
    """
    tol, max_sweeps = _validate(mdp, tol, max_sweeps)
    S = mdp.num_states
    target = _checks.target_mask(target, S)
    mfpt_every = _checks.positive_int(mfpt_every, "mfpt_every")
    method = _mfpt_method(mfpt_method, S)
    mfpt_tol = _default_tol(mdp.dtype) if mfpt_tol is None else mfpt_tol
    mfpt_tol = _checks.positive_float(mfpt_tol, "mfpt_tol")
    max_iters = _checks.positive_int(mfpt_max_iters, "mfpt_max_iters")
    layout, rho = backup.model_info(mdp)
    return _mfpt_vi(
        mdp,
        _init_values(mdp, v0),
        target,
        tol,
        mfpt_tol,
        rho,
        max_sweeps=max_sweeps,
        mfpt_every=mfpt_every,
        method=method,
        max_iters=max_iters,
        layout=layout,
    )
