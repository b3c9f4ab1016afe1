"""The training loop: one learner on a known world until its policy is optimal.

`train` runs an agent (`core.AgentState`) on the true model (`step.World`): the
whole run is one compiled program, a `while_loop` over evaluation chunks (stop at
the optimal policy or `max_iterations`), each chunk `step.run_until` the next
evaluation point. At each point the greedy policy of Q is evaluated on the true
model (no samples consumed). `batch` runs many seeds (`train_batch`) and times
the loop (`time_train`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from mfpt_jax import _checks, chain
from mfpt_jax.agents import _random, core, level_plan, sweeping
from mfpt_jax.agents import policy as policy_lib
from mfpt_jax.agents.config import (
    AgentConfig,
    Hyper,
    Static,
    default_q_init,
    split_config,
)
from mfpt_jax.agents.core import AgentState, Spec
from mfpt_jax.agents.model import LearnedModel
from mfpt_jax.agents.progress import flag as progress_flag
from mfpt_jax.agents.progress import point as report_point
from mfpt_jax.agents.progress import shown as progress_shown
from mfpt_jax.agents.reach import UnreachableTargetWarning, warn_unreachable
from mfpt_jax.agents.step import BLOCK, World, make_world, run_until
from mfpt_jax.agents.table import Counters, Layout, model_of
from mfpt_jax.mdp import TabularMDP, policy_chain, policy_evaluation


class TrainResult(NamedTuple):
    """Outcome of one run; under `train_batch` every field gains a leading [B]."""

    q: jax.Array  # float [S, A] final action values
    converged: jax.Array  # bool [] greedy policy optimal at some evaluation point
    iterations_to_optimal: jax.Array  # int32 [] first such point (else iterations)
    trials: jax.Array  # int32 [] trials with at least one iteration
    iterations: jax.Array  # int32 [] real transitions sampled in the run
    backups: jax.Array  # int32 [] planning backups (model backups, replays)
    plans: jax.Array  # int32 [] MFPT-VI plans run
    curve_iterations: jax.Array  # int32 [E] iterations at each evaluation (-1 pad)
    curve_trials: jax.Array  # int32 [E] trials at each evaluation (-1 pad)
    curve_backups: jax.Array  # int32 [E] planning backups at each evaluation
    curve_gap: jax.Array  # float [E] max_s V*(s) - V^pi(s) on the evaluated states
    curve_dq: jax.Array  # float [E] sup-norm change of Q since the previous point
    paper_iterations: jax.Array  # int32 [] first point with curve_dq < dq_tol, or -1
    model: LearnedModel | None  # final learned model (None for q_learning)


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
    depth = 1
    if st.uses_mfpt and st.plan_order == "levels":
        depth = level_plan.support_depth(mdp.next_state, mdp.terminal)
    return Spec(st, S, A, lay, learned=False, terminal_target=False, plan_depth=depth)


# ----------------------------------------------------------------------------------
# The whole run


def _init_state(spec: Spec, run: Run, key) -> AgentState:
    st, env, mdp = spec.static, run.world, run.world.mdp
    kp = _random.run_key(key)
    state = core.init_state(
        spec,
        kp,
        q_init=run.hyper.q_init,
        successors=mdp.next_state,
        terminal=mdp.terminal,
        target=run.target,
        gamma=mdp.gamma,
        hyper=run.hyper,
        pred=run.pred,
        dtype=mdp.dtype,
    )
    w0 = _random.words(kp, jnp.array(_random.INIT_COUNTER, jnp.uint32), 1, (0,))[0]
    if st.sampling == "episodic" and st.start_mode == "start":
        s0 = env.start
    else:
        s0 = env.starts[_random.below(w0[1], env.n_starts)]
    ctr = state.counters.at[Counters.position("state")].set(s0)
    return state._replace(counters=ctr)


def _evaluate(st: Static, env: World, q, last_policy, last_v):
    """Gap max_s V*(s) - V^pi(s) of the greedy policy of q on the true model; the
    solve is skipped when the policy has not changed."""
    mdp = env.mdp
    S = mdp.num_states
    method = st.eval_method
    if method == "auto":
        method = "dense" if S <= chain.EVAL_DENSE_MAX_STATES else "jacobi"
    policy = policy_lib.greedy_policy(q)  # evaluated: deterministic argmax
    changed = jnp.any(policy != last_policy)

    def solve():
        if not st.discounted:  # gamma = 1: needs the almost-sure analysis
            return policy_evaluation(mdp, policy, method=method)
        # gamma < 1: every state's value is finite; a plain solve on the
        # non-terminal states (compiles in a fraction of the general case).
        nxt, prob, rew = policy_chain(mdp, policy)
        b = jnp.sum(prob * rew, -1)
        active = ~mdp.terminal
        if method == "dense":
            return chain.solve_dense(nxt, prob, b, active, mdp.gamma)
        tol = 1e-12 if mdp.dtype.itemsize >= 8 else 1e-7
        return chain.solve_iterative(
            nxt, prob, b, active, mdp.gamma, tol=tol, max_iters=10_000_000
        )[0]

    v = lax.cond(changed, solve, lambda: last_v)
    gap = jnp.max(jnp.where(env.eval_mask, env.v_star - v, -jnp.inf))
    return jnp.maximum(gap, 0.0), policy, v


def train_impl(
    key,
    run: Run,
    max_iterations,
    *,
    spec: Spec,
    eval_every,
    n_curve,
    progress: bool = False,
    run_id=0,
):
    """One run (traceable; `train` is its compiled form). With `progress`, each
    evaluation point is reported as run `run_id` (`agents.progress`)."""
    st, env, hp = spec.static, run.world, run.hyper
    state = _init_state(spec, run, key)
    S = spec.num_states
    dtype = state.table.dtype
    max_iterations = jnp.asarray(max_iterations, jnp.int32)
    if eval_every is None:
        state = run_until(spec, env, state, max_iterations, BLOCK)
        it = state.stats.iterations
        if progress:
            report_point(run_id, it, jnp.array(False))
        return _result(spec, state, jnp.array(False), it, n_curve, None, -1)

    L = min(eval_every, BLOCK)
    q0 = state.table[..., 0]
    gap0, pol0, v0 = _evaluate(
        st, env, q0, jnp.full(S, -1, jnp.int32), jnp.zeros(S, dtype)
    )
    done0 = gap0 <= hp.tol * env.value_scale
    if progress:
        report_point(run_id, jnp.zeros((), jnp.int32), done0)
    neg = jnp.full(n_curve, -1, jnp.int32)
    curves = (
        neg.at[0].set(0),
        neg.at[0].set(0),
        neg.at[0].set(0),
        jnp.full(n_curve, jnp.inf, dtype).at[0].set(gap0),
        jnp.full(n_curve, jnp.inf, dtype),
    )
    carry = (
        state,
        done0,
        jnp.ones((), jnp.int32),
        pol0,
        v0,
        q0,
        curves,
        jnp.full((), -1, jnp.int32),
    )

    def cond(c):
        state, done = c[0], c[1]
        return ~done & (state.stats.iterations < max_iterations)

    def body(c):
        state, _, e, pol, v, q_prev, curves, paper = c
        end = jnp.minimum(state.stats.iterations + eval_every, max_iterations)
        state = run_until(spec, env, state, end, L)
        q = state.table[..., 0]
        gap, pol, v = _evaluate(st, env, q, pol, v)
        dq = jnp.max(jnp.abs(q - q_prev))
        at = jnp.minimum(e, n_curve - 1)
        it = state.stats.iterations
        ci, ct, cb, cg, cd = curves
        curves = (
            ci.at[at].set(it),
            ct.at[at].set(_trials(st, state)),
            cb.at[at].set(state.stats.backups),
            cg.at[at].set(gap),
            cd.at[at].set(dq),
        )
        paper = jnp.where((paper < 0) & (dq < hp.dq_tol * env.value_scale), it, paper)
        done = gap <= hp.tol * env.value_scale
        if progress:
            report_point(run_id, it, done)
        return (state, done, e + 1, pol, v, q, curves, paper)

    state, done, _, _, _, _, curves, paper = lax.while_loop(cond, body, carry)
    return _result(spec, state, done, state.stats.iterations, n_curve, curves, paper)


compiled_train = jax.jit(
    train_impl, static_argnames=("spec", "eval_every", "n_curve", "progress")
)


def _trials(st: Static, state: AgentState):
    """Trials with at least one iteration (uniform sampling: every iteration)."""
    c = state.stats
    if st.sampling == "uniform":
        return c.iterations
    return c.trials + (c.trial_step > 0).astype(jnp.int32)


def _result(spec: Spec, state, done, it_opt, n_curve, curves, paper):
    st = spec.static
    if curves is None:
        neg = jnp.full(n_curve, -1, jnp.int32)
        infs = jnp.full(n_curve, jnp.inf, state.table.dtype)
        curves = (neg, neg, neg, infs, infs)
    c = state.stats
    return TrainResult(
        q=state.table[..., 0],
        converged=done,
        iterations_to_optimal=it_opt,
        trials=_trials(st, state),
        iterations=c.iterations,
        backups=c.backups,
        plans=c.plans,
        curve_iterations=curves[0],
        curve_trials=curves[1],
        curve_backups=curves[2],
        curve_gap=curves[3],
        curve_dq=curves[4],
        paper_iterations=jnp.asarray(paper, jnp.int32),
        model=model_of(state.table, spec.layout) if st.uses_model else None,
    )


# ----------------------------------------------------------------------------------
# Public entry points


def optimal_values(mdp: TabularMDP) -> jax.Array:
    """V* [S] at any gamma: `mfpt_jax.solvers.optimal.optimal_values`."""
    from mfpt_jax.solvers.optimal import optimal_values as exact

    return exact(mdp)


def prepare(mdp, cfg, start, target, max_iterations, eval_every, v_star):
    """Validates a run's arguments (plain Python, before any tracing) and builds
    its arrays: (spec, Run, eval_every, n_curve)."""
    _checks.mdp(mdp)
    st, hp = split_config(cfg)
    hp = hp._replace(q_init=default_q_init(cfg, mdp.reward, mdp.prob))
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
    warn_unreachable(mdp, target, int(start), start_given)
    if v_star is None:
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


def train(
    key,
    mdp: TabularMDP,
    cfg: AgentConfig,
    *,
    start=None,
    target=None,
    max_iterations: int = 1_000_000,
    eval_every: int | None = 1000,
    v_star=None,
    progress: bool = False,
) -> TrainResult:
    """Runs one agent until its greedy policy is optimal or `max_iterations`.

    Every `eval_every` iterations (no samples consumed) the greedy policy of Q is
    evaluated on the true model; the run stops at the first point where
    max_s (V*(s) - V^pi(s)) <= cfg.tol over the states that can reach the target
    (uniform sampling, or random trial starts) or at `start` (start_mode="start").
    With `eval_every=None` it runs exactly `max_iterations` iterations, with no
    evaluation (for timing). Changing `max_iterations` does not recompile, except
    that the curve length grows in powers of two.

    The agent is the functional `Agent`'s (same update, planners and random
    words), given the true model's successor lists as its `support`; to learn
    from an environment without a model, drive an `Agent` yourself.

    Args:
      key: a jax.random key (consumed).
      mdp: the true model: the world the agent samples. The agent's learned model
        uses only its successor structure.
      cfg: the agent.
      start: fixed start state (needed by start_mode="start").
      target: goal state index or bool mask [S] (default: mdp.terminal); trials
        end on it, MFPT is computed into it.
      max_iterations: cap on real transitions.
      eval_every: iterations between evaluations, or None.
      v_star: optimal values [S] if already known (default: `optimal_values`).
      progress: show a tqdm bar of the iterations, advanced at each evaluation
        point from inside the compiled loop (`agents.progress`); the result is
        bitwise the same. The call then returns once the run has finished.

    Returns:
      A `TrainResult`.
    """
    progress = progress_flag(progress)
    spec, run, eval_every, n_curve = prepare(
        mdp, cfg, start, target, max_iterations, eval_every, v_star
    )
    if not progress:  # the program without callbacks
        return compiled_train(
            key, run, max_iterations, spec=spec, eval_every=eval_every, n_curve=n_curve
        )
    with progress_shown(1, max_iterations, True):
        out = compiled_train(
            key,
            run,
            max_iterations,
            spec=spec,
            eval_every=eval_every,
            n_curve=n_curve,
            progress=True,
        )
        return jax.block_until_ready(out)


__all__ = [
    "Run",
    "TrainResult",
    "UnreachableTargetWarning",
    "optimal_values",
    "prepare",
    "spec_of",
    "train",
    "train_impl",
]
