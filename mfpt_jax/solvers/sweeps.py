"""The loops of the ordered solvers (Gauss-Seidel, prioritized, MFPT-VI) on the
banded kernel (`solvers.banded`), and the pieces they share: the pessimistic
start, the recompute schedule, the greedy policy and the static sizes.

Everything here runs inside the solvers' jitted functions (`solvers.vi`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from mfpt_jax.solvers import backup, banded, levels
from mfpt_jax.solvers.backup import Backup
from mfpt_jax.solvers.banded import Bands

# With level bands the order is rebuilt only when more than S / REBUILD_FRACTION
# states' main successors no longer lead one level down AND their number shrank
# by less than a tenth (REBUILD_SHRINK) since the previous check. While the
# values converge, the greedy policy of the early sweeps points many states
# sideways or back (~4-10 % of the states of open and obstacle grids with slip
# 0.1 at 10^5 states; 77 % of a 1000 x 1000 grid two sweeps in, before the
# values have crossed it), and those violations die out by themselves; a level
# order rebuilt for that passing policy is worse than the one it replaces
# (316 x 316, slip 0.1: five rebuilds of ~0.1 s and no sweep saved; 1000 x
# 1000: rebuilt whenever more than S / 8 were misordered, depth 1000 -> 1808,
# six rebuilds of ~1 s and 143 sweeps; with this rule 3 rebuilds, 112 sweeps).
# A wrong order (step costs that make the path with fewest hops not the best
# one) keeps most states misordered from check to check, and is rebuilt.
REBUILD_FRACTION = 64
REBUILD_SHRINK = 0.9


def default_window(S: int) -> int:
    """Window W of the banded sweeps and of the level search for S states: the
    most states one vectorised step backs up (static). With `default_colours`,
    measured on 316 x 316 (slip 0.1) and 46^3 grids: W 2048 with C = S / 1500
    took 0.24 s where W 1024 with C = S / 600 took 0.33 s (a few more sweeps,
    fewer and fuller steps)."""
    return int(min(max(S, 1), 2048 if S > 50_000 else 256))


def search_window(S: int) -> int:
    """Queue entries the level search expands at once (static; measured on
    2D grids: 256 beat 128 and 1024 at 10^5 states)."""
    return int(min(max(S, 1), max(64, min(512, S // 400))))


def default_colours(S: int) -> int:
    """Colours C of the level bands (static): bands are the classes
    ``level mod C``, so a sweep has about C + S / W steps. Small models take few
    large bands (a step costs ~5 us whatever its size); large ones about one
    band per level or two of a 2D grid (a sweep then moves values C levels on)."""
    return int(max(16, min(4096, S // 1500)))


def num_windows(S: int, window: int, colours: int) -> int:
    """Static length of a level-band window list."""
    return -(-S // int(window)) + int(colours) + 2


def lower_start(bk: Backup) -> jax.Array:
    """V0 = min(0, r_min) / (1 - gamma) on live states, 0 on terminal ones: [S].

    r_min is the smallest expected reward of a step from a live state (with
    state rewards: the smallest reward of entering a state). A lower bound of
    every value (no policy collects less than r_min per step); 0 when gamma = 1.
    From below, values only rise, and a sweep in the right order settles a
    deterministic path at once; from an optimistic start (0 where V* < 0) the
    stale values of the states swept later win the max and only decay by gamma
    per sweep.
    """
    # state rewards rho [S] are indexed by the state entered: all of them count
    r = jnp.where(bk.live[None, :], bk.rew, jnp.inf) if bk.rew.ndim == 2 else bk.rew
    worst = jnp.minimum(0.0, jnp.min(r, initial=jnp.inf))
    g = bk.gamma
    low = jnp.where(g < 1, worst / jnp.where(g < 1, 1 - g, 1), 0.0)
    return jnp.where(bk.live, low, 0.0).astype(bk.rew.dtype)


def next_due(n, every: int, first):
    """The first sweep after sweep n (>= 0) before which the order is due: every
    `every` sweeps, or (every = 0) after sweeps first, 2 first, 4 first, ..."""
    if every:
        return (n // every + 1) * every
    k = jnp.maximum(first, 1)
    nxt = k
    # smallest k * 2^j > n (at most 31 doublings of an int32)
    for _ in range(31):
        nxt = jnp.where(nxt <= n, nxt * 2, nxt)
    return nxt


def greedy(bk: Backup, v: jax.Array) -> jax.Array:
    """argmax_a Q(s, a; V): int32 [S] (first maximiser)."""
    A, K = bk.prob.shape[:2]
    if bk.coef.shape == (2,) and bk.rew.ndim == 1 and A == K:
        # slip form with state rewards: Q[s, a] = beta sum u + alpha u_a, alpha
        # >= 0, so argmax_a Q = argmax_a u_a (when alpha > 0; all tie otherwise)
        u = bk.rew + bk.gamma * v
        cols = jnp.stack([u[bk.succ[k]] for k in range(K)])
        best = jnp.where(bk.coef[0] > 0, jnp.argmax(cols, 0), 0)
        return best.astype(jnp.int32)
    return jnp.argmax(backup.q_columns(bk, v), 0).astype(jnp.int32)


def given_bands(order: jax.Array, S: int, size: int) -> Bands:
    """Blocks of `size` of a given order (no repeats); states it leaves out are
    placed after it and never updated."""
    n = order.shape[0]
    listed = jnp.zeros(S, bool).at[order].set(True)
    rest, _ = levels.compact(~listed)
    full = jnp.concatenate([order.astype(jnp.int32), rest[: S - n]])
    b = banded.block_bands(full, size)
    nb = -(-n // size)
    w = jnp.arange(b.starts.shape[0], dtype=jnp.int32)
    # windows cover positions [0, n) only: starts[nb] = n ends the last one
    starts = jnp.where(w <= nb, jnp.minimum(w * size, n), S).astype(jnp.int32)
    return b._replace(starts=starts, count=jnp.array(nb, jnp.int32))


def run(bk, L, x, bands, tol, max_sweeps, window):
    """Banded sweeps in one fixed order until the change is <= tol.

    Returns (V [S], sweeps, last change)."""
    A = bk.prob.shape[0]

    def cond(c):
        return (c[1] < max_sweeps) & (c[2] > tol)

    def body(c):
        z, n, _ = c
        new = banded.sweep(L, z, bands, window=window, num_actions=A)
        return new, n + 1, banded.change(L, new, z)

    inf = jnp.array(jnp.inf, x.dtype)
    z = banded.encode(L, x)
    z, n, delta = lax.while_loop(cond, body, (z, jnp.array(0), inf))
    x = banded.decode(L, z)
    return banded.to_states(x, bands), n, delta


def reordered(
    bk, v0, tol, max_sweeps, window, build, every, token, check=None, first=None
):
    """Banded sweeps with the order built by `build` before sweep 0 and rebuilt at
    the due sweeps after it (`next_due`), where `check` says so.

    `build(v, n, token) -> (bands, token)`: the bands for the values V [S]
    before sweep n; `check(v, n, token) -> (bool, token)` (cheap; default:
    always True);
    `token` carries what they share (e.g. the last levels; its initial value
    has the structure of those `build` returns); `first(token) -> int`: the
    first due sweep of the doubling schedule (default 1).

    Each epoch rebuilds (if due) and then runs the sweeps up to the next due
    point in an inner loop that carries only the values: carried through a
    `lax.cond` every sweep, the layout (M * S entries) was copied every sweep.
    `build` is traced once (the first order is the rebuild of epoch 0).

    Returns (V [S], sweeps, last change).
    """
    S = v0.shape[0]
    A = bk.prob.shape[0]
    # a placeholder of the shapes `build` returns (identity order, no windows):
    # epoch 0 replaces it before any sweep
    shape = jax.eval_shape(build, v0, jnp.array(0, jnp.int32), token)[0]
    ids = jnp.arange(S, dtype=jnp.int32)
    bands = Bands(ids, ids, jnp.zeros_like(shape.starts), jnp.array(0, jnp.int32))
    L = banded.layout(bk, bands, window)
    x = banded.encode(L, banded.to_positions(v0, bands, window))

    def more(n, delta):
        return (n < max_sweeps) & (delta > tol)

    def epoch(c):
        x, n, delta, bands, L, token, start = c
        v = banded.to_states(banded.decode(L, x), bands)

        def switch(token):
            new, token = build(v, n, token)
            L = banded.layout(bk, new, window)
            x = banded.encode(L, banded.to_positions(v, new, window))
            return x, new, L, token

        need = n == 0
        if check is not None:
            want, token = check(v, n, token)
            need |= want
        else:
            need = jnp.array(True)
        x, bands, L, token = lax.cond(need, switch, lambda t: (x, bands, L, t), token)
        if first is not None:
            start = jnp.where(n == 0, first(token), start)
        stop = next_due(n, every, start)

        def inner(ic):
            x, n, _ = ic
            new = banded.sweep(L, x, bands, window=window, num_actions=A)
            return new, n + 1, banded.change(L, new, x)

        x, n, delta = lax.while_loop(
            lambda ic: more(ic[1], ic[2]) & (ic[1] < stop), inner, (x, n, delta)
        )
        return x, n, delta, bands, L, token, start

    inf = jnp.array(jnp.inf, x.dtype)
    one = jnp.array(1, jnp.int32)
    init = (x, jnp.array(0, jnp.int32), inf, bands, L, token, one)
    c = lax.while_loop(lambda c: more(c[1], c[2]), epoch, init)
    x, n, delta, bands, L = c[:5]
    return banded.to_states(banded.decode(L, x), bands), n, delta
