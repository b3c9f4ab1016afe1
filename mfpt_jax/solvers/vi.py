"""Exact solvers: Jacobi value iteration, Gauss-Seidel in a given order,
prioritized sweeps and MFPT-VI (Gauss-Seidel in increasing-MFPT order).

All return a `Solution`. A *sweep* is one pass over the states; `backups` counts
state-action Bellman backups (S_nonterminal * A per full sweep), the paper's unit of
work. Every solver stops when the sup-norm change of V over one sweep is <= tol, or
after `max_sweeps` sweeps (then `converged` is False).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from mfpt_jax import _checks, chain
from mfpt_jax.mdp import TabularMDP
from mfpt_jax.solvers import backup, levels, sweeps
from mfpt_jax.solvers import mfpt as mfpt_module
from mfpt_jax.solvers.mfpt import _default_tol
from mfpt_jax.solvers.ordered import (  # noqa: F401  (re-exported)
    _gauss_seidel,
    _mfpt_vi,
    _prioritized_vi,
    expected_reward,
    gs_sweep,
)
from mfpt_jax.solvers.solution import Solution, finish  # noqa: F401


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
    return finish(mdp, v, n, delta, tol, backup.q_columns(bk, v).T)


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


def _check_order(order, S, banded):
    order = _checks.device_array(order, "order")
    if order.ndim != 1 or not jnp.issubdtype(order.dtype, jnp.integer):
        raise ValueError(
            f"order must be a 1-D int array of state indices, got "
            f"{order.dtype} {order.shape}"
        )
    if banded and order.shape[0] > S:
        raise ValueError("order with band_size > 1 lists each state at most once")
    if _checks.is_concrete(order) and order.size:
        lo, hi = _checks.host_range(order)
        if lo < 0 or hi >= S:
            raise ValueError(f"order entries must lie in [0, {S})")
        if banded and np.unique(np.asarray(order)).size != order.size:
            raise ValueError("order with band_size > 1 lists each state at most once")
    return order


def _band_size(band_size, allow_none=False):
    if band_size is None and allow_none:
        return 0
    return _checks.positive_int(band_size, "band_size")


def gauss_seidel(
    mdp: TabularMDP,
    order=None,
    tol: float | None = 1e-6,
    *,
    max_sweeps: int = 100_000,
    v0=None,
    band_size: int = 1,
) -> Solution:
    """Gauss-Seidel value iteration, sweeping the states in `order` in place.

    Equals::

        while delta > tol:
            for block in blocks of band_size states of order:
                V[block] = max_a Q(block, a; V)   # later blocks see the new V

    With band_size 1 (default) every state sees all updates before it: the exact
    sweep, the reference of the banded solvers. A block is one vectorised step
    (`solvers.banded`), so larger blocks trade Gauss-Seidel propagation inside a
    block for speed.

    Args:
      mdp: the model.
      order: int [n] states in sweep order (default: 0..S-1). States left out are
        never updated, so a full solve needs every non-terminal state. With
        band_size > 1 no state may appear twice.
      tol: stop when the sup-norm change of V over one sweep is <= tol.
      max_sweeps: sweep cap (then `converged` is False).
      v0: [S] initial values (default 0).
      band_size: states per block (int >= 1).
    """
    tol, max_sweeps = _validate(mdp, tol, max_sweeps)
    band_size = _band_size(band_size)
    S = mdp.num_states
    if order is None:
        order = jnp.arange(S, dtype=jnp.int32)
    else:
        order = _check_order(order, S, band_size > 1)
    v0 = _init_values(mdp, v0)
    layout, rho = backup.model_info(mdp)
    return _gauss_seidel(
        mdp,
        v0,
        order,
        tol,
        rho,
        max_sweeps=max_sweeps,
        band_size=band_size,
        layout=layout,
    )


# ----------------------------------------------------------------------------------
# Prioritized sweeps


def prioritized_vi(
    mdp: TabularMDP,
    tol: float | None = 1e-6,
    *,
    max_sweeps: int = 100_000,
    v0=None,
    band_size: int = 1,
) -> Solution:
    """Prioritized Gauss-Seidel sweeps: each sweep visits the states in decreasing
    order of how much their value changed in the previous sweep (paper Sec. III-A;
    Wingate & Seppi 2005). The priorities come free with the sweep, so the backups
    are those of plain Gauss-Seidel.

    Equals::

        priority = zeros(S)
        while delta > tol:
            V, change = gs_sweep(V, argsort(-priority)); priority = change

    Args:
      band_size: states per block of the priority order, backed up as one
        vectorised step (default 1: the exact sweep; see `gauss_seidel`). Each
        sweep sorts the priorities (~1 s per 10^6 states on XLA CPU).
    """
    tol, max_sweeps = _validate(mdp, tol, max_sweeps)
    band_size = _band_size(band_size)
    layout, rho = backup.model_info(mdp)
    return _prioritized_vi(
        mdp,
        _init_values(mdp, v0),
        tol,
        rho,
        max_sweeps=max_sweeps,
        band_size=band_size,
        layout=layout,
    )


# ----------------------------------------------------------------------------------
# MFPT-VI

ORDERS = ("mfpt", "index", "random", "reverse")


def _mfpt_method(method, S):
    _checks.choice(method, "mfpt_method", mfpt_module.METHODS)
    if method == "auto":
        return "dense" if S <= chain.DENSE_MAX_STATES else "iterative"
    return method


def _check_key(key):
    if isinstance(key, jax.Array) and jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        if key.shape != ():
            raise ValueError(f"key must be a single PRNG key, got shape {key.shape}")
        return key
    k = _checks.device_array(key, "key")
    if k.shape != (2,) or k.dtype != jnp.uint32:
        raise TypeError(
            "key must be a jax.random.key or a legacy uint32[2] PRNGKey, got "
            f"{k.dtype} {k.shape}"
        )
    return k


def mfpt_vi(
    mdp: TabularMDP,
    target,
    tol: float | None = 1e-6,
    *,
    mfpt_every: int | None = None,
    max_sweeps: int = 100_000,
    v0=None,
    mfpt_method: str = "auto",
    mfpt_tol: float | None = None,
    mfpt_max_iters: int = 1_000,
    order: str = "mfpt",
    key=None,
    band_size: int | None = None,
) -> Solution:
    """MFPT-VI: Gauss-Seidel sweeps in increasing-MFPT order (paper Alg. 1, l. 8-15).

    Equals (band_size=1, the paper's algorithm)::

        while delta > tol:
            if the order is due:
                order = argsort(mfpt(mdp, greedy(V), target))   # inf last
            V, change = gs_sweep(V, order); delta = max(change)

    By default (band_size=None) the sweep is banded: the states of one hop level
    of the greedy chain (hops to the target along each state's main successor,
    the intended move; in a deterministic chain its MFPT) are backed up together
    as one vectorised step, levels in increasing order, later levels seeing the
    new values of earlier ones; states the greedy chain does not bring to the
    target follow by their hop distance in the model's graph
    (`solvers.levels`). No MFPT system is solved and nothing is sorted. Small
    models merge levels ``l mod C`` into one band (fewer, larger steps; see
    `sweeps.default_colours`). band_size=B > 1 cuts the exact MFPT order into
    blocks of B states instead.

    Args:
      mdp: the model.
      target: goal state index or bool mask [S].
      tol: stop when the sup-norm change of V over one sweep is <= tol.
      mfpt_every: recompute the order before every this many sweeps; None
        (default): after sweeps 1, 2, 4, 8, ... With level bands it is only
        recomputed when a main successor of the greedy policy changed.
      max_sweeps: sweep cap (then `converged` is False).
      v0: [S] initial values. Default: the lower bound min(0, min r) / (1 - gamma)
        of every value (0 when gamma = 1; see `sweeps.lower_start`): from below,
        an ordered sweep settles a deterministic path at once, while from an
        optimistic start the stale values of later states win the max.
      mfpt_method: how mu is solved, as `mfpt`'s `method` ("auto": dense up to
        `chain.DENSE_MAX_STATES` states, iterative above). Only band_size >= 1
        with order "mfpt" or "reverse" solves MFPTs.
      mfpt_tol: tolerance of the iterative MFPT solve (default as `mfpt`).
      mfpt_max_iters: sweep cap of the iterative MFPT solve. The order only needs
        a ranking, and early greedy policies can have huge but finite MFPTs (a
        grid policy that walks into a wall and reaches the goal only by slipping:
        ~10^15 steps on a 30 x 30 grid with slip 0.1), which no stationary
        iteration resolves; capped, the solve ranks the states by a truncated
        passage time instead. The exact `inf` pattern comes from graph analysis
        and does not depend on the cap.
      order: the sweep order (the paper's ablation): "mfpt" increasing MFPT,
        "reverse" decreasing MFPT (inf first), "index" state index, "random" a
        fresh permutation at every recomputation (needs `key`). With band_size
        None, "index" and "random" are cut into blocks of the default window.
      key: a jax.random.key (or legacy uint32[2] key) for order="random".
      band_size: None (default): hop-level bands; an int B >= 1: blocks of B
        states of the order (1: the exact one-state-at-a-time sweep).
    """
    tol, max_sweeps = _validate(mdp, tol, max_sweeps)
    S = mdp.num_states
    target = _checks.target_mask(target, S)
    if mfpt_every is not None:
        mfpt_every = _checks.positive_int(mfpt_every, "mfpt_every")
    method = _mfpt_method(mfpt_method, S)
    mfpt_tol = _default_tol(mdp.dtype) if mfpt_tol is None else mfpt_tol
    mfpt_tol = _checks.positive_float(mfpt_tol, "mfpt_tol")
    max_iters = _checks.positive_int(mfpt_max_iters, "mfpt_max_iters")
    _checks.choice(order, "order", ORDERS)
    band_size = _band_size(band_size, allow_none=True)
    if order == "random":
        if key is None:
            raise ValueError(
                "order='random' needs a key (a jax.random.key): a fresh permutation "
                "is drawn at every recomputation of the order"
            )
        key = _check_key(key)
    else:
        key = None
    v0 = None if v0 is None else _init_values(mdp, v0)
    layout, rho = backup.model_info(mdp)
    window = sweeps.default_window(S)
    colours = sweeps.default_colours(S)
    depth = 1
    if band_size == 0 and order in ("mfpt", "reverse"):
        depth = _slot_depth(mdp, layout, rho)
    return _mfpt_vi(
        mdp,
        v0,
        target,
        tol,
        mfpt_tol,
        rho,
        key,
        max_sweeps=max_sweeps,
        mfpt_every=0 if mfpt_every is None else mfpt_every,
        method=method,
        max_iters=max_iters,
        layout=layout,
        order=order,
        band_size=band_size,
        window=window,
        colours=colours,
        depth=depth,
    )


def _slot_depth(mdp, layout, rho):
    """Layers of the predecessor table (static). Small models (S <= 256) take
    min(S, 8) whatever their arrays, so that a shape traces once; larger
    concrete models their exact need (`levels.slot_depth`, remembered per
    model; 1 on grids), capped at 8; traced large ones 2. Edges beyond the
    layers are left out, which can only make the order worse."""
    S = mdp.num_states
    if S <= 256:
        return min(S, 8)
    if not _checks.is_concrete(*mdp):
        return 2

    def depth(m):
        bk = backup.prepare(m, layout, rho)
        bk = bk._replace(live=jnp.ones_like(bk.live))  # independent of terminal
        return int(min(8, max(1, int(levels.slot_depth(bk)))))

    return backup.memo(mdp, "slot_depth", depth)
