"""Counter-based random words for the learners' hot loops.

Every random number a run uses is a pure function of (run key, iteration index,
slot): the pair of 32-bit words of iteration i, slot j is
threefry2x32(run_key, (i, j)). A block of iterations draws all its words in one
vectorised call before its loop (a key split per step is ~70x slower: see
docs/design.md, "Facts measured on this machine"), and because the words do not
depend on how the run is cut into blocks, a run evaluated every 1000 iterations
and the same run timed without evaluation follow the same trajectory.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.extend.random import threefry_2x32

INIT_COUNTER = 0xFFFFFFFF  # the "iteration" whose words draw the first state


def run_key(key) -> jax.Array:
    """uint32 [2] threefry key of a run, drawn from `key` (any PRNG impl)."""
    if isinstance(key, jax.Array) and jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.bits(key, (2,), jnp.uint32)
    key = jnp.asarray(key)
    if key.shape != (2,) or key.dtype != jnp.uint32:
        raise TypeError(
            "key must be a jax.random.key or a legacy uint32[2] PRNGKey, got "
            f"{key.dtype} {key.shape}"
        )
    return jax.random.bits(key, (2,), jnp.uint32)


def words(kp, first, length: int, slots: tuple[int, ...]) -> jax.Array:
    """uint32 [length, 2 * len(slots)] words of iterations first..first+length-1.

    Column 2m and 2m+1 are the two words of slot `slots[m]`.
    """
    n = len(slots)
    it = (first.astype(jnp.uint32) + jnp.arange(length, dtype=jnp.uint32))[:, None]
    it = jnp.broadcast_to(it, (length, n)).ravel()
    sl = jnp.broadcast_to(jnp.asarray(slots, jnp.uint32), (length, n)).ravel()
    out = threefry_2x32(kp, jnp.concatenate([it, sl]))
    w0, w1 = out[: length * n], out[length * n :]
    return jnp.stack([w0, w1], -1).reshape(length, 2 * n)


def unit(w) -> jax.Array:
    """float32 uniform in [0, 1) from the top 24 bits of a word (exact)."""
    return (w >> 8).astype(jnp.float32) * jnp.float32(2.0**-24)


def below(w, n) -> jax.Array:
    """int32 uniform in [0, n) from a word: floor(w * n / 2^32) (n < 2^31).

    The 32x32 -> 64-bit high product in 16-bit limbs, so it needs no x64.
    """
    w = w.astype(jnp.uint32)
    n = jnp.asarray(n).astype(jnp.uint32)
    wh, wl = w >> 16, w & 0xFFFF
    nh, nl = n >> 16, n & 0xFFFF
    m1 = wh * nl + ((wl * nl) >> 16)
    m2 = wl * nh + (m1 & 0xFFFF)
    return (wh * nh + (m1 >> 16) + (m2 >> 16)).astype(jnp.int32)


PLAN_COUNTER = 0xFFFFFFFE  # the "iteration" whose words key the plans


def plan_words(kp, plan, rnd, n: int) -> jax.Array:
    """uint32 [n, 2] words of round `rnd` of plan number `plan` (one row per
    state): threefry2x32 under a key drawn from (PLAN_COUNTER, plan), so they
    never coincide with the hot loop's (iteration, slot) words."""
    pk = threefry_2x32(
        kp, jnp.stack([jnp.uint32(PLAN_COUNTER), jnp.asarray(plan).astype(jnp.uint32)])
    )
    r = jnp.broadcast_to(jnp.asarray(rnd).astype(jnp.uint32), (n,))
    out = threefry_2x32(pk, jnp.concatenate([r, jnp.arange(n, dtype=jnp.uint32)]))
    return jnp.stack([out[:n], out[n:]], -1)
