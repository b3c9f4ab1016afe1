"""Whether a run's target can be reached at all: `UnreachableTargetWarning`.

`train` and `train_batch` warn before compiling when the target cannot be reached
from the start state (or from any evaluated state): every policy is then
trivially optimal there, and `converged` says nothing about learning.
"""

from __future__ import annotations

import warnings

import jax
import numpy as np

from mfpt_jax import _checks, chain


class UnreachableTargetWarning(UserWarning):
    """The target cannot be reached from the start, or from any evaluated state:
    every policy is then trivially optimal there, and `converged` says nothing
    about learning."""


# compiled once per shape: run eagerly, the search's loops cost ~0.7 s per call
# at 725 states (measured: more than 2 M Q-learning updates)
_reaches = jax.jit(chain.reaches)


def warn_unreachable(mdp, target, start, start_given) -> None:
    if not _checks.is_concrete(mdp.next_state, mdp.prob, mdp.terminal, target):
        return
    S, A, K = mdp.next_state.shape
    reach = np.asarray(
        _reaches(mdp.next_state.reshape(S, A * K), mdp.prob.reshape(S, A * K), target)
    )
    target = np.asarray(target)
    if start_given and not reach[start]:
        where = f"from the start state {start}"
    elif not np.any(reach & ~target & ~np.asarray(mdp.terminal)):
        where = "from any non-terminal state"
    else:
        return
    warnings.warn(
        f"the target cannot be reached {where}: every policy is trivially optimal "
        "there, so `converged` will say nothing about learning",
        UnreachableTargetWarning,
        stacklevel=4,
    )


__all__ = ["UnreachableTargetWarning", "warn_unreachable"]
