"""One learner, composed: the real-experience Q update plus optional planners.

An *iteration* is one real transition sampled from the true model; a *trial* is
one episode (DESIGN.md section 4). Every algorithm does the Q-learning update on
each real transition; model-based ones also count it in their learned model, then:

  * dyna_q: `planning_steps` replayed updates on seen pairs, drawn from the model;
  * mfpt_q: every `plan_every` trials (episodic) or iterations (uniform), MFPT-VI
    on the learned model: the MFPT order of its greedy policy (recomputed every
    `mfpt_every` plans), then `sweeps_per_plan` Gauss-Seidel sweeps of Q;
  * mfpt_dyna: both;
  * prioritized_sweeping: `planning_steps` pops of a priority queue of pairs by
    |TD error| through the model, predecessors pushed after each backup.

The whole run is one compiled program: a `while_loop` over evaluation chunks
(stop at the optimal policy or `max_iterations`), in each a loop over blocks of
iterations whose random words are drawn in bulk (`_random`), in each a
`while_loop` over iterations that stops early when a plan is due, so planning runs
between iterations without a `lax.cond` in the hot loop (a cond carrying the Q
table there costs a copy of it per step: measured 10x slower). The agent's state
is packed (`planners.Layout`, and one int32 counter vector) so that each hot loop
body stays within XLA:CPU's sequential-execution limit of 8 thunks.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import Mesh
from jax.sharding import PartitionSpec as P

from mfpt_jax import _checks, chain
from mfpt_jax.agents import _random, planners
from mfpt_jax.agents import policy as policy_lib
from mfpt_jax.agents.config import AgentConfig, Hyper, Static, split_config
from mfpt_jax.agents.model import LearnedModel, canonical_slots
from mfpt_jax.agents.planners import Layout
from mfpt_jax.mdp import (
    TabularMDP,
    _policy_evaluation,
    policy_chain,
)

BLOCK = 4096  # iterations whose random words are drawn together (at most)

# Fields of the agent's int32 counter vector.
_S, _T, _IT, _EP, _BK, _PL, _PD, _NS = range(8)
_NCTR = 8


class UnreachableTargetWarning(UserWarning):
    """The target cannot be reached from the start, or from any evaluated state:
    every policy is then trivially optimal there, and `converged` says nothing
    about learning."""


def _warn_unreachable(mdp, target, start, start_given, st: Static) -> None:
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


class _Env(NamedTuple):
    """What one run needs of the world, precomputed once per run."""

    mdp: TabularMDP  # the true model (sampled; evaluated on at evaluation points)
    world: jax.Array  # float [S, A, K, 4] successor, reward, cumulative prob (inf
    #                   from the last positive slot), canonical slot (floats, exact)
    flags: jax.Array  # int32 [S] bit 0: terminal, bit 1: trials end here
    target: jax.Array  # bool [S] MFPT target
    starts: jax.Array  # int32 [S] non-terminal states first
    n_starts: jax.Array  # int32 [] number of non-terminal states
    start: jax.Array  # int32 [] fixed start state
    eval_mask: jax.Array  # bool [S] states where optimality is checked
    v_star: jax.Array  # float [S] optimal values
    value_scale: jax.Array  # float [] max |V*| over the evaluated states
    pred: planners.Predecessors | None


class _Agent(NamedTuple):
    tab: jax.Array  # float [S, A, C] Q and count statistics (planners.Layout)
    ctr: jax.Array  # int32 [8] state, trial step, iteration, trials completed,
    #                 backups, plans, plan pending, observed states
    seen: jax.Array | None  # int32 [S] observed states (Dyna)
    order: jax.Array | None  # int32 [S] MFPT sweep order
    sv: jax.Array | None  # float [S, 2] queue max priority and V (prioritized)


def _row(x, i):
    """x[i] as a dynamic slice with a scalar start (JAX's gather lowering would
    build an index vector in a fusion of its own: one more thunk per step)."""
    return lax.dynamic_index_in_dim(x, i, 0, keepdims=False)


def _layout(st: Static, K: int) -> Layout:
    return Layout(K=K, model=st.uses_model, prio=st.uses_ps)


# ----------------------------------------------------------------------------------
# One iteration


def _slots(st: Static, K: int) -> tuple[int, ...]:
    """Counter slots of one iteration's words: real step, then planning."""
    real = (0,) if K == 1 else (0, 1)
    dyna = ()
    if st.uses_dyna:
        per = 1 if K == 1 else 2
        dyna = tuple(range(2, 2 + per * st.planning_steps))
    return real + dyna


def _schedule(fn, value, count, dtype):
    return jnp.asarray(fn(count) if fn is not None else value, dtype)


def _step(st: Static, hp: Hyper, env: _Env, ag: _Agent, w) -> _Agent:
    """One real transition, its Q update, model update and per-step planning.

    Written to keep XLA's thunk count low: one gather of the agent's rows of s,
    one of the world's data of (s, a), one row write (see planners.Layout)."""
    mdp = env.mdp
    S, A, K = mdp.next_state.shape
    lay = _layout(st, K)
    tab, c = ag.tab, ag.ctr
    it = c[_IT]
    alpha = _schedule(st.alpha_fn, hp.alpha, it, tab.dtype)
    eps = _schedule(st.epsilon_fn, hp.epsilon, it, jnp.float32)
    draw_state = env.starts[_random.below(w[1], env.n_starts)]
    s = draw_state if st.sampling == "uniform" else c[_S]
    blk = _row(tab, s)  # [A, C]
    a = policy_lib.epsilon_greedy(blk[:, 0], eps, _random.unit(w[0]))
    pw = _row(_row(env.world, s), a)  # [K, 4]: successor, reward, cdf, canon. slot
    if K == 1:
        k = 0
    else:
        uk = _random.unit(w[2]).astype(pw.dtype)
        k = jnp.sum(uk >= pw[:, 2]).astype(jnp.int32)
    s2 = pw[k, 0].astype(jnp.int32)
    r = pw[k, 1]
    flags = env.flags[s2]  # bit 0: terminal, bit 1: trials stop here
    boot = jnp.where(flags & 1, 0.0, _row(tab, s2)[:, 0].max())
    row = blk[a]
    qsa = row[0]
    row = row.at[0].set(qsa + alpha * (r + mdp.gamma * boot - qsa))
    if lay.model:
        kc = pw[k, 3].astype(jnp.int32)
        row = row.at[lay.n0 + kc].add(1).at[lay.r0 + kc].add(r)
    ps_push = None
    if st.uses_ps:
        # Priority of the real pair through the updated model (Moore & Atkeson).
        v_s = blk[:, 0].at[a].set(row[0]).max()
        nxt = pw[:, 0].astype(jnp.int32)
        v_next = jnp.where(nxt == s, v_s, ag.sv[nxt, 1])
        back = planners.backup_from(
            planners.counts_of(row, lay),
            planners.rsums_of(row, lay),
            nxt,
            mdp.gamma,
            v_next,
        )
        p = jnp.abs(back - row[0])
        p = jnp.where(p > hp.ps_threshold, p, 0.0)
        row = row.at[lay.p].max(p)
        ps_push = (v_s, p)
    tab = lax.dynamic_update_slice(tab, row[None, None, :], (s, a, jnp.int32(0)))
    it = it + 1

    if st.sampling == "uniform":
        s_next, t, ended = s2, c[_T], jnp.array(True)
    else:
        t1 = c[_T] + 1
        ended = ((flags & 2) != 0) | (t1 >= st.max_trial_steps)
        restart = draw_state if st.start_mode == "random" else env.start
        s_next = jnp.where(ended, restart, s2)
        t = jnp.where(ended, 0, t1)
    episodes = c[_EP] + ended.astype(jnp.int32)
    backups, n_seen, seen, sv = c[_BK], c[_NS], ag.seen, ag.sv

    if st.uses_dyna and st.planning_steps > 0:
        tried_s = planners.tried_of(blk.at[a].set(row), lay)  # [A], after update
        new_pair = planners.counts_of(row, lay).sum() == 1
        new_state = new_pair & (tried_s.sum() == 1)
        seen = planners.note_state(seen, n_seen, s, new_state)
        n_seen = n_seen + new_state.astype(jnp.int32)
        wd = w[2 * (1 if K == 1 else 2) :].reshape(st.planning_steps, -1)
        tab = planners.dyna_replay(
            tab, lay, seen, n_seen, mdp.next_state, mdp.terminal, mdp.gamma, alpha, wd
        )
        backups = backups + st.planning_steps
    if st.uses_ps:
        v_s, p = ps_push
        sv = sv.at[s].set(jnp.stack([jnp.maximum(sv[s, 0], p), v_s]))
        tab, sv, n = planners.ps_sweep(
            tab,
            sv,
            lay,
            env.pred,
            mdp.next_state,
            mdp.gamma,
            hp.ps_threshold,
            st.planning_steps,
        )
        backups = backups + n
    pending = c[_PD]
    if st.uses_mfpt:
        count = episodes if st.sampling == "episodic" else it
        pending = (ended & (count % st.plan_every == 0)).astype(jnp.int32)
    ctr = jnp.stack(
        [
            s_next.astype(jnp.int32),
            t.astype(jnp.int32),
            it,
            episodes,
            backups,
            c[_PL],
            pending,
            n_seen,
        ]
    ).astype(jnp.int32)
    return _Agent(tab, ctr, seen, ag.order, sv)


def _plan(st: Static, hp: Hyper, env: _Env, kp, ag: _Agent) -> _Agent:
    """MFPT-VI on the learned model (paper Alg. 1, l. 8-15)."""
    S, _, K = env.mdp.next_state.shape
    method = st.mfpt_method
    if method == "auto":
        method = "dense" if S <= chain.DENSE_MAX_STATES else "iterative"
    c = ag.ctr

    def words_of(rnd):
        return _random.plan_words(kp, c[_PL], rnd, S)

    tab, order, n = planners.mfpt_plan(
        ag.tab,
        _layout(st, K),
        ag.order,
        c[_PL] % st.mfpt_every == 0,
        env.mdp,
        env.target,
        words_of,
        method=method,
        sweeps=st.sweeps_per_plan,
        sweep_order=st.plan_order,
        plan_tol=hp.plan_tol if st.plan_until else None,
    )
    ctr = c.at[_BK].add(n).at[_PL].add(1).at[_PD].set(0)
    return ag._replace(tab=tab, ctr=ctr, order=order)


def _run_until(st: Static, hp: Hyper, env: _Env, kp, ag: _Agent, end, L: int):
    """Advances the agent to iteration `end` (a traced bound)."""
    slots = _slots(st, env.mdp.num_successors)

    def block_cond(ag):
        return ag.ctr[_IT] < end

    def block_body(ag):
        first = ag.ctr[_IT]
        w = _random.words(kp, first, L, slots)
        stop = jnp.minimum(first + L, end)

        def inner_cond(ag):
            go = ag.ctr[_IT] < stop
            return go & (ag.ctr[_PD] == 0) if st.uses_mfpt else go

        def inner_body(ag):
            return _step(st, hp, env, ag, _row(w, ag.ctr[_IT] - first))

        if not st.uses_mfpt:
            return lax.while_loop(inner_cond, inner_body, ag)

        def mid_cond(ag):
            return ag.ctr[_IT] < stop

        def mid_body(ag):
            ag = lax.while_loop(inner_cond, inner_body, ag)
            return lax.cond(
                ag.ctr[_PD] != 0,
                functools.partial(_plan, st, hp, env, kp),
                lambda ag: ag,
                ag,
            )

        return lax.while_loop(mid_cond, mid_body, ag)

    return lax.while_loop(block_cond, block_body, ag)


# ----------------------------------------------------------------------------------
# The whole run


def _init_agent(st: Static, hp: Hyper, env: _Env, kp) -> _Agent:
    mdp = env.mdp
    S, A, K = mdp.next_state.shape
    lay = _layout(st, K)
    q = jnp.where(mdp.terminal[:, None], 0.0, jnp.full((S, A), hp.q_init, mdp.dtype))
    tab = jnp.zeros((S, A, lay.C), mdp.dtype).at[..., 0].set(q)
    w0 = _random.words(kp, jnp.array(_random.INIT_COUNTER, jnp.uint32), 1, (0,))[0]
    if st.sampling == "episodic" and st.start_mode == "start":
        s0 = env.start
    else:
        s0 = env.starts[_random.below(w0[1], env.n_starts)]
    ctr = jnp.zeros(_NCTR, jnp.int32).at[_S].set(s0)
    return _Agent(
        tab=tab,
        ctr=ctr,
        seen=jnp.zeros(S, jnp.int32) if st.uses_dyna else None,
        order=jnp.arange(S, dtype=jnp.int32) if st.uses_mfpt else None,
        sv=planners.init_sv(q, mdp.terminal) if st.uses_ps else None,
    )


@functools.partial(jax.jit, static_argnames=("st",))
def _make_env(mdp, target, start, v_star, pred, *, st) -> _Env:
    """Everything a run needs of the world, built once per run (compiled: an eager
    reachability loop here used to cost seconds of host time per call)."""
    eval_mask = _eval_mask(st, mdp, target, start)
    S, A, K = mdp.next_state.shape
    cdf = jnp.cumsum(mdp.prob, -1)
    last = (K - 1) - jnp.argmax((mdp.prob > 0)[..., ::-1], -1)  # last positive slot
    cdf = jnp.where(jnp.arange(K) >= last[..., None], jnp.inf, cdf)
    starts = jnp.argsort(mdp.terminal, stable=True).astype(jnp.int32)
    canon = canonical_slots(mdp.next_state)
    dt = mdp.dtype
    world = jnp.stack(
        [mdp.next_state.astype(dt), mdp.reward, cdf.astype(dt), canon.astype(dt)], -1
    )
    flags = mdp.terminal.astype(jnp.int32) + 2 * (mdp.terminal | target).astype(
        jnp.int32
    )
    return _Env(
        mdp=mdp,
        world=world,
        flags=flags,
        target=target,
        starts=starts,
        n_starts=jnp.sum(~mdp.terminal).astype(jnp.int32),
        start=jnp.asarray(start, jnp.int32),
        eval_mask=eval_mask,
        v_star=v_star,
        value_scale=value_scale(v_star, eval_mask),
        pred=pred,
    )


def value_scale(v_star, mask):
    """float []: max |V*(s)| over the finite entries of the states in `mask`, the
    scale the optimality tolerance is relative to (0 when there are none)."""
    ok = mask & jnp.isfinite(v_star)
    return jnp.max(jnp.where(ok, jnp.abs(v_star), 0.0))


def _evaluate(st: Static, env: _Env, q, last_policy, last_v):
    """Gap max_s V*(s) - V^pi(s) of the greedy policy of q on the true model; the
    solve is skipped when the policy has not changed."""
    mdp = env.mdp
    S = mdp.num_states
    method = st.eval_method
    if method == "auto":
        method = "dense" if S <= chain.EVAL_DENSE_MAX_STATES else "iterative"
    policy = policy_lib.greedy_policy(q)  # evaluated: deterministic argmax
    changed = jnp.any(policy != last_policy)

    def solve():
        if not st.discounted:  # gamma = 1: needs the almost-sure analysis
            return _policy_evaluation(mdp, policy, method=method)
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


def _train_impl(
    key, env: _Env, hp: Hyper, max_iterations, *, st: Static, eval_every, n_curve
):
    kp = _random.run_key(key)
    ag = _init_agent(st, hp, env, kp)
    S = ag.tab.shape[0]
    dtype = ag.tab.dtype
    max_iterations = jnp.asarray(max_iterations, jnp.int32)
    if eval_every is None:
        ag = _run_until(st, hp, env, kp, ag, max_iterations, BLOCK)
        return _result(st, ag, jnp.array(False), ag.ctr[_IT], n_curve, None, -1)

    L = min(eval_every, BLOCK)
    q0 = ag.tab[..., 0]
    gap0, pol0, v0 = _evaluate(
        st, env, q0, jnp.full(S, -1, jnp.int32), jnp.zeros(S, dtype)
    )
    neg = jnp.full(n_curve, -1, jnp.int32)
    curves = (
        neg.at[0].set(0),
        neg.at[0].set(0),
        neg.at[0].set(0),
        jnp.full(n_curve, jnp.inf, dtype).at[0].set(gap0),
        jnp.full(n_curve, jnp.inf, dtype),
    )
    carry = (
        ag,
        gap0 <= hp.tol * env.value_scale,
        jnp.ones((), jnp.int32),
        pol0,
        v0,
        q0,
        curves,
        jnp.full((), -1, jnp.int32),
    )

    def cond(c):
        ag, done = c[0], c[1]
        return ~done & (ag.ctr[_IT] < max_iterations)

    def body(c):
        ag, _, e, pol, v, q_prev, curves, paper = c
        end = jnp.minimum(ag.ctr[_IT] + eval_every, max_iterations)
        ag = _run_until(st, hp, env, kp, ag, end, L)
        q = ag.tab[..., 0]
        gap, pol, v = _evaluate(st, env, q, pol, v)
        dq = jnp.max(jnp.abs(q - q_prev))
        at = jnp.minimum(e, n_curve - 1)
        it = ag.ctr[_IT]
        ci, ct, cb, cg, cd = curves
        curves = (
            ci.at[at].set(it),
            ct.at[at].set(_trials(st, ag)),
            cb.at[at].set(ag.ctr[_BK]),
            cg.at[at].set(gap),
            cd.at[at].set(dq),
        )
        paper = jnp.where((paper < 0) & (dq < hp.dq_tol * env.value_scale), it, paper)
        return (ag, gap <= hp.tol * env.value_scale, e + 1, pol, v, q, curves, paper)

    ag, done, _, _, _, _, curves, paper = lax.while_loop(cond, body, carry)
    return _result(st, ag, done, ag.ctr[_IT], n_curve, curves, paper)


_train = jax.jit(_train_impl, static_argnames=("st", "eval_every", "n_curve"))


def _trials(st: Static, ag: _Agent):
    """Trials with at least one iteration (uniform sampling: every iteration)."""
    c = ag.ctr
    if st.sampling == "uniform":
        return c[_IT]
    return c[_EP] + (c[_T] > 0).astype(jnp.int32)


def _result(st, ag, done, it_opt, n_curve, curves, paper):
    if curves is None:
        neg = jnp.full(n_curve, -1, jnp.int32)
        infs = jnp.full(n_curve, jnp.inf, ag.tab.dtype)
        curves = (neg, neg, neg, infs, infs)
    C = ag.tab.shape[-1]
    lay = _layout(st, (C - 1 - int(st.uses_ps)) // 2 if st.uses_model else 1)
    return TrainResult(
        q=ag.tab[..., 0],
        converged=done,
        iterations_to_optimal=it_opt,
        trials=_trials(st, ag),
        iterations=ag.ctr[_IT],
        backups=ag.ctr[_BK],
        plans=ag.ctr[_PL],
        curve_iterations=curves[0],
        curve_trials=curves[1],
        curve_backups=curves[2],
        curve_gap=curves[3],
        curve_dq=curves[4],
        paper_iterations=jnp.asarray(paper, jnp.int32),
        model=planners.model_of(ag.tab, lay) if st.uses_model else None,
    )


# ----------------------------------------------------------------------------------
# Public entry points


def optimal_values(mdp: TabularMDP) -> jax.Array:
    """V* [S] at any gamma: `mfpt_jax.solvers.optimal.optimal_values`."""
    from mfpt_jax.solvers.optimal import optimal_values as exact

    return exact(mdp)


def _eval_mask(st: Static, mdp: TabularMDP, target, start):
    if st.sampling == "episodic" and st.start_mode == "start":
        return jnp.arange(mdp.num_states) == start
    S, A, K = mdp.next_state.shape
    nxt = mdp.next_state.reshape(S, A * K)
    prob = mdp.prob.reshape(S, A * K)
    return chain.reaches(nxt, prob, target)


def _prepare(mdp, cfg, start, target, max_iterations, eval_every, v_star):
    _checks.mdp(mdp)
    st, hp = split_config(cfg)
    if _checks.is_concrete(mdp.gamma):
        st = st._replace(discounted=bool(float(mdp.gamma) < 1.0))
    S, A, K = mdp.next_state.shape
    if isinstance(max_iterations, bool) or not isinstance(
        max_iterations, int | np.integer
    ):
        raise TypeError(f"max_iterations must be an int, got {max_iterations!r}")
    if max_iterations < 0:
        raise ValueError(f"max_iterations must be an int >= 0, got {max_iterations}")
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
    _warn_unreachable(mdp, target, int(start), start_given, st)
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
        pred = planners.predecessors(mdp.next_state, mdp.terminal)
    env = _make_env(mdp, target, jnp.asarray(start, jnp.int32), v_star, pred, st=st)
    hp = Hyper(*(jnp.asarray(x, mdp.dtype) for x in hp))
    if eval_every is None:
        n_curve = 1
    else:
        n_points = -(-max_iterations // eval_every) + 1
        n_curve = 1 << max(0, math.ceil(math.log2(max(n_points, 1))))
    return st, hp, env, eval_every, n_curve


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
) -> TrainResult:
    """Runs one agent until its greedy policy is optimal or `max_iterations`.

    Every `eval_every` iterations (no samples consumed) the greedy policy of Q is
    evaluated on the true model; the run stops at the first point where
    max_s (V*(s) - V^pi(s)) <= cfg.tol over the states that can reach the target
    (uniform sampling, or random trial starts) or at `start` (start_mode="start").
    With `eval_every=None` it runs exactly `max_iterations` iterations, with no
    evaluation (for timing). Changing `max_iterations` does not recompile, except
    that the curve length grows in powers of two.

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

    Returns:
      A `TrainResult`.
    """
    st, hp, env, eval_every, n_curve = _prepare(
        mdp, cfg, start, target, max_iterations, eval_every, v_star
    )
    return _train(
        key, env, hp, max_iterations, st=st, eval_every=eval_every, n_curve=n_curve
    )


@functools.partial(
    jax.jit, static_argnames=("st", "eval_every", "n_curve", "vmap_size", "mesh")
)
def _train_batch(
    keys, env, hp, max_iterations, *, st, eval_every, n_curve, vmap_size, mesh=None
):
    def local(keys, env, hp, max_iterations):
        run = functools.partial(
            _train_impl,
            env=env,
            hp=hp,
            max_iterations=max_iterations,
            st=st,
            eval_every=eval_every,
            n_curve=n_curve,
        )
        return lax.map(run, keys, batch_size=vmap_size if vmap_size > 1 else None)

    if mesh is None:
        return local(keys, env, hp, max_iterations)
    # Each device runs its contiguous share of the seeds one after another; the
    # world and hyperparameters are replicated. No collectives: seeds are
    # independent, so the program per device is the one-device program.
    seeds = P(mesh.axis_names[0])
    return jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(seeds, P(), P(), P()),
        out_specs=seeds,
        check_vma=False,
    )(keys, env, hp, max_iterations)


def _seed_mesh(devices, batch: int):
    """A 1-D mesh over the devices that share `batch` seeds, or None for one."""
    if devices is None:
        devices = jax.devices()
    elif isinstance(devices, jax.Device):
        devices = [devices]
    else:
        try:
            devices = list(devices)
        except TypeError:
            raise TypeError(
                f"devices must be None or a sequence of jax.Device, got {devices!r}"
            ) from None
        if not devices or not all(isinstance(d, jax.Device) for d in devices):
            raise TypeError(
                "devices must be None or a non-empty sequence of jax.Device, "
                f"got {devices!r}"
            )
    devices = devices[: max(batch, 1)]
    if len(devices) <= 1:
        return None
    return Mesh(np.asarray(devices), ("seeds",))


def _batch_size(keys) -> int:
    k = keys if isinstance(keys, jax.Array) else jnp.asarray(keys)
    typed = jnp.issubdtype(k.dtype, jax.dtypes.prng_key)
    if k.ndim != (1 if typed else 2) or k.shape[0] < 1:
        raise ValueError(
            "keys must be a non-empty batch of jax.random keys ([B] typed or "
            f"[B, 2] legacy), got shape {k.shape} dtype {k.dtype}"
        )
    return k.shape[0]


def _run_batch(
    keys, env, hp, max_iterations, *, st, eval_every, n_curve, vmap_size, mesh
):
    """`_train_batch` over `mesh` (from `_seed_mesh`): the batch is padded (with
    copies of the first key) to a multiple of the device count and the padding
    dropped again."""
    keys = jnp.asarray(keys)
    B = keys.shape[0]
    pad = 0 if mesh is None else (-B) % mesh.size
    if pad:
        keys = jnp.concatenate([keys, jnp.repeat(keys[:1], pad, axis=0)])
    out = _train_batch(
        keys,
        env,
        hp,
        max_iterations,
        st=st,
        eval_every=eval_every,
        n_curve=n_curve,
        vmap_size=vmap_size,
        mesh=mesh,
    )
    return jax.tree_util.tree_map(lambda x: x[:B], out) if pad else out


def train_batch(
    keys,
    mdp: TabularMDP,
    cfg: AgentConfig,
    *,
    start=None,
    target=None,
    max_iterations: int = 1_000_000,
    eval_every: int | None = 1000,
    v_star=None,
    vmap_size: int = 1,
    devices=None,
) -> TrainResult:
    """Runs one agent per key; row i equals `train(keys[i], ...)`.

    The seeds run inside one compiled program, split over `devices` (default:
    every device of `jax.devices()`) with `jax.shard_map`: each device runs its
    contiguous share of the seeds, so more devices mean more seeds per second
    with no code change. On a CPU, JAX shows one device unless told otherwise;
    to use N cores, run `jax.config.update("jax_num_cpu_devices", N)` (or set
    `XLA_FLAGS=--xla_force_host_platform_device_count=N`) before the first JAX
    computation. Results are bitwise the same on any number of devices.

    On each device, `vmap_size` seeds advance together as one vectorised loop
    (`lax.map(..., batch_size=vmap_size)`); the default, 1, runs them one after
    the other, which is the fastest layout on XLA CPU (benchmarks/learners.py
    measures both), and keeps every seed's planning branches real branches
    (under vmap a seed-dependent `lax.cond` runs both sides for every seed).

    Args:
      keys: [B] jax.random keys (or [B, 2] legacy keys).
      vmap_size: seeds advanced together, >= 1.
      devices: sequence of `jax.Device` to split the seeds over (at most B are
        used), or None for all of `jax.devices()`.
      Others: as for `train`.

    Returns:
      A `TrainResult` whose fields have a leading [B] axis (sharded over the
      devices when there are several).
    """
    vmap_size = _checks.positive_int(vmap_size, "vmap_size")
    mesh = _seed_mesh(devices, _batch_size(keys))  # checked before any tracing
    st, hp, env, eval_every, n_curve = _prepare(
        mdp, cfg, start, target, max_iterations, eval_every, v_star
    )
    return _run_batch(
        keys,
        env,
        hp,
        max_iterations,
        st=st,
        eval_every=eval_every,
        n_curve=n_curve,
        vmap_size=vmap_size,
        mesh=mesh,
    )


def time_train(
    key,
    mdp: TabularMDP,
    cfg: AgentConfig,
    *,
    iterations: int,
    start=None,
    target=None,
    repeats: int = 3,
    vmap_size: int = 1,
    devices=None,
) -> float:
    """Median wall-clock seconds of `train(..., eval_every=None,
    max_iterations=iterations)`: the compiled loop only.

    The run is prepared once (validation, world arrays), compiled by a one-
    iteration warm-up (`max_iterations` is a traced bound, so the timed calls
    reuse that program), then timed `repeats` times. `key` may be a batch of
    keys: then `train_batch` is timed (with `vmap_size` and `devices`).
    """
    repeats = _checks.positive_int(repeats, "repeats")
    iterations = _checks.positive_int(iterations, "iterations")
    vmap_size = _checks.positive_int(vmap_size, "vmap_size")
    key_arr = jnp.asarray(key) if not isinstance(key, jax.Array) else key
    typed = jnp.issubdtype(key_arr.dtype, jax.dtypes.prng_key)
    batched = key_arr.ndim == (1 if typed else 2)
    v0 = jnp.zeros(mdp.num_states, mdp.dtype)  # unused without evaluation
    st, hp, env, _, n_curve = _prepare(mdp, cfg, start, target, 1, None, v0)
    if batched:
        mesh = _seed_mesh(devices, _batch_size(key_arr))

        def run(n):
            return _run_batch(
                key_arr,
                env,
                hp,
                n,
                st=st,
                eval_every=None,
                n_curve=n_curve,
                vmap_size=vmap_size,
                mesh=mesh,
            )
    else:

        def run(n):
            return _train(key_arr, env, hp, n, st=st, eval_every=None, n_curve=n_curve)

    jax.block_until_ready(run(1))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(iterations))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


__all__ = [
    "TrainResult",
    "UnreachableTargetWarning",
    "optimal_values",
    "time_train",
    "train",
    "train_batch",
]
