"""MFPT-VI on the learned model (paper Alg. 1, l. 8-15): a planner component.

Every `plan_every` trials (or iterations), the agent sweeps its Q table on the
learned model in an order of states: by default increasing mean first passage
time into the target under the model's greedy policy (the paper), recomputed
every `mfpt_every` plans; `plan_order="levels"` ranks by hop level instead, at a
cost linear in S (`level_plan`). The component's state is the current sweep
order.

Interface: `init(S)`, `plan(...)` (one plan, when it is due), and the pieces
`plan_order`, `gs_sweeps`, `mfpt_plan`, `mfpt_of_model`, `model_greedy`.
Reads only the successor structure of its `support` (`next_state`, `terminal`,
`gamma`), never probabilities or rewards, and never backs up an untried pair.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from mfpt_jax import chain
from mfpt_jax.agents import _random, level_plan
from mfpt_jax.agents.model import LearnedModel, learned_mdp
from mfpt_jax.agents.policy import random_argmax
from mfpt_jax.agents.table import Layout, model_of
from mfpt_jax.mdp import TabularMDP
from mfpt_jax.solvers.mfpt import mfpt, mfpt_order

PLAN_ORDERS = ("mfpt", "index", "random", "reverse", "levels")


def model_greedy(q, was_tried, u=None):
    """Greedy action among the tried ones (action 0 where none is tried).

    Args:
      q: float [S, A]; was_tried: bool [S, A].
      u: optional float [S] uniforms in [0, 1): ties are then broken uniformly at
        random (the learner's convention); without it, by lowest index.
    """
    if u is None:
        return jnp.argmax(jnp.where(was_tried, q, -jnp.inf), -1).astype(jnp.int32)
    return random_argmax(q, u, was_tried)


def mfpt_of_model(
    q,
    model: LearnedModel,
    support: TabularMDP,
    target,
    *,
    method,
    max_iters=1_000,
    u=None,
):
    """MFPT [S] of the learned model's chain under the greedy policy of Q over the
    tried actions (ties at random when `u [S]` is given). Untried pairs stay in
    place, so a state with no tried way towards the target gets inf (never NaN).
    The plan only needs the ranking, so the iterative solve is capped at
    `max_iters` sweeps as in `mfpt_vi` (an early greedy policy can have huge
    finite passage times that no stationary iteration resolves; the inf pattern
    is exact regardless)."""
    lm = learned_mdp(model, support)
    policy = model_greedy(q, model.counts.sum(-1) > 0, u)
    method = "block_gs" if method == "iterative" else method  # the solver's name
    return mfpt(lm, policy, target, method=method, max_iters=max_iters)


def _sweep_arrays(q, model: LearnedModel, support: TabularMDP):
    n = model.counts.astype(q.dtype)
    total = n.sum(-1, keepdims=True)
    prob = n / jnp.maximum(total, 1)
    reward = model.reward_sum.astype(q.dtype) / jnp.maximum(n, 1)
    upd = (total[..., 0] > 0) & ~support.terminal[:, None]
    return prob, reward, upd


def gs_sweeps(q, model: LearnedModel, support: TabularMDP, order, sweeps: int):
    """Gauss-Seidel sweeps of Q in `order` on the learned model, in place.

    Equals::

        V = max_a Q (0 on terminal states)
        for _ in range(sweeps):
            for s in order:
                Q[s, a] = sum_k p_hat (r_hat + gamma V[s'_k])   for tried a
                V[s] = max_a Q[s, a]

    Returns:
      (q [S, A], backups: tried non-terminal pairs x sweeps, delta: the sup-norm
      change of V in the last sweep).
    """
    prob, reward, upd = _sweep_arrays(q, model, support)
    terminal, ns, gamma = support.terminal, support.next_state, support.gamma
    v = jnp.where(terminal, 0.0, q.max(-1))

    def one(carry, s):
        q, v, d = carry
        qs = jnp.sum(prob[s] * (reward[s] + gamma * v[ns[s]]), -1)
        new = jnp.where(upd[s], qs, q[s])
        q = q.at[s].set(new)
        vs = jnp.where(terminal[s], 0.0, new.max())
        d = jnp.maximum(d, jnp.abs(vs - v[s]))
        v = v.at[s].set(vs)
        return (q, v, d), None

    def sweep(carry, _):
        q, v, _ = carry
        return lax.scan(one, (q, v, jnp.zeros((), q.dtype)), order)[0], None

    (q, v, d), _ = lax.scan(sweep, (q, v, jnp.zeros((), q.dtype)), None, length=sweeps)
    return q, (jnp.sum(upd) * sweeps).astype(jnp.int32), d


def plan_order(q, model, support, target, words, *, order: str, method, depth=1):
    """The sweep order of one plan (int32 [S]).

    Args:
      words: uint32 [S, 2] random words of this plan (ties of the greedy policy,
        the "random" permutation).
      order: "mfpt" (increasing MFPT of the greedy policy, inf last: the paper),
        "reverse" (decreasing MFPT, inf first), "index" (state index), "random"
        (a fresh uniformly random permutation), "levels" (increasing hop level
        of the same greedy policy: `level_plan.level_order`).
      depth: static predecessor-table depth of the "levels" order.
    """
    S = q.shape[0]
    if order == "index":
        return jnp.arange(S, dtype=jnp.int32)
    if order == "random":
        return jnp.argsort(words[:, 1], stable=True).astype(jnp.int32)
    u = _random.unit(words[:, 0])
    if order == "levels":
        policy = model_greedy(q, model.counts.sum(-1) > 0, u)
        return level_plan.level_order(model, support, target, policy, depth=depth)
    mu = mfpt_of_model(q, model, support, target, method=method, u=u)
    ranked = mfpt_order(mu)
    return ranked[::-1] if order == "reverse" else ranked


def mfpt_plan(
    tab,
    lay: Layout,
    order,
    fresh,
    support: TabularMDP,
    target,
    words_of,
    *,
    method,
    sweeps,
    sweep_order="mfpt",
    plan_tol=None,
    depth=1,
):
    """One MFPT-VI plan on the learned model.

    Authors'-code protocol (`plan_tol` None): a fresh sweep order when `fresh`,
    then `sweeps` Gauss-Seidel sweeps of Q in that order. The paper's literal
    Algorithm 1 (`plan_tol` a float): repeat {order of the current greedy policy;
    one sweep} until the sup-norm change of V is <= plan_tol, at most `sweeps`
    times. The sweeps are `level_plan.ordered_sweeps`: `gs_sweeps` carrying only
    V through the scan (bitwise the same under XLA's defaults; an MFPT-order plan
    ~11x cheaper at 10^3 states, ~55x at 10^4 and ~150x at 3 * 10^4 voxels,
    `benchmarks/plan_cost.py`; under
    `fast_cpu_loops` the two compile to different kernels and may differ in the
    last bit).

    Args:
      words_of: function of an int32 round index -> uint32 [S, 2] random words.
      depth: static predecessor-table depth of the "levels" order.

    Returns:
      (tab, order, backups).
    """
    q = tab[..., 0]
    model = model_of(tab, lay)

    def order_at(q, i):
        return plan_order(
            q,
            model,
            support,
            target,
            words_of(i),
            order=sweep_order,
            method=method,
            depth=depth,
        )

    def sweep_in(q, order, n):  # every order is a permutation: V-only sweeps
        prob, reward, upd = _sweep_arrays(q, model, support)
        q, d = level_plan.ordered_sweeps(q, prob, reward, upd, support, order, n)
        return q, (jnp.sum(upd) * n).astype(jnp.int32), d

    if plan_tol is None:
        order = lax.cond(fresh, lambda: order_at(q, 0), lambda: order)
        q, n, _ = sweep_in(q, order, sweeps)
        return tab.at[..., 0].set(q), order, n

    def cond(c):
        _, _, i, d, _ = c
        return (i < sweeps) & (d > plan_tol)

    def body(c):
        q, _, i, _, n = c
        order = order_at(q, i)
        q, m, d = sweep_in(q, order, 1)
        return q, order, i + 1, d, n + m

    init = (q, order, jnp.zeros((), jnp.int32), jnp.asarray(jnp.inf, q.dtype))
    q, order, _, _, n = lax.while_loop(cond, body, init + (jnp.zeros((), jnp.int32),))
    return tab.at[..., 0].set(q), order, n


class MfptState(NamedTuple):
    """The MFPT planner's own state."""

    order: jax.Array  # int32 [S] the current sweep order


def init(num_states: int) -> MfptState:
    return MfptState(jnp.arange(num_states, dtype=jnp.int32))


def plan(
    tab,
    lay: Layout,
    state: MfptState,
    plans,
    support,
    target,
    key,
    *,
    st,
    plan_tol,
    depth=1,
):
    """One plan of the agent's table (number `plans` of its run).

    Equals::

        if plans % mfpt_every == 0: order = plan_order(greedy policy of Q, ...)
        Q = gs_sweeps(Q, learned model, order, sweeps_per_plan)   # (or the
        #   literal Algorithm 1 with plan_tol: see `mfpt_plan`)

    Args:
      tab: float [S, A, C] packed table; state: the component's state.
      plans: int32 [] plans run so far (keys the plan's random words).
      support: a `TabularMDP` whose `next_state` names the successor of every
        count slot (only `next_state`, `terminal`, `gamma` are read).
      target: bool [S] MFPT target.
      key: uint32 [2] the run's threefry key (`_random.run_key`).
      st: the config's static part (`config.Static`).
      plan_tol: float [] (read when `st.plan_until`).
      depth: static predecessor-table depth of the "levels" order
        (`level_plan.support_depth` of the support).

    Returns:
      (tab, state, backups).
    """
    S = tab.shape[0]
    method = st.mfpt_method
    if method == "auto":
        method = "dense" if S <= chain.DENSE_MAX_STATES else "block_gs"

    def words_of(rnd):
        return _random.plan_words(key, plans, rnd, S)

    tab, order, n = mfpt_plan(
        tab,
        lay,
        state.order,
        plans % st.mfpt_every == 0,
        support,
        target,
        words_of,
        method=method,
        sweeps=st.sweeps_per_plan,
        sweep_order=st.plan_order,
        plan_tol=plan_tol if st.plan_until else None,
        depth=depth,
    )
    return tab, MfptState(order), n


__all__ = [
    "PLAN_ORDERS",
    "MfptState",
    "gs_sweeps",
    "init",
    "mfpt_of_model",
    "mfpt_plan",
    "model_greedy",
    "plan",
    "plan_order",
]
