"""The functional agent: learn from any environment, inside any JAX loop.

    agent = Agent(cfg, num_states=S, num_actions=A, target=goal, gamma=0.99,
                  max_successors=K)          # static structure; no true model
    state = agent.init(key)                  # AgentState pytree
    a = agent.act(key, state, s)             # epsilon-greedy, random ties
    state = agent.observe(key, state, s, a, r, s2, terminal)
    state = agent.end_trial(state)           # at the end of an episode
    pi = agent.greedy(state)                 # int32 [S] evaluated policy
    model = agent.model(state)               # the learned model (TabularMDP)

Keys are explicit and consumed; the state is a pytree of arrays (hyperparameters
included, so states of different alphas can be vmapped); every function is a
pure function of its arguments, jit-able and vmappable. `Agent` is a frozen,
identity-hashed container of static structure: its methods read no arrays from
it (they call the module-level functions with `agent.spec`), so jitting them
bakes nothing in but shapes and the config.

`observe` is the training loop's own update (`core.observe_core`): given the
true model's successor lists as `support` and the training loop's random words
(`act_with_uniform`, `observe_with_words`), an agent reproduces `train` bitwise.
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from mfpt_jax import _checks
from mfpt_jax.agents import _random, core, dyna, level_plan, sweeping
from mfpt_jax.agents.config import AgentConfig, Hyper, default_q_init, split_config
from mfpt_jax.agents.core import AgentState, Spec
from mfpt_jax.agents.model import find_slot, learned_mdp
from mfpt_jax.agents.policy import epsilon_greedy, greedy_policy
from mfpt_jax.agents.table import Counters, Layout, model_of, row
from mfpt_jax.mdp import TabularMDP

# ----------------------------------------------------------------------------------
# Module-level functions of (static spec, arrays)


class AgentParams(NamedTuple):
    """The arrays an agent starts from (a pytree: pass it to jitted code)."""

    successors: jax.Array  # int32 [S, A, K] the support's slots, or -1 (learned)
    terminal: jax.Array  # bool [S] states known terminal at the start
    target: jax.Array  # bool [S] MFPT target
    gamma: jax.Array  # float [] discount
    hyper: Hyper  # float [] hyperparameters
    pred: sweeping.Predecessors | None  # prioritized sweeping's reverse index


def init(spec: Spec, key, params: AgentParams) -> AgentState:
    """A fresh agent state (the key is consumed: it keys the plans)."""
    return core.init_state(
        spec,
        _random.run_key(key),
        q_init=params.hyper.q_init,
        successors=params.successors,
        terminal=params.terminal,
        target=params.target,
        gamma=params.gamma,
        hyper=params.hyper,
        pred=params.pred,
        dtype=params.gamma.dtype,
    )


def act_with_uniform(spec: Spec, state: AgentState, s, u):
    """The behaviour policy's action in s from one uniform number u in [0, 1).

    Equals::

        eps = epsilon(iterations)
        a = uniform action if u < eps else a uniformly random argmax of Q[s]
    """
    st = spec.static
    c = Counters.of(state.counters)
    eps = core.schedule(st.epsilon_fn, state.hyper.epsilon, c.iterations, jnp.float32)
    q_s = row(state.table, jnp.asarray(s, jnp.int32))[:, 0]
    return epsilon_greedy(q_s, eps, u)


def act(spec: Spec, key, state: AgentState, s):
    """int32 []: epsilon-greedy action in state s (the key is consumed)."""
    u = _random.unit(jax.random.bits(key, (), jnp.uint32))
    return act_with_uniform(spec, state, s, u)


def words_per_observe(spec: Spec) -> tuple[int, int]:
    """Shape of the random words one `observe_with_words` consumes."""
    st = spec.static
    steps = st.planning_steps if st.uses_dyna else 0
    return steps, dyna.words_per_step(spec.layout.K)


def observe_with_words(
    spec: Spec, state: AgentState, s, a, r, s2, terminal, words, *, plan: bool = True
) -> AgentState:
    """`observe` with its random words given (uint32 `words_per_observe(spec)`).

    Finds the count slot of s2 (the support's, or a learned one, appended when
    new), then `core.observe_core`; counts the iteration; with uniform
    sampling sets a plan due every `plan_every` iterations and, if `plan`, runs
    it (`plan_if_due`).
    """
    st, lay = spec.static, spec.layout
    s = jnp.asarray(s, jnp.int32)
    a = jnp.asarray(a, jnp.int32)
    s2 = jnp.asarray(s2, jnp.int32)
    terminal = jnp.asarray(terminal, bool)
    tab = state.table
    r = jnp.asarray(r, tab.dtype)
    c = Counters.of(state.counters)
    alpha = core.schedule(st.alpha_fn, state.hyper.alpha, c.iterations, tab.dtype)
    blk = row(tab, s)
    succ, term, ok = state.successors, state.terminal, None
    slot = jnp.int32(0)
    if lay.model:
        slot, ok, filled = find_slot(succ[s, a], s2, learned=spec.learned)
        if spec.learned:
            succ = succ.at[s, a].set(filled)
    if spec.learned:
        term = term.at[s2].set(term[s2] | terminal)
    state = state._replace(successors=succ, terminal=term)
    tab, dy, n_seen, sw, backups = core.observe_core(
        spec, state, blk, s, a, r, s2, slot, terminal, alpha, succ[s, a], words, ok
    )
    it = c.iterations + 1
    pending = c.pending
    if st.uses_mfpt and st.sampling == "uniform":
        pending = pending | (it % st.plan_every == 0).astype(jnp.int32)
    ctr = c._replace(
        state=s2,
        trial_step=c.trial_step + 1,
        iterations=it,
        backups=backups,
        pending=pending,
        seen=n_seen,
    ).pack()
    overflow = state.overflow if ok is None else state.overflow | ~ok
    state = state._replace(
        table=tab, counters=ctr, dyna=dy, sweeping=sw, overflow=overflow
    )
    return plan_if_due(spec, state) if plan else state


def observe(
    spec: Spec, key, state: AgentState, s, a, r, s2, terminal, *, plan: bool = True
) -> AgentState:
    """One real transition (s, a, r, s2); `terminal`: the episode terminated on
    entering s2 (no bootstrap; not for time-limit truncation). The key is
    consumed (Dyna's replays)."""
    n, m = words_per_observe(spec)
    words = jax.random.bits(key, (n, m), jnp.uint32)
    return observe_with_words(spec, state, s, a, r, s2, terminal, words, plan=plan)


def end_trial(spec: Spec, state: AgentState, *, plan: bool = True) -> AgentState:
    """Counts a finished trial; with episodic sampling a plan is due every
    `plan_every` trials (run now if `plan`)."""
    st = spec.static
    c = Counters.of(state.counters)
    trials = c.trials + 1
    pending = c.pending
    if st.uses_mfpt and st.sampling == "episodic":
        pending = pending | (trials % st.plan_every == 0).astype(jnp.int32)
    ctr = c._replace(trials=trials, trial_step=jnp.int32(0), pending=pending).pack()
    state = state._replace(counters=ctr)
    return plan_if_due(spec, state) if plan else state


def plan_if_due(spec: Spec, state: AgentState) -> AgentState:
    """Runs the MFPT-VI plan if one is due (a `lax.cond`: under vmap both sides
    run for every agent, so batched loops should plan in phases, as
    `online.train_env` does)."""
    if not spec.static.uses_mfpt:
        return state
    return lax.cond(
        state.stats.pending != 0,
        lambda x: core.plan(spec, x, core.support_of(x)),
        lambda x: x,
        state,
    )


def greedy(state: AgentState):
    """int32 [S]: the deterministic (lowest-index) greedy policy of Q."""
    return greedy_policy(state.table[..., 0])


def learned_model(spec: Spec, state: AgentState) -> TabularMDP:
    """The learned model (`model.learned_mdp`): untried pairs stay in place.

    Raises:
      ValueError: on a concrete state whose successors overflowed their slots,
        or for q_learning (no model).
    """
    if not spec.layout.model:
        raise ValueError(f"{spec.static.algorithm} keeps no model")
    if _checks.is_concrete(state.overflow) and bool(np.any(state.overflow)):
        if spec.learned:
            raise ValueError(
                "a state-action pair met more than max_successors="
                f"{spec.layout.K} distinct successors, so the learned model "
                "dropped transitions; build the Agent with a larger "
                f"max_successors (num_states={spec.num_states} always suffices)"
            )
        raise ValueError(
            "a transition led outside the support's successor lists (max_successors="
            f"{spec.layout.K}), so the model dropped it; check the support"
        )
    return learned_mdp(model_of(state.table, spec.layout), core.support_of(state))


def _jitted(fn, *static):
    return jax.jit(fn, static_argnums=(0,), static_argnames=static)


_init = _jitted(init)
_act = _jitted(act)
_observe = _jitted(observe, "plan")
_end_trial = _jitted(end_trial, "plan")
_plan_if_due = _jitted(plan_if_due)
_greedy = jax.jit(greedy)

# ----------------------------------------------------------------------------------
# The container


def _int_arg(x, name, lo, hi=None):
    if isinstance(x, bool) or not isinstance(x, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {x!r}")
    if x < lo or (hi is not None and x > hi):
        rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ValueError(f"{name} must be an int {rng}, got {x}")
    return int(x)


@dataclasses.dataclass(frozen=True, eq=False)
class Agent:
    """One learner's static structure; its methods are pure functions.

    Args:
      cfg: the learner (`AgentConfig`). `sampling` says what `plan_every` counts:
        trials (`end_trial` calls, "episodic") or `observe` calls ("uniform");
        `max_trial_steps`, `start_mode` and the tolerances belong to `train`.
      num_states, num_actions: S and A (default: the support's).
      target: MFPT target: a state index or bool mask [S]; None: the states
        learned (or known) to be terminal.
      gamma: discount in (0, 1] (default: the support's).
      max_successors: K count slots per pair, filled in the order successors
        are observed; K = num_states (the default without support) always
        suffices. More than K distinct successors of one pair set
        `state.overflow` (those transitions update Q but not the model).
      support: a `TabularMDP` whose successor lists (`next_state`, `terminal`)
        give the slots (prioritized sweeping needs one: its reverse index is
        built from it). Its probabilities and rewards are never learned from;
        only prioritized sweeping with `q_init=None` reads its largest reward,
        as its optimistic initial Q (`config.default_q_init`; a support built
        with zero rewards gives 0).
      dtype: float dtype of the state (default: the support's, else JAX's).
    """

    cfg: AgentConfig
    num_states: int | None = None
    num_actions: int | None = None
    target: object = None
    gamma: object = None
    max_successors: int | None = None
    support: TabularMDP | None = None
    dtype: object = None
    spec: Spec = dataclasses.field(init=False, repr=False)
    params: AgentParams = dataclasses.field(init=False, repr=False)

    def __post_init__(self):
        cfg, sup = self.cfg, self.support
        st, hp = split_config(cfg)
        if sup is not None:
            _checks.mdp(sup)
            S0, A0, K0 = sup.next_state.shape
        S = self.num_states if self.num_states is not None else None
        A = self.num_actions
        if sup is None and (S is None or A is None):
            raise ValueError("num_states and num_actions are needed without support")
        S = _int_arg(S0 if S is None else S, "num_states", 1)
        A = _int_arg(A0 if A is None else A, "num_actions", 1)
        if sup is not None and (S, A) != (S0, A0):
            raise ValueError(
                f"num_states, num_actions ({S}, {A}) must match the support's "
                f"({S0}, {A0})"
            )
        K = self.max_successors
        if sup is not None:
            K = K0 if K is None else _int_arg(K, "max_successors", K0, K0)
        else:
            K = S if K is None else _int_arg(K, "max_successors", 1, S)
        if st.uses_ps and sup is None:
            raise ValueError(
                "prioritized_sweeping needs support= (a TabularMDP whose successor "
                "lists build its reverse index of predecessors)"
            )
        gamma = self.gamma if self.gamma is not None else None
        if gamma is None:
            if sup is None:
                raise ValueError("gamma is needed without support")
            gamma = sup.gamma
        gamma = _checks.discount(gamma)
        dtype = _checks.float_dtype(self.dtype, sup.prob if sup is not None else 0.0)
        terminal_target = self.target is None
        target = (
            jnp.zeros(S, bool)
            if terminal_target
            else _checks.target_mask(self.target, S)
        )
        if sup is not None:
            if not _checks.is_concrete(sup.next_state, sup.terminal):
                raise ValueError(
                    "support must be concrete (build the Agent outside jit)"
                )
            successors = jnp.asarray(sup.next_state, jnp.int32)
            terminal = jnp.asarray(sup.terminal)
        else:
            successors = jnp.full((S, A, K), -1, jnp.int32)
            terminal = jnp.zeros(S, bool)
        pred = None
        if st.uses_ps:
            assert sup is not None  # refused above without one
            pred = sweeping.predecessors(sup.next_state, sup.terminal)
            hp = hp._replace(q_init=default_q_init(cfg, sup.reward, sup.prob))
        lay = Layout(K=K, model=st.uses_model, prio=st.uses_ps)
        depth = 1
        if st.uses_mfpt and st.plan_order == "levels":
            depth = level_plan.LEARNED_DEPTH
            if sup is not None:
                depth = level_plan.support_depth(sup.next_state, sup.terminal)
        spec = Spec(
            st,
            S,
            A,
            lay,
            learned=sup is None,
            terminal_target=terminal_target,
            plan_depth=depth,
        )
        hyper = Hyper(*(jnp.asarray(x, dtype) for x in hp))
        params = AgentParams(
            successors, terminal, target, jnp.asarray(gamma, dtype), hyper, pred
        )
        object.__setattr__(self, "spec", spec)
        object.__setattr__(self, "params", params)

    # -- the functional API ----------------------------------------------------

    def init(self, key) -> AgentState:
        """A fresh agent state (the key is consumed: it keys the plans). The
        starting arrays are `self.params`; inside your own jitted code, pass
        them as an argument to `agent.init_from(key, params)` rather than let
        the program capture them as constants."""
        return _init(self.spec, key, self.params)

    def init_from(self, key, params: AgentParams) -> AgentState:
        return _init(self.spec, key, params)

    def act(self, key, state: AgentState, s):
        """int32 []: epsilon-greedy action in s, ties at random."""
        return _act(self.spec, key, state, s)

    def observe(self, key, state, s, a, r, s2, terminal, *, plan: bool = True):
        """Q update, model counts, Dyna / prioritized sweeping, and the MFPT plan
        when due (if `plan`; else left pending for `plan_if_due`)."""
        return _observe(self.spec, key, state, s, a, r, s2, terminal, plan=plan)

    def end_trial(self, state: AgentState, *, plan: bool = True) -> AgentState:
        """Counts a trial (episodic `plan_every`); plans when due if `plan`."""
        return _end_trial(self.spec, state, plan=plan)

    def plan_if_due(self, state: AgentState) -> AgentState:
        return _plan_if_due(self.spec, state)

    def greedy(self, state: AgentState):
        """int32 [S]: the deterministic greedy policy of Q (the evaluated one)."""
        return _greedy(state)

    def q(self, state: AgentState):
        """float [S, A]: the action values."""
        return state.table[..., 0]

    def model(self, state: AgentState) -> TabularMDP:
        """The learned model as a `TabularMDP` (untried pairs stay in place)."""
        return learned_model(self.spec, state)


__all__ = [
    "Agent",
    "AgentParams",
    "AgentState",
    "act",
    "act_with_uniform",
    "end_trial",
    "greedy",
    "init",
    "learned_model",
    "observe",
    "observe_with_words",
    "plan_if_due",
    "words_per_observe",
]
