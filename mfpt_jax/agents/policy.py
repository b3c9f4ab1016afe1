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

import jax
import jax.numpy as jnp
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
    over the allowed entries; 0 when none is allowed or an allowed entry is NaN.

    One pass: a reduction over (value, bit) pairs that keeps the larger value and
    ORs the bits of equal ones (a max and then a comparison with it would be two
    dependent reductions, which XLA:CPU evaluates as a nested loop in one fusion).
    """
    n = q.shape[-1]
    bits = jnp.broadcast_to(jnp.uint32(1) << jnp.arange(n, dtype=jnp.uint32), q.shape)
    if allowed is not None:
        q = jnp.where(allowed, q, -jnp.inf)
        bits = jnp.where(allowed, bits, jnp.uint32(0))

    def larger(x, y):  # (value, bits) of the maxima of two sets; NaN absorbs
        (qx, bx), (qy, by) = x, y
        keep_x, keep_y = qx >= qy, qy >= qx
        q = jnp.where(keep_x | (qx != qx), qx, qy)
        return q, jnp.where(keep_x, bx, 0) | jnp.where(keep_y, by, 0)

    init = (jnp.array(-jnp.inf, q.dtype), jnp.uint32(0))
    return lax.reduce((q, bits), init, larger, (q.ndim - 1,))[1]


def nth_bit(mask, j, n: int):
    """int32 [...]: position of the j-th (0-based) set bit of `mask` (uint32)
    among its n low bits, j < popcount(mask); 0 when there is none.

    A reduction over the n positions (bit i is the one if it is set and j set
    bits lie below it), so its result is computed once, not again in every
    fusion that uses it.
    """
    pos = jnp.arange(n, dtype=jnp.uint32)
    m, jj = mask[..., None], jnp.asarray(j)[..., None]
    below = lax.population_count(m & ((jnp.uint32(1) << pos) - 1)).astype(jnp.int32)
    hit = (((m >> pos) & 1) != 0) & (below == jj)
    return jnp.argmax(hit, -1).astype(jnp.int32)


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


def epsilon_greedy(q, eps, u):
    """Epsilon-greedy action from one uniform number, ties broken at random.

    Equals::

        if u < eps: a = floor(u / eps * A)                # uniform action
        else:       a = uniform choice among argmax ties  # from (u - eps) / (1 - eps)

    Args:
      q: float [A] action values of the current state.
      eps: float [] exploration probability in [0, 1].
      u: float32 [] uniform in [0, 1).

    Returns:
      int32 [] action.
    """
    A = q.shape[-1]
    explore = u < eps
    rand_a = jnp.clip(jnp.floor(u / jnp.maximum(eps, 1e-30) * A), 0, A - 1)
    v = (u - eps) / jnp.maximum(1.0 - eps, 1e-30)
    greedy_a = random_argmax(q, v)
    return jnp.where(explore, rand_a, greedy_a).astype(jnp.int32)


def greedy_policy(q) -> jax.Array:
    """int32 [S]: the deterministic (lowest-index) argmax of q [S, A], the
    evaluated policy."""
    return jnp.argmax(q, -1).astype(jnp.int32)


__all__ = [
    "MASK_BITS",
    "epsilon_greedy",
    "greedy_policy",
    "nth_bit",
    "nth_true",
    "random_argmax",
    "tie_mask",
]
