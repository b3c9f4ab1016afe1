"""Markov chains of a fixed policy: reachability and linear solves.

A chain is given in successor-list form, `next_state [S, K]` and `prob [S, K]`
(the rows of `P_pi`). Both MFPT (paper Eq. 7) and exact policy evaluation are one
linear system on a chain:

    x[s] = b[s] + c * sum_k prob[s, k] * x[next_state[s, k]]   for active s,
    x[s] = 0                                                  elsewhere,

with c = 1, b = 1 for MFPT and c = gamma, b = expected reward for evaluation. The
system is nonsingular when every active state leaves the active set with
probability 1 (eventually), which the reachability analysis below guarantees.

Large chains. Every routine here reads the successor lists one slot k at a time
(`x[next_state[:, k]]`, a 1-D gather that XLA CPU fuses into the sum: measured
~10x faster than gathering the whole [S, K] block at 10^6 states). Reachability is
exact and needs no S x S array (see `reach_levels`); `solve_ordered` is the
large-S solver (block Gauss-Seidel in the order of the hop levels that the
reachability analysis returns).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

# `method="auto"` of the MFPT solves (`mfpt`, `mfpt_vi`, the learners' plans) is
# dense up to this many states. Measured on the greedy optimal policies of random
# 2D grids (float64, jitted `mfpt`, median of 5 calls): dense 0.11 / 0.34 / 1.1 / 10
# ms against iterative 0.24 / 0.20 / 0.18 / 0.27 ms at 81 / 160 / 319 / 725 states.
DENSE_MAX_STATES = 128
# Policy evaluation (`policy_evaluation`, the learners' evaluation points) stays
# dense further: it meets arbitrary, cyclic early policies, where a Gauss-Seidel
# solve needs many sweeps and a direct solve does not; it is not timed compute.
EVAL_DENSE_MAX_STATES = 3000
_UNROLL_K = 16  # successor slots summed one by one (fused 1-D gathers) up to this K
_NO_LEVEL = 2**30  # level of an unmarked state


def pdot(next_state, prob, x, axis=-1):
    """sum_k prob[s, k] * x[next_state[s, k]] for every s: [S].

    `axis` is the slot axis K of `next_state` and `prob` ([S, K] by default,
    [K, S] with axis=0). For K <= 16 the slots are gathered one at a time (1-D
    gathers that fuse into the sum); a wide K gathers the whole block at once.
    """
    K = next_state.shape[axis]
    if K > _UNROLL_K:
        return jnp.sum(prob * x[next_state], axis)
    take = lambda a, k: jnp.take(a, k, axis)  # noqa: E731
    acc = take(prob, 0) * x[take(next_state, 0)]
    for k in range(1, K):
        acc = acc + take(prob, k) * x[take(next_state, k)]
    return acc


# ----------------------------------------------------------------------------------
# reachability


def _best_successor(next_state, prob):
    """f[s]: the most probable successor of s other than s itself (s if none)."""
    S = next_state.shape[0]
    own = jnp.arange(S, dtype=next_state.dtype)
    score = jnp.where((prob > 0) & (next_state != own[:, None]), prob, -1.0)
    k = jnp.argmax(score, -1)
    f = jnp.take_along_axis(next_state, k[:, None], 1)[:, 0]
    return jnp.where(jnp.max(score, -1) > 0, f, own)


def reach_levels(next_state, prob, seed, blocked=None):
    """States with a positive-probability path into `seed`, and a path length.

    Exact (the same set as a breadth-first search) but much faster on the long,
    thin graphs of goal-directed policies, where a plain backward BFS needs as
    many vectorised rounds as the graph is deep (~10^3 on a 10^6-state grid).
    Each round here first follows the chain of *most probable* successors
    (`f`) by pointer doubling, so that every state whose f-chain enters the
    marked set is marked in O(log S) vectorised gathers, then does one BFS step
    over all successors. It stops when a BFS step marks nothing new: the marked
    set is then closed under predecessors, i.e. exactly the backward-reachable
    set. Marked states are always truly reachable, so the result is exact.

    Equals::

        marked = seed
        while True:
            marked |= {s not blocked: the f-chain from s meets marked}  # doubling
            new = marked | {s not blocked: some live successor is marked}
            if new == marked: break
            marked = new

    Args:
      next_state: int [S, K] successors.
      prob: float [S, K] probabilities (slots with prob 0 are ignored).
      seed: bool [S] the set to reach (marked from the start).
      blocked: bool [S] states that are never marked through their successors.

    Returns:
      (marked bool [S], level int32 [S]): level is the length of one path from s
      into `seed` (0 on the seed, 2**30 where unmarked). Under a goal-directed
      policy it follows the intended moves, so it orders states from the target
      outwards (`solve_ordered` uses it).
    """
    S, K = next_state.shape
    if blocked is None:
        blocked = jnp.zeros_like(seed)
    live = prob > 0
    idx = jnp.arange(S, dtype=jnp.int32)
    f = _best_successor(next_state, prob).astype(jnp.int32)
    rounds = max(1, (S - 1).bit_length())

    def jump(marked, level):
        stop = marked | blocked
        g = jnp.where(stop, idx, f)
        d = jnp.where(stop, 0, 1).astype(jnp.int32)

        def cond(c):
            return (c[2] < rounds) & c[3]

        def body(c):
            g, d, j, _ = c
            g2 = g[g]
            return g2, jnp.minimum(d + d[g], _NO_LEVEL), j + 1, jnp.any(g2 != g)

        g, d, _, _ = lax.while_loop(cond, body, (g, d, 0, jnp.array(True)))
        hit = marked[g]
        level = jnp.where(marked, level, jnp.where(hit, level[g] + d, _NO_LEVEL))
        return hit, level

    def bfs(marked, level):
        lv = jnp.full(S, _NO_LEVEL, jnp.int32)
        for k in range(K):
            t = next_state[:, k]
            lv = jnp.minimum(lv, jnp.where(live[:, k] & marked[t], level[t], _NO_LEVEL))
        new = marked | (~blocked & (lv < _NO_LEVEL))
        return new, jnp.where(marked, level, jnp.where(new, lv + 1, _NO_LEVEL))

    def cond(c):
        return c[2]

    def body(c):
        marked, level, _ = c
        marked, level = jump(marked, level)
        new, level = bfs(marked, level)
        return new, level, jnp.any(new != marked)

    level0 = jnp.where(seed, 0, _NO_LEVEL).astype(jnp.int32)
    marked, level, _ = lax.while_loop(cond, body, (seed, level0, jnp.array(True)))
    return marked, level


def reaches(next_state, prob, seed, blocked=None):
    """States with a positive-probability path into `seed`: bool [S].

    Exact; see `reach_levels` for the method.

    Args:
      next_state: int [S, K] successors.
      prob: float [S, K] probabilities.
      seed: bool [S] the set to reach (marked from the start).
      blocked: bool [S] states that are never marked through their successors.
    """
    return reach_levels(next_state, prob, seed, blocked)[0]


def almost_sure_levels(next_state, prob, target):
    """(sure bool [S], level int32 [S]): the states that enter `target` with
    probability 1 (target included), and the path lengths of `reach_levels`."""
    can, level = reach_levels(next_state, prob, target)
    doomed = lax.cond(
        jnp.all(can),
        lambda: ~can,  # nothing is doomed
        lambda: reaches(next_state, prob, ~can, blocked=target),
    )
    return ~doomed, level


def almost_sure(next_state, prob, target):
    """States that enter `target` with probability 1 (target included): bool [S].

    Let B be the states with no path to the target; a state reaches the target
    almost surely iff it has no path into B that avoids the target (docs/design.md,
    "MFPT and unreachable states").
    """
    return almost_sure_levels(next_state, prob, target)[0]


# ----------------------------------------------------------------------------------
# linear solves


def dense_matrix(next_state, prob, active, c):
    """I - c * P restricted to `active` rows (inactive rows are identity rows)."""
    S = next_state.shape[0]
    P = jnp.zeros((S, S), prob.dtype).at[jnp.arange(S)[:, None], next_state].add(prob)
    P = jnp.where(active[:, None], P, 0)
    return jnp.eye(S, dtype=prob.dtype) - c * P


def solve_dense(next_state, prob, b, active, c):
    """Direct solve by LU (`jnp.linalg.solve`): O(S^2) memory, O(S^3) time."""
    A = dense_matrix(next_state, prob, active, c)
    return jnp.linalg.solve(A, jnp.where(active, b, 0))


def solve_iterative(next_state, prob, b, active, c, x0=None, *, tol, max_iters):
    """Jacobi fixed-point iteration x <- b + c P x on the active states.

    Never forms an S x S matrix. Converges geometrically at the rate of the
    spectral radius of c P on the active set: fast when every state drifts to the
    exit (a goal-directed policy), slow for random walks. Stops when the sup-norm
    change relative to max(1, |x|) is <= tol, or after `max_iters` rounds.

    Returns:
      (x [S], iterations, last relative change).
    """
    if x0 is None:
        x0 = jnp.zeros_like(b)
    b = jnp.where(active, b, 0)
    x0 = jnp.where(active, x0, 0)

    def sweep(x):
        return jnp.where(active, b + c * pdot(next_state, prob, x), 0)

    def cond(carry):
        _, it, delta = carry
        return (it < max_iters) & (delta > tol)

    def body(carry):
        x, it, _ = carry
        new = sweep(x)
        scale = jnp.maximum(1.0, jnp.max(jnp.abs(new)))
        return new, it + 1, jnp.max(jnp.abs(new - x)) / scale

    inf = jnp.array(jnp.inf, b.dtype)
    x, it, delta = lax.while_loop(cond, body, (x0, jnp.array(0), inf))
    return x, it, delta


def residual(next_state, prob, b, active, c, x):
    """Sup-norm of x - (b + c P x) on the active states."""
    r = x - b - c * pdot(next_state, prob, x)
    return jnp.max(jnp.where(active, jnp.abs(r), 0))


def default_chunks(S: int) -> int:
    """Vectorised blocks per sweep of `solve_ordered` for S states."""
    return int(min(16, max(1, S // 12_500)))


def solve_ordered(
    next_state, prob, b, active, c, level, x0=None, *, tol, max_iters, chunks=None
):
    """Block Gauss-Seidel in the order of `level`, for large chains.

    The states are sorted by (level mod C, level) and cut into C equal blocks,
    swept in sequence; a block is one vectorised Jacobi update that sees the new
    values of all earlier blocks. Levels from `reach_levels` grow along the
    intended path to the target, so under a goal-directed policy a block's
    successors sit mostly in earlier blocks (a colour class of levels ``l mod C``
    holds levels that are C apart and barely interact, while the previous class
    holds the levels just below). Self-loops are solved exactly in every update
    (x_s = (b_s + c sum_{t != s} p x_t) / (1 - c p_ss)).

    Equals::

        while max_change > tol_eff:
            for block in blocks:              # C vectorised updates per sweep
                x[block] = (b + c P_offdiag x)[block] / (1 - c p_self[block])

    Stopping is rigorous: after a sweep whose largest change is d, the true
    residual ||x - b - c P x||_inf is <= d. For MFPT (b = 1, c = 1) the error of
    every state then satisfies |x_s - mu_s| <= mu_s * d (mu = N 1 with N >= 0),
    i.e. `tol` bounds each state's relative error. The target is
    tol_eff = max(tol * max(1, |b|_inf), 16 eps |x|_inf), the second term being
    the rounding floor of the residual in the working dtype.

    Convergence is guaranteed on a nonsingular active system (a regular
    splitting of an M-matrix) but slow for near-random walks, like Jacobi.

    Args:
      next_state: int [S, K] successors.
      prob: float [S, K] probabilities.
      b: float [S] right-hand side.
      active: bool [S] states solved for (x = 0 elsewhere).
      c: scalar in (0, 1].
      level: int [S] sort key of the sweep order (e.g. from `reach_levels`).
      x0: float [S] start (default 0).
      tol: relative residual tolerance (see above).
      max_iters: sweep cap.
      chunks: static number of blocks C (default `default_chunks(S)`).

    Returns:
      (x [S], sweeps, true residual ||x - b - c P x||_inf on the active set).
    """
    S, K = next_state.shape
    C = default_chunks(S) if chunks is None else int(chunks)
    B = -(-S // C)
    Sp = B * C
    dtype = prob.dtype
    color = jnp.where(active, level % C, C)
    lv = jnp.where(active, level, 0).astype(jnp.int32)
    if (C + 1) * (S + 1) < 2**31:  # levels of active states are < S
        order = jnp.argsort(color * (S + 1) + lv, stable=True)
    else:
        order = jnp.lexsort((lv, color))
    order = order.astype(jnp.int32)
    ids = jnp.arange(S, dtype=jnp.int32)
    pos = jnp.zeros(S, jnp.int32).at[order].set(ids)
    act = active[order]
    # [K, S] layouts in sweep order, built one slot at a time (1-D gathers)
    nt = jnp.stack([pos[next_state[:, k][order]] for k in range(K)])
    pt = jnp.stack([jnp.where(act, c * prob[:, k][order], 0) for k in range(K)])
    own = (nt == ids) & (pt > 0)
    scale = 1 / (1 - jnp.sum(jnp.where(own, pt, 0), 0))
    pt = jnp.where(own, 0, pt) * scale
    bb = jnp.where(act, b[order], 0) * scale
    x = jnp.zeros(S, dtype) if x0 is None else jnp.where(act, x0[order], 0)
    nt, pt = (jnp.pad(a, [(0, 0), (0, Sp - S)]) for a in (nt, pt))
    bb, x = (jnp.pad(a, (0, Sp - S)) for a in (bb, x))
    bscale = jnp.maximum(1.0, jnp.max(jnp.abs(jnp.where(active, b, 0))))
    eps = jnp.finfo(dtype).eps

    nt = nt.reshape(K, C, B).transpose(1, 0, 2)  # [C, K, B]
    pt = pt.reshape(K, C, B).transpose(1, 0, 2)
    bb = bb.reshape(C, B)
    # Materialise the layouts once: fused into the loop, the transposes would be
    # redone on every block.
    nt, pt, bb = lax.optimization_barrier((nt, pt, bb))

    def block(ci, x):
        new = bb[ci] + pdot(nt[ci], pt[ci], x, 0)
        # A barrier makes `new` one fused kernel (gathers and sum, into a fresh
        # buffer) and the in-place write a second one; without it XLA splits the
        # gathers into K kernels, each synchronising the thread pool.
        new = lax.optimization_barrier(new)
        return lax.dynamic_update_slice(x, new, (ci * B,))

    def sweep(x):
        # The change is taken once per sweep: inside the block loop, a second
        # reader of x would make XLA copy all of x for every block.
        new = lax.fori_loop(0, C, block, x)
        return new, jnp.max(jnp.abs(new - x))

    def cond(carry):
        x, it, d = carry
        goal = jnp.maximum(tol * bscale, 16 * eps * jnp.max(jnp.abs(x)))
        return (it < max_iters) & (d > goal)

    def body(carry):
        x, it, _ = carry
        x, d = sweep(x)
        return x, it + 1, d

    inf = jnp.array(jnp.inf, dtype)
    x, it, _ = lax.while_loop(cond, body, (x, jnp.array(0), inf))
    x = x[pos]
    return x, it, residual(next_state, prob, b, active, c, x)


__all__ = [
    "DENSE_MAX_STATES",
    "EVAL_DENSE_MAX_STATES",
    "pdot",
    "reach_levels",
    "reaches",
    "almost_sure_levels",
    "almost_sure",
    "dense_matrix",
    "solve_dense",
    "solve_iterative",
    "default_chunks",
    "solve_ordered",
    "residual",
]
