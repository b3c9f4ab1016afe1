"""One agent's state and the part of a step every learner shares.

An algorithm is the real-experience Q update plus a tuple of planner components
(`config.COMPONENTS`): Dyna replay (`dyna`), the MFPT-VI plan (`mfpt_planner`),
prioritized sweeping (`sweeping`). `observe_core` applies one real transition
whose count slot is already known: the Q-learning update, the counts, the
per-step planners. Two callers find the slot: the training loop (`step`), which
samples the true model and knows the slot it drew, and the functional `Agent`
(`agent`), which looks the successor up among its slots or appends it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from mfpt_jax.agents import dyna, mfpt_planner, sweeping
from mfpt_jax.agents.config import Hyper, Static
from mfpt_jax.agents.table import Counters, Layout, init_table, row
from mfpt_jax.mdp import TabularMDP


class Spec(NamedTuple):
    """The static structure of one agent (hashable: a static jit argument)."""

    static: Static  # the config's static part
    num_states: int  # S
    num_actions: int  # A
    layout: Layout  # packed-table columns (K successor slots)
    learned: bool  # successor slots filled from observations (no support)
    terminal_target: bool  # the MFPT target is the set of states known terminal
    plan_depth: int = 1  # predecessor-table depth of the "levels" plan order


class AgentState(NamedTuple):
    """Everything one agent carries (a pytree; every leaf can be vmapped)."""

    table: jax.Array  # float [S, A, C] Q and count statistics (table.Layout)
    counters: jax.Array  # int32 [8] table.Counters (iterations, trials, ...)
    successors: jax.Array  # int32 [S, A, K] successor of each slot (-1: empty)
    terminal: jax.Array  # bool [S] states known terminal (value 0)
    overflow: jax.Array  # bool [] a successor found no slot (K too small, or
    #                      outside the support)
    target: jax.Array  # bool [S] MFPT target (unused with Spec.terminal_target)
    gamma: jax.Array  # float [] discount
    hyper: Hyper  # float [] leaves: alpha, epsilon, ... (config.Hyper)
    key: jax.Array  # uint32 [2] threefry key of the plans' random words
    dyna: dyna.DynaState | None  # Dyna replay's state (dyna_q, mfpt_dyna)
    mfpt: mfpt_planner.MfptState | None  # sweep order (mfpt_q, mfpt_dyna)
    sweeping: sweeping.SweepState | None  # queue (prioritized_sweeping)

    @property
    def stats(self) -> Counters:
        """The counters by name (`table.Counters`)."""
        return Counters.of(self.counters)


def init_state(
    spec: Spec, key, *, q_init, successors, terminal, target, gamma, hyper, pred, dtype
) -> AgentState:
    """A fresh agent: Q = q_init (0 on terminal states), no statistics.

    Args:
      key: uint32 [2] threefry key (`_random.run_key`).
      successors: int32 [S, A, K] support, or -1 everywhere (learned slots).
      terminal: bool [S]; target: bool [S]; gamma: float []; hyper: `Hyper`.
      pred: `sweeping.Predecessors` (prioritized sweeping) or None.
      dtype: float dtype of the table.
    """
    st, lay = spec.static, spec.layout
    S, A = spec.num_states, spec.num_actions
    q = jnp.where(terminal[:, None], 0.0, jnp.full((S, A), q_init, dtype))
    return AgentState(
        table=init_table(q, lay),
        counters=Counters.zeros(),
        successors=successors,
        terminal=terminal,
        overflow=jnp.zeros((), bool),
        target=target,
        gamma=gamma,
        hyper=hyper,
        key=key,
        dyna=dyna.init(S) if st.uses_dyna else None,
        mfpt=mfpt_planner.init(S) if st.uses_mfpt else None,
        sweeping=sweeping.init(q, terminal, pred) if st.uses_ps else None,
    )


def schedule(fn, value, count, dtype):
    """A hyperparameter at iteration `count`: fn(count), or the constant."""
    return jnp.asarray(fn(count) if fn is not None else value, dtype)


def observe_core(
    spec: Spec,
    state: AgentState,
    blk,
    s,
    a,
    r,
    s2,
    slot,
    done,
    alpha,
    nxt_sa,
    words,
    counted=None,
):
    """One real transition whose count slot is known; the bookkeeping of trials
    and plans is the caller's.

    Equals::

        Q[s, a] += alpha * (r + gamma * (0 if done else max_a' Q[s2, a'])
                            - Q[s, a])
        counts[s, a, slot] += 1; reward_sum[s, a, slot] += r   # model-based
        prioritized sweeping: push (s, a), then planning_steps pops
        Dyna: note s, then planning_steps replays

    Written to keep XLA's thunk count low: the caller gathers the rows of s
    once (`blk`), and the pair's row is written back with one update.

    Args:
      blk: float [A, C] rows of s (gathered by the caller).
      s, a, s2, slot: int32 []; r: float []; done: bool or int [] (nonzero: no
        bootstrap from s2); alpha: float [].
      nxt_sa: int32 [K] successors of (s, a) (prioritized sweeping only).
      words: uint32 [planning_steps, dyna.words_per_step(K)] (Dyna only).
      counted: None (always count) or bool []: count the transition only if set.

    Returns:
      (table, dyna state, n_seen, sweeping state, planning backups done).
    """
    st, lay = spec.static, spec.layout
    tab = state.table
    c = Counters.of(state.counters)
    gamma = state.gamma
    boot = jnp.where(done, 0.0, row(tab, s2)[:, 0].max())
    new = blk[a]
    qsa = new[0]
    new = new.at[0].set(qsa + alpha * (r + gamma * boot - qsa))
    if lay.model:
        if counted is None:
            new = new.at[lay.n0 + slot].add(1).at[lay.r0 + slot].add(r)
        else:
            one = counted.astype(new.dtype)
            new = new.at[lay.n0 + slot].add(one).at[lay.r0 + slot].add(one * r)
    push = None
    if st.uses_ps:
        assert state.sweeping is not None  # uses_ps: init_state made one
        sv = state.sweeping.sv
        theta = state.hyper.ps_threshold
        new, push = sweeping.priority(blk, new, a, s, nxt_sa, sv, lay, gamma, theta)
    tab = lax.dynamic_update_slice(tab, new[None, None, :], (s, a, jnp.int32(0)))
    backups, n_seen = c.backups, c.seen
    dy, sw = state.dyna, state.sweeping
    if st.uses_dyna and st.planning_steps > 0:
        assert dy is not None  # uses_dyna: init_state made one
        tab, dy, n_seen = dyna.on_step(
            tab,
            lay,
            dy,
            n_seen,
            blk,
            new,
            s,
            a,
            state.successors,
            state.terminal,
            gamma,
            alpha,
            words,
        )
        backups = backups + st.planning_steps
    if st.uses_ps:
        assert sw is not None
        tab, sw, n = sweeping.on_step(
            tab,
            sw,
            s,
            push,
            lay,
            state.successors,
            gamma,
            state.hyper.ps_threshold,
            st.planning_steps,
        )
        backups = backups + n
    return tab, dy, n_seen, sw, backups


def support_of(state: AgentState) -> TabularMDP:
    """The agent's slots as a support `TabularMDP` for its planners (empty slots
    point at their own state; prob and reward are never read: zeros)."""
    succ = state.successors
    S = succ.shape[0]
    own = jnp.arange(S, dtype=succ.dtype)[:, None, None]
    zeros = jnp.zeros(succ.shape, state.gamma.dtype)
    return TabularMDP(
        next_state=jnp.where(succ < 0, own, succ),
        prob=zeros,
        reward=zeros,
        terminal=state.terminal,
        gamma=state.gamma,
    )


def plan(spec: Spec, state: AgentState, support: TabularMDP) -> AgentState:
    """One MFPT-VI plan (`mfpt_planner.plan`) and its counters: backups added,
    plans + 1, nothing pending."""
    c = Counters.of(state.counters)
    target = state.terminal if spec.terminal_target else state.target
    assert state.mfpt is not None  # only MFPT learners plan
    tab, mf, n = mfpt_planner.plan(
        state.table,
        spec.layout,
        state.mfpt,
        c.plans,
        support,
        target,
        state.key,
        st=spec.static,
        plan_tol=state.hyper.plan_tol,
        depth=spec.plan_depth,
    )
    ctr = state.counters
    ctr = ctr.at[Counters.position("backups")].add(n)
    ctr = ctr.at[Counters.position("plans")].add(1)
    ctr = ctr.at[Counters.position("pending")].set(0)
    return state._replace(table=tab, counters=ctr, mfpt=mf)


__all__ = ["AgentState", "Spec", "init_state", "observe_core", "plan", "support_of"]
