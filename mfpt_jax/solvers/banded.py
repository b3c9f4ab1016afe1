"""Banded Gauss-Seidel sweeps: the states of one band of the sweep order are backed
up together as one vectorised Jacobi step, the bands one after another.

A sweep order is cut into bands (a hop level of the greedy chain, or a fixed-size
block of a given order); a band longer than the static window `W` is cut into
windows of at most `W` states. Each window reads the values of all earlier windows
of this sweep and the old values of its own and later windows:

    for band in bands:                                  # in sweep order
        V[band] = max_a Q(band, a; V)                   # one vectorised update

With one state per band this is the plain in-place Gauss-Seidel sweep
(`backup.gs_sweep`); with one band it is a Jacobi sweep.

With state rewards (Q = sum_k p (rho + gamma V)[s'_k]) the sweep carries, in
place of V, what a predecessor reads of each state: z = rho + gamma V (`encode`,
`decode`), so that a window gathers M values and no rewards (measured ~2x faster
sweeps at 10^5 states than gathering V and rho). The numbers then differ from
the V-carrying sweep by rounding (|dV| ~ eps |z| / gamma).

The model is laid out once per order in sweep positions (`layout`): successor
*positions* [M, S + W] and, with state rewards, the reward of entering each
position [S + W], so that a window is M contiguous slices, gathers at the same
M W positions from the values and the rewards, one fused combine and one
in-place write. (The rewards of every successor slot as an [M, S + W] array,
as before, gave the same numbers but made a sweep read 8 M bytes more per
state: ~3x a Jacobi sweep's memory traffic at 10^6 states.)
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from mfpt_jax.solvers.backup import _MAX_UNROLL, Backup


class Sorted(NamedTuple):
    """A model laid out in sweep positions, padded by `W` dummy positions (value
    0, never live) so that every window slice stays inside the arrays."""

    succ: jax.Array  # int32 [M, S + W] positions of the successor slots
    rs: jax.Array  # float [S + W] reward of entering each position (state
    #                rewards; 0 on the pad), or [0]
    prob: jax.Array  # float [A, K] shared, or [A, K, S + W]
    rew: jax.Array  # float [A, S + W] expected rewards, or [0] (state rewards)
    live: jax.Array  # bool [S + W] non-terminal
    gamma: jax.Array  # float []
    coef: jax.Array  # float [2] slip (alpha, beta), or [0]


class Bands(NamedTuple):
    """A sweep order cut into windows."""

    order: jax.Array  # int32 [S] states in sweep order
    pos: jax.Array  # int32 [S] its inverse: pos[order[i]] = i
    starts: jax.Array  # int32 [S + 1] window starts; starts[count] = S, the rest S
    # (the field shadows tuple.count, which NamedTuple typing cannot express)
    count: jax.Array  # type: ignore[assignment]  # int32 [] number of windows


def inverse(order: jax.Array) -> jax.Array:
    """pos with pos[order[i]] = i: int32 [S]."""
    S = order.shape[0]
    return jnp.zeros(S, jnp.int32).at[order].set(jnp.arange(S, dtype=jnp.int32))


def block_bands(order: jax.Array, size: int) -> Bands:
    """`order` cut into consecutive blocks of `size` states (static)."""
    S = order.shape[0]
    size = max(1, int(size))
    n = -(-S // size)
    i = jnp.arange(S + 1, dtype=jnp.int32)
    starts = jnp.where(i <= n, jnp.minimum(i * size, S), S).astype(jnp.int32)
    order = order.astype(jnp.int32)
    return Bands(order, inverse(order), starts, jnp.array(n, jnp.int32))


def band_starts(key_sorted: jax.Array, window: int):
    """Window starts of an order whose band key, in sweep order, is `key_sorted`
    (int [S], bands = runs of equal keys), each band cut into windows of at most
    `window` states. Returns (starts int32 [S + 1], count int32 [])."""
    S = key_sorted.shape[0]
    W = int(window)
    i = jnp.arange(S, dtype=jnp.int32)
    new_band = jnp.concatenate([jnp.ones(1, bool), key_sorted[1:] != key_sorted[:-1]])
    band_lo = lax.cummax(jnp.where(new_band, i, 0))
    first = (i - band_lo) % W == 0
    return _compact_starts(first, S)


def _compact_starts(first: jax.Array, S: int):
    """starts [S + 1] of the positions flagged in `first` (bool [S]), then S."""
    rank = jnp.cumsum(first.astype(jnp.int32)) - 1
    count = rank[-1] + 1 if S else jnp.array(0, jnp.int32)
    i = jnp.arange(S, dtype=jnp.int32)
    starts = jnp.full(S + 1, S, jnp.int32).at[jnp.where(first, rank, S)].set(i)
    return starts, count.astype(jnp.int32)


def layout(bk: Backup, bands: Bands, window: int) -> Sorted:
    """`bk` in the sweep positions of `bands`, padded by `window` dummies."""
    S = bk.live.shape[0]
    W = int(window)
    order, pos = bands.order, bands.pos
    succ = bk.succ if bk.succ.ndim == 2 else bk.succ.reshape(-1, S)
    M = succ.shape[0]

    def pad(a, v=0):
        return jnp.pad(a, [(0, 0)] * (a.ndim - 1) + [(0, W)], constant_values=v)

    slots = [succ[m][order] for m in range(M)]
    spos = jnp.stack([pos[t] for t in slots])
    spos = pad(spos, S)  # dummies read position S (a dummy, value 0)
    state_reward = bk.rew.ndim == 1
    if state_reward:
        rs = pad(bk.rew[order])
        rew = jnp.zeros(0, bk.rew.dtype)
    else:
        rs = jnp.zeros(0, bk.rew.dtype)
        rew = pad(bk.rew[:, order])
    prob = bk.prob if bk.prob.ndim == 2 else pad(bk.prob[..., order])
    live = pad(bk.live[order], False)
    return Sorted(spos, rs, prob, rew, live, bk.gamma, bk.coef)


def state_rewards(L: Sorted) -> bool:
    """Whether the sweep carries z = rho + gamma V (state rewards) instead of V."""
    return L.rs.shape[0] != 0


def encode(L: Sorted, x: jax.Array) -> jax.Array:
    """Values in sweep positions [S + W] -> the vector the sweep carries."""
    return L.rs + L.gamma * x if state_rewards(L) else x


def decode(L: Sorted, z: jax.Array) -> jax.Array:
    """The carried vector -> values in sweep positions [S + W] (gamma > 0, as
    every model has)."""
    return (z - L.rs) / L.gamma if state_rewards(L) else z


def change(L: Sorted, new: jax.Array, old: jax.Array) -> jax.Array:
    """max |dV| between two carried vectors: float []."""
    d = jnp.max(jnp.abs(new - old))
    return d / L.gamma if state_rewards(L) else d


def _window_values(L: Sorted, x: jax.Array, lo, W: int, A: int, K: int):
    """max_a Q of the W states at positions lo .. lo + W - 1 (0 where not live),
    from the carried vector x (V, or z = rho + gamma V with state rewards)."""
    M = L.succ.shape[0]
    state_reward = state_rewards(L)
    shared = M == K
    take = lambda a: lax.dynamic_slice_in_dim(a, lo, W, axis=a.ndim - 1)  # noqa: E731
    # unsigned and promised in bounds: no index normalisation per element
    idx = take(L.succ).astype(jnp.uint32)  # [M, W]
    # one gather for all slots (measured faster than M 1-D gathers); with state
    # rewards these are already rho + gamma V
    u = x.at[idx].get(mode="promise_in_bounds")
    cols = None if M > _MAX_UNROLL else [u[m] for m in range(M)]

    def finish(acc, a):  # acc = sum_k p u: add the expected reward unless rho
        return acc if state_reward else take(L.rew[a]) + L.gamma * acc

    if cols is not None and L.coef.shape == (2,):  # slip form, shared successors
        alpha, beta = L.coef[0], L.coef[1]
        total = cols[0]
        for c in cols[1:]:
            total = total + c
        if state_reward:  # alpha >= 0: max_a Q = beta sum u + alpha max u
            top = cols[0]
            for c in cols[1:]:
                top = jnp.maximum(top, c)
            best = beta * total + alpha * top
        else:
            best = None
            for a in range(A):
                q = finish(beta * total + alpha * cols[a], a)
                best = q if best is None else jnp.maximum(best, q)
    else:
        p = L.prob if L.prob.ndim == 2 else take(L.prob)  # [A, K] or [A, K, W]
        best = None
        for a in range(A):
            if cols is None:
                ua = u if shared else u.reshape(A, K, W)[a]
                pa = p[a][:, None] if p.ndim == 2 else p[a]
                acc = jnp.sum(pa * ua, 0)
            else:
                acc = None
                for k in range(K):
                    uk = cols[k] if shared else cols[a * K + k]
                    pk = p[a, k]
                    acc = pk * uk if acc is None else acc + pk * uk
            q = finish(acc, a)
            best = q if best is None else jnp.maximum(best, q)
    assert best is not None  # A >= 1 actions
    return jnp.where(take(L.live), best, 0.0)


def sweep(L: Sorted, x: jax.Array, bands: Bands, *, window: int, num_actions: int):
    """One banded Gauss-Seidel sweep in sweep positions.

    Args:
      L: `layout(bk, bands, window)`.
      x: [S + W] the carried vector in sweep positions (`encode` of the values
        x[i] = V[order[i]], 0 on the pad).
      bands: the windows (`bands.starts[:count]`).
      window: static W.
      num_actions: static A.

    Returns:
      x [S + W] after the sweep.
    """
    W = int(window)
    A = int(num_actions)
    K = L.prob.shape[1]
    lane = jnp.arange(W, dtype=jnp.int32)
    state_reward = state_rewards(L)

    def body(i, x):
        lo = bands.starts[i]
        n = bands.starts[i + 1] - lo
        new = _window_values(L, x, lo, W, A, K)
        if state_reward:
            new = lax.dynamic_slice_in_dim(L.rs, lo, W) + L.gamma * new
        # The barrier keeps the gathers and the combine one kernel (into a fresh
        # buffer) and the in-place write a second one.
        new = lax.optimization_barrier(new)
        old = lax.dynamic_slice_in_dim(x, lo, W)
        return lax.dynamic_update_slice_in_dim(x, jnp.where(lane < n, new, old), lo, 0)

    return lax.fori_loop(0, bands.count, body, x)


def to_positions(v: jax.Array, bands: Bands, window: int) -> jax.Array:
    """V [S] -> x [S + W] in the sweep positions of `bands`."""
    return jnp.pad(v[bands.order], (0, int(window)))


def to_states(x: jax.Array, bands: Bands) -> jax.Array:
    """x [S + W] in sweep positions -> V [S]."""
    return x[bands.pos]
