"""The arguments of a training run, validated, as the arrays of the compiled loop.

`prepare` checks what `train` and `train_batch` are given (plain Python, before
any tracing) and builds the run's `Spec` (static) and `Run` (arrays): the true
model as a `step.World`, the hyperparameters, the target, the reverse index of
prioritized sweeping.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mfpt_jax import _checks, chain
from mfpt_jax.agents import sweeping
from mfpt_jax.agents.config import Hyper, Static, split_config
from mfpt_jax.agents.core import Spec
from mfpt_jax.agents.step import World, make_world
from mfpt_jax.agents.table import Layout
from mfpt_jax.mdp import TabularMDP


class UnreachableTargetWarning(UserWarning):
    """The target cannot be reached from the start, or from any evaluated state:
    every policy is then trivially optimal there, and `converged` says nothing
    about learning."""


def _warn_unreachable(mdp, target, start, start_given) -> None:
    if not _checks.is_concrete(mdp.next_state, mdp.prob, mdp.terminal, target):
        return
    S, A, K = mdp.next_state.shape
    reach = np.asarray(
        chain.reaches(
            mdp.next_state.reshape(S, A * K), mdp.prob.reshape(S, A * K), target
        )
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


class Run(NamedTuple):
    """The arrays of one prepared run (what `prepare` builds; jit arguments)."""

    world: World  # the true model and what sampling and evaluation need of it
    hyper: Hyper  # float [] hyperparameters
    target: jax.Array  # bool [S] MFPT target (trials end there too)
    pred: sweeping.Predecessors | None  # reverse index (prioritized sweeping)


def spec_of(st: Static, mdp: TabularMDP) -> Spec:
    """The static structure of an agent learning on the slots of `mdp`."""
    S, A, K = mdp.next_state.shape
    lay = Layout(K=K, model=st.uses_model, prio=st.uses_ps)
    return Spec(st, S, A, lay, learned=False, terminal_target=False)


def prepare(mdp, cfg, start, target, max_iterations, eval_every, v_star):
    """Validates a run's arguments (plain Python, before any tracing) and builds
    its arrays: (spec, Run, eval_every, n_curve)."""
    _checks.mdp(mdp)
    st, hp = split_config(cfg)
    if _checks.is_concrete(mdp.gamma):
        st = st._replace(discounted=bool(float(mdp.gamma) < 1.0))
    S, A, K = mdp.next_state.shape
    max_iterations = _checks.max_iterations(max_iterations)
    if jnp.dtype(mdp.dtype).itemsize < 8 and S > 2**24:
        # The packed world table stores successor indices in the model's float
        # dtype; float32 holds integers exactly only up to 2**24.
        raise ValueError(
            f"a float32 model can have at most 2**24 = {2**24} states for the "
            f"learners (successor indices are stored as floats), got {S}; use "
            "float64 (JAX_ENABLE_X64=1)"
        )
    if eval_every is not None:
        eval_every = _checks.positive_int(eval_every, "eval_every")
    start_given = start is not None
    if start is None:
        if st.sampling == "episodic" and st.start_mode == "start":
            raise ValueError('start_mode="start" needs a start state: pass start=')
        start = 0
    elif isinstance(start, bool) or not isinstance(start, int | np.integer):
        raise TypeError(f"start must be a state index (int), got {start!r}")
    elif not 0 <= start < S:
        raise ValueError(f"start must be a state index in [0, {S}), got {start}")
    target = mdp.terminal if target is None else _checks.target_mask(target, S)
    if not bool(np.any(~np.asarray(mdp.terminal))):
        raise ValueError("mdp must have at least one non-terminal state")
    _warn_unreachable(mdp, target, int(start), start_given)
    if v_star is None:
        from mfpt_jax.solvers.optimal import optimal_values

        v_star = optimal_values(mdp)
    v_star = jnp.asarray(v_star, mdp.dtype)
    if v_star.shape != (S,):
        raise ValueError(f"v_star must have shape ({S},), got {v_star.shape}")
    pred = None
    if st.uses_ps:
        if not _checks.is_concrete(mdp.next_state, mdp.terminal):
            raise ValueError(
                "prioritized_sweeping needs a concrete mdp (its reverse "
                "index is built on the host); call train outside jit"
            )
        pred = sweeping.predecessors(mdp.next_state, mdp.terminal)
    world = make_world(mdp, target, jnp.asarray(start, jnp.int32), v_star, st=st)
    hp = Hyper(*(jnp.asarray(x, mdp.dtype) for x in hp))
    if eval_every is None:
        n_curve = 1
    else:
        n_points = -(-max_iterations // eval_every) + 1
        n_curve = 1 << max(0, math.ceil(math.log2(max(n_points, 1))))
    return spec_of(st, mdp), Run(world, hp, target, pred), eval_every, n_curve


__all__ = ["Run", "UnreachableTargetWarning", "prepare", "spec_of"]
