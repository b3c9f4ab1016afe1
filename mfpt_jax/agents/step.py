"""The training loop's hot step: act, sample the true model, observe.

An *iteration* is one real transition sampled from the true model; a *trial* is
one episode (docs/design.md, "Agents"). One iteration is three parts:

  * act: the state (the current one, or a uniformly random one), then the
    epsilon-greedy action from one uniform number (`policy.epsilon_greedy`; its
    Q-free half, `policy.behaviour_draws`, is computed per block: `draws`);
  * the world: the successor drawn from the true model's cumulative
    probabilities, and its canonical count slot (only the training loop knows
    the true model);
  * observe: `core.observe_core` (the update every learner shares with the
    functional `Agent`), then the trial and plan bookkeeping.

`run_until` advances an agent by blocks of iterations whose random words are
drawn in bulk (`_random`), each block a `while_loop` over iterations that stops
early when a plan is due, so planning runs between iterations without a
`lax.cond` in the hot loop (a cond carrying the Q table there costs a copy of it
per step: measured 10x slower). The hot loop body stays within XLA:CPU's
sequential-execution limit of 8 thunks (see `table`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from mfpt_jax import chain
from mfpt_jax.agents import _random, core, dyna
from mfpt_jax.agents.config import Static
from mfpt_jax.agents.core import AgentState, Spec
from mfpt_jax.agents.model import canonical_slots
from mfpt_jax.agents.policy import behaviour_draws, epsilon_greedy_drawn
from mfpt_jax.agents.table import Counters, row
from mfpt_jax.mdp import TabularMDP

BLOCK = 4096  # iterations whose random words are drawn together (at most)
# Iterations per trip of the hot loop for Q-learning and Dyna-Q (the same steps:
# less loop overhead per iteration). Measured with benchmarks/speed_ab.py
# --marginal: Dyna-Q 1.5-1.7x faster with 2, Q-learning the same or faster
# within the noise; prioritized sweeping no faster (and slower to compile), so
# it keeps 1; 3 was several times slower (not profiled).
TRIP = 2


class World(NamedTuple):
    """What one training run needs of the true model, precomputed once."""

    mdp: TabularMDP  # the true model (sampled; evaluated on at evaluation points)
    world: jax.Array  # float [S, A, K, 4] successor, reward, cumulative prob (inf
    #                   from the last positive slot), canonical slot (floats, exact)
    flags: jax.Array  # int32 [S] bit 0: terminal, bit 1: trials end here
    starts: jax.Array  # int32 [S] non-terminal states first
    n_starts: jax.Array  # int32 [] number of non-terminal states
    start: jax.Array  # int32 [] fixed start state
    eval_mask: jax.Array  # bool [S] states where optimality is checked
    v_star: jax.Array  # float [S] optimal values
    value_scale: jax.Array  # float [] max |V*| over the evaluated states


@functools.partial(jax.jit, static_argnames=("st",))
def make_world(mdp, target, start, v_star, *, st) -> World:
    """Everything a run needs of the world, built once per run (compiled: an eager
    reachability loop here used to cost seconds of host time per call)."""
    mask = eval_mask(st, mdp, target, start)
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
    return World(
        mdp=mdp,
        world=world,
        flags=flags,
        starts=starts,
        n_starts=jnp.sum(~mdp.terminal).astype(jnp.int32),
        start=jnp.asarray(start, jnp.int32),
        eval_mask=mask,
        v_star=v_star,
        value_scale=value_scale(v_star, mask),
    )


def value_scale(v_star, mask):
    """float []: max |V*(s)| over the finite entries of the states in `mask`, the
    scale the optimality tolerance is relative to (0 when there are none)."""
    ok = mask & jnp.isfinite(v_star)
    return jnp.max(jnp.where(ok, jnp.abs(v_star), 0.0))


def eval_mask(st: Static, mdp: TabularMDP, target, start):
    """bool [S]: the states where optimality is checked (docs/design.md,
    "Convergence"): the start (start_mode="start"), else those that can reach
    the target."""
    if st.sampling == "episodic" and st.start_mode == "start":
        return jnp.arange(mdp.num_states) == start
    S, A, K = mdp.next_state.shape
    nxt = mdp.next_state.reshape(S, A * K)
    prob = mdp.prob.reshape(S, A * K)
    return chain.reaches(nxt, prob, target)


def slots(spec: Spec) -> tuple[int, ...]:
    """Counter slots of one iteration's words: real step, then planning."""
    st, K = spec.static, spec.layout.K
    real = (0,) if K == 1 else (0, 1)
    replay: tuple[int, ...] = ()
    if st.uses_dyna:
        per = dyna.words_per_step(K) // 2
        replay = tuple(range(2, 2 + per * st.planning_steps))
    return real + replay


def sample_world(env: World, s, a, w, K: int):
    """The true model's outcome of (s, a) from the iteration's words.

    Returns:
      (s2 int32 [], r float [], canonical slot int32 [], successors of (s, a)
      int32 [K]).
    """
    pw = row(row(env.world, s), a)  # [K, 4]: successor, reward, cdf, canon. slot
    k: int | jax.Array
    if K == 1:
        k = 0
    else:
        uk = _random.unit(w[2]).astype(pw.dtype)
        k = jnp.sum(uk >= pw[:, 2]).astype(jnp.int32)
    s2 = pw[k, 0].astype(jnp.int32)
    return s2, pw[k, 1], pw[k, 3].astype(jnp.int32), pw[:, 0].astype(jnp.int32)


def draws(spec: Spec, state: AgentState, w, first):
    """`policy.behaviour_draws` of a block's iterations first, first + 1, ...
    from their words w [L, ...] (vectorised: the hot loop then does no division
    to act, only the tie mask of Q and a multiply by the tie count)."""
    st = spec.static
    it = first + jnp.arange(w.shape[0], dtype=jnp.int32)
    eps = jax.vmap(
        lambda i: core.schedule(st.epsilon_fn, state.hyper.epsilon, i, jnp.float32)
    )(it)
    return behaviour_draws(_random.unit(w[:, 0]), eps, spec.num_actions)


def step(spec: Spec, env: World, state: AgentState, w, drawn) -> AgentState:
    """One iteration of the training loop.

    Args:
      w: uint32 [2 * len(slots(spec))] the iteration's random words.
      drawn: its row of `draws`: (explore int32 [], v float32 []).
    """
    st, K = spec.static, spec.layout.K
    tab = state.table
    c = Counters.of(state.counters)
    it = c.iterations
    alpha = core.schedule(st.alpha_fn, state.hyper.alpha, it, tab.dtype)
    # Act.
    draw_state = env.starts[_random.below(w[1], env.n_starts)]
    s = draw_state if st.sampling == "uniform" else c.state
    blk = row(tab, s)  # [A, C]
    a = epsilon_greedy_drawn(blk[:, 0], *drawn)
    # The world.
    s2, r, kc, nxt = sample_world(env, s, a, w, K)
    flags = env.flags[s2]  # bit 0: terminal, bit 1: trials stop here
    # Observe.
    words = None
    if st.uses_dyna and st.planning_steps > 0:
        words = w[2 * (1 if K == 1 else 2) :].reshape(st.planning_steps, -1)
    tab, dy, n_seen, sw, backups = core.observe_core(
        spec, state, blk, s, a, r, s2, kc, flags & 1, alpha, nxt, words
    )
    it = it + 1
    if st.sampling == "uniform":
        s_next, t, ended = s2, c.trial_step, jnp.array(True)
    else:
        t1 = c.trial_step + 1
        ended = ((flags & 2) != 0) | (t1 >= st.max_trial_steps)
        restart = draw_state if st.start_mode == "random" else env.start
        s_next = jnp.where(ended, restart, s2)
        t = jnp.where(ended, 0, t1)
    episodes = c.trials + ended.astype(jnp.int32)
    pending = c.pending
    if st.uses_mfpt:
        count = episodes if st.sampling == "episodic" else it
        pending = (ended & (count % st.plan_every == 0)).astype(jnp.int32)
    ctr = Counters(
        state=s_next.astype(jnp.int32),
        trial_step=t.astype(jnp.int32),
        iterations=it,
        trials=episodes,
        backups=backups,
        plans=c.plans,
        pending=pending,
        seen=n_seen,
    ).pack()
    return state._replace(table=tab, counters=ctr, dyna=dy, sweeping=sw)


def run_until(spec: Spec, env: World, state: AgentState, end, L: int) -> AgentState:
    """Advances the agent to iteration `end` (a traced bound), `L` iterations'
    words per block, planning (on the true model's support) whenever due."""
    sl = slots(spec)
    st = spec.static

    def iterations(state):
        return Counters.of(state.counters).iterations

    def pending(state):
        return Counters.of(state.counters).pending

    def block_cond(state):
        return iterations(state) < end

    def block_body(state):
        first = iterations(state)
        w = _random.words(state.key, first, L, sl)
        explore, v = draws(spec, state, w, first)
        stop = jnp.minimum(first + L, end)

        def inner_cond(state):
            go = iterations(state) < stop
            return go & (pending(state) == 0) if st.uses_mfpt else go

        def inner_body(state):
            i = iterations(state) - first
            return step(spec, env, state, row(w, i), (row(explore, i), row(v, i)))

        if not st.uses_mfpt:
            # `trip` iterations per loop trip while at least `trip` remain, then
            # the rest one by one.
            trip = 1 if st.uses_ps else TRIP

            def trip_body(state):
                for _ in range(trip):
                    state = inner_body(state)
                return state

            if trip > 1:
                whole = first + (stop - first) // trip * trip
                state = lax.while_loop(
                    lambda state: iterations(state) < whole, trip_body, state
                )
            return lax.while_loop(inner_cond, inner_body, state)

        def mid_cond(state):
            return iterations(state) < stop

        def mid_body(state):
            state = lax.while_loop(inner_cond, inner_body, state)
            return lax.cond(
                pending(state) != 0,
                lambda state: core.plan(spec, state, env.mdp),
                lambda state: state,
                state,
            )

        return lax.while_loop(mid_cond, mid_body, state)

    return lax.while_loop(block_cond, block_body, state)


__all__ = [
    "BLOCK",
    "World",
    "draws",
    "eval_mask",
    "make_world",
    "run_until",
    "sample_world",
    "slots",
    "step",
    "value_scale",
]
