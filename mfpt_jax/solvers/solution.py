"""The result record of the exact solvers."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mfpt_jax.mdp import q_values


class Solution(NamedTuple):
    """Result of an exact solver."""

    values: jax.Array  # [S] state values
    q: jax.Array  # [S, A] action values of `values` (one more backup)
    policy: jax.Array  # int32 [S] greedy policy of `values`
    sweeps: jax.Array  # int [] sweeps performed
    backups: jax.Array  # int [] state-action backups performed
    residual: jax.Array  # float [] sup-norm change of V in the last sweep
    converged: jax.Array  # bool [] residual <= tol


def finish(mdp, v, sweeps, delta, tol, q=None):
    q = q_values(mdp, v) if q is None else q
    policy = jnp.argmax(q, -1).astype(jnp.int32)
    per_sweep = jnp.sum(~mdp.terminal) * mdp.num_actions
    return Solution(v, q, policy, sweeps, sweeps * per_sweep, delta, delta <= tol)
