"""Action choices of a learner: epsilon-greedy behaviour with random tie-breaking.

Wherever a learner *chooses* a greedy action (its behaviour, the greedy policy its
MFPT plan ranks states by) ties are broken uniformly at random, the convention of
Sutton & Barto: with lowest-index ties a zero-initialised agent on a zero-reward
task takes the same action in every state and can walk into one wall forever.
The *evaluated* policy (`TrainResult`, `greedy_policy`) is the deterministic
argmax, the policy one would deploy.

Each choice consumes one uniform number `u` in [0, 1) and no extra random words:
`u < eps` explores with action `floor(u / eps * A)`; otherwise
`(u - eps) / (1 - eps)` is again uniform in [0, 1) and picks among the tied
greedy actions. With 24-bit `u` the bias of either pick is below 2^-24 * A.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax


def nth_true(mask, j):
    """Index of the j-th True entry (0-based) of a small bool vector [n].

    No cumsum: a rank matrix keeps it inside one fusion of the hot loop.
    """
    n = mask.shape[-1]
    below = jnp.arange(n)[None, :] < jnp.arange(n)[:, None]
    rank = jnp.sum(jnp.where(below, mask[..., None, :], False), -1)
    return jnp.argmax(mask & (rank == jnp.asarray(j)[..., None]), -1).astype(jnp.int32)


MASK_BITS = 32  # rows up to this long use the bit-mask path of `random_argmax`


def tie_mask(q, allowed=None):
    """uint32 [...]: bit i set iff entry i of `q [..., n]` (n <= 32) is a maximum
    over the allowed entries; 0 when none is allowed. With a NaN among the
    allowed entries the mask is some subset of them (no NaN test in the hot
    loop's reduction).

    One pass: a reduction over (value, bit) pairs that keeps the larger value and
    ORs the bits of equal ones (a max and then a comparison with it would be two
    dependent reductions, which XLA:CPU evaluates as a nested loop in one fusion).
    """
    n = q.shape[-1]
    bits = jnp.broadcast_to(jnp.uint32(1) << jnp.arange(n, dtype=jnp.uint32), q.shape)
    if allowed is not None:
        q = jnp.where(allowed, q, -jnp.inf)
        bits = jnp.where(allowed, bits, jnp.uint32(0))

    def larger(x, y):  # (value, bits) of the maxima of two sets
        (qx, bx), (qy, by) = x, y
        keep_x, keep_y = qx >= qy, qy >= qx
        return jnp.where(keep_x, qx, qy), jnp.where(keep_x, bx, 0) | jnp.where(
            keep_y, by, 0
        )

    init = (jnp.array(-jnp.inf, q.dtype), jnp.uint32(0))
    return lax.reduce((q, bits), init, larger, (q.ndim - 1,))[1]


SELECT_BITS = 10  # masks of up to this many bits index one table directly


@functools.cache
def select_table(width: int) -> np.ndarray:
    """int8 [2**width * width]: entry width * m + j is the position of the j-th
    (0-based) set bit of m (0 where m has at most j set bits)."""
    out = np.zeros((2**width, width), np.int8)
    for m in range(2**width):
        ones = [i for i in range(width) if m >> i & 1]
        out[m, : len(ones)] = ones
    return out.ravel()


def nth_bit(mask, j, n: int):
    """int32 [...]: position of the j-th (0-based) set bit of `mask` (uint32)
    among its n low bits, for 0 <= j < max(popcount(mask), 1) (the caller's
    promise: no clipping here); 0 when mask is 0.

    A table lookup (`select_table`; for n > SELECT_BITS byte by byte), so the
    fusions that use the result can each recompute it at the cost of a load.
    """
    j = jnp.asarray(j).astype(jnp.int32)
    if n <= SELECT_BITS:
        at = mask.astype(jnp.int32) * n + j
        return _take(jnp.asarray(select_table(n)), at).astype(jnp.int32)
    table = jnp.asarray(select_table(8))
    out = jnp.zeros(jnp.shape(j), jnp.int32)
    for k in range(-(-n // 8)):
        byte = ((mask >> (8 * k)) & 0xFF).astype(jnp.int32)
        c = lax.population_count(byte)
        pos = 8 * k + _take(table, byte * 8 + jnp.clip(j, 0, 7)).astype(jnp.int32)
        out = jnp.where((j >= 0) & (j < c), pos, out)
        j = j - c
    return out


def _take(table, at):
    """table[at] for a scalar or batched index (a dynamic slice when scalar: no
    gather of its own in the hot loop)."""
    if jnp.ndim(at) == 0:
        return lax.dynamic_index_in_dim(table, at, 0, keepdims=False)
    return table[at]


def random_argmax(q, u, allowed=None):
    """A uniformly random index among the maxima of `q [..., n]`.

    Equals::

        m = max(q[allowed]); ties = [i for i in allowed if q[i] == m]
        return ties[min(floor(u * len(ties)), len(ties) - 1)]   # 0 if no ties

    (index 0 where nothing is allowed or an allowed entry is NaN). Rows of at
    most `MASK_BITS` entries go through a bit mask of the ties (`tie_mask`,
    `nth_bit`): one reduction and scalar ops, the hot loop's form.

    Args:
      q: float [..., n] values.
      u: float [...] uniform numbers in [0, 1), one per row.
      allowed: optional bool [..., n]; the maximum is taken over allowed entries
        (a row with none allowed gets index 0).

    Returns:
      int32 [...] chosen indices.
    """
    n = q.shape[-1]
    if n <= MASK_BITS:
        mask = tie_mask(q, allowed)
        n_ties = lax.population_count(mask).astype(jnp.int32)
        j = jnp.floor(u * n_ties).astype(jnp.int32)
        j = jnp.clip(j, 0, jnp.maximum(n_ties - 1, 0))
        return nth_bit(mask, j, n)
    if allowed is not None:
        q = jnp.where(allowed, q, -jnp.inf)
    ties = q == q.max(-1, keepdims=True)
    if allowed is not None:
        ties = ties & allowed
    n_ties = jnp.sum(ties, -1)
    j = jnp.floor(u * n_ties).astype(jnp.int32)
    j = jnp.clip(j, 0, jnp.maximum(n_ties - 1, 0))
    return nth_true(ties, j)


def behaviour_draws(u, eps, n_actions: int):
    """What an epsilon-greedy choice needs of its uniform number, before Q is known
    (the training loop computes it for a whole block of iterations at once).

    Args:
      u: float32 [...] uniforms in [0, 1); eps: float [...] (or []) exploration
        probabilities in [0, 1].

    Returns:
      (explore int32 [...]: the uniform action floor(u / eps * A) where u < eps,
      else -1; v float [...]: (u - eps) / (1 - eps), again uniform in [0, 1),
      which picks among the greedy ties).
    """
    A = n_actions
    eps = jnp.asarray(eps)
    explore = u < eps
    rand_a = jnp.clip(jnp.floor(u / jnp.maximum(eps, 1e-30) * A), 0, A - 1)
    v = (u - eps) / jnp.maximum(1.0 - eps, 1e-30)
    return jnp.where(explore, rand_a, -1).astype(jnp.int32), v


def epsilon_greedy_drawn(q, explore, v):
    """The epsilon-greedy action of q [A] from `behaviour_draws` (one row):
    `explore` if it is >= 0, else `random_argmax(q, v)`."""
    return jnp.where(explore >= 0, explore, random_argmax(q, v)).astype(jnp.int32)


def epsilon_greedy(q, eps, u):
    """Epsilon-greedy action from one uniform number, ties broken at random.

    Equals::

        if u < eps: a = floor(u / eps * A)                # uniform action
        else:       a = uniform choice among argmax ties  # from (u - eps) / (1 - eps)

    (`behaviour_draws` then `epsilon_greedy_drawn`, the training loop's two
    halves).

    Args:
      q: float [A] action values of the current state.
      eps: float [] exploration probability in [0, 1].
      u: float32 [] uniform in [0, 1).

    Returns:
      int32 [] action.
    """
    return epsilon_greedy_drawn(q, *behaviour_draws(u, eps, q.shape[-1]))


def greedy_policy(q) -> jax.Array:
    """int32 [S]: the deterministic (lowest-index) argmax of q [S, A], the
    evaluated policy."""
    return jnp.argmax(q, -1).astype(jnp.int32)


__all__ = [
    "MASK_BITS",
    "behaviour_draws",
    "epsilon_greedy",
    "epsilon_greedy_drawn",
    "greedy_policy",
    "nth_bit",
    "nth_true",
    "random_argmax",
    "tie_mask",
]
