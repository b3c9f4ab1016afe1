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


def nth_true(mask, j):
    """Index of the j-th True entry (0-based) of a small bool vector [n].

    No cumsum: a rank matrix keeps it inside one fusion of the hot loop.
    """
    n = mask.shape[-1]
    below = jnp.arange(n)[None, :] < jnp.arange(n)[:, None]
    rank = jnp.sum(jnp.where(below, mask[..., None, :], False), -1)
    return jnp.argmax(mask & (rank == jnp.asarray(j)[..., None]), -1).astype(jnp.int32)


def random_argmax(q, u, allowed=None):
    """A uniformly random index among the maxima of `q [..., n]`.

    Args:
      q: float [..., n] values.
      u: float [...] uniform numbers in [0, 1), one per row.
      allowed: optional bool [..., n]; the maximum is taken over allowed entries
        (a row with none allowed gets index 0).

    Returns:
      int32 [...] chosen indices.
    """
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


__all__ = ["epsilon_greedy", "greedy_policy", "nth_true", "random_argmax"]
