"""Learning from a functional environment, and evaluation by returns.

For a world without a known model there is no V* to measure a policy against;
`evaluate_returns` measures it by the mean return of greedy rollouts in the
environment itself, and `train_env` trains an `Agent` there for a number of
steps, evaluating every `eval_every` steps: a learning curve in returns. The
environment is gymnax-style (`envs.functional.TabularEnv`, or any pytree with
`reset(key) -> (obs, env_state)` and `step(key, env_state, action) -> (obs,
env_state, reward, done, info)`, resetting itself when done; the update takes
the transition's true next state from `info["next_obs"]` and the no-bootstrap
flag from `info["terminated"]` when present, else `obs` and `done`).

One run is one compiled program, so a batch of agents is one `vmap`:

    run = jax.jit(jax.vmap(lambda k: train_env(k, agent, env, steps=10_000,
                                               eval_every=1_000)))
    result = run(jax.random.split(key, 16))      # every field gains [16]

MFPT-VI plans run in phases between steps (`plan_if_due` after an inner loop
that stops when a plan is due), so under `vmap` a plan is computed only when
some agent of the batch has one due.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from mfpt_jax import _checks
from mfpt_jax.agents import agent as agent_lib
from mfpt_jax.agents.core import AgentState


class Curve(NamedTuple):
    """A learning curve in returns (E evaluations, the first before learning)."""

    steps: jax.Array  # int32 [E] environment steps before each evaluation
    trials: jax.Array  # int32 [E] trials completed by then
    mean_return: jax.Array  # float [E] mean return of the greedy policy


class OnlineResult(NamedTuple):
    """Outcome of `train_env`."""

    state: AgentState  # the final agent
    curve: Curve


def _transition(obs, done, info):
    s2 = info["next_obs"] if "next_obs" in info else obs
    terminated = info["terminated"] if "terminated" in info else done
    return s2, terminated


def episode_returns(key, env, policy, *, episodes: int, max_steps: int, discount=1.0):
    """float [episodes]: returns of `policy` (int [S]) in `env`, each episode from
    `env.reset`, until it is done or after `max_steps` steps.

    Equals::

        for e in range(episodes):
            obs = reset(); G = 0
            for t in range(max_steps):
                obs, r, done = step(policy[obs]); G += discount**t * r
                if done: break
    """
    policy = jnp.asarray(policy, jnp.int32)

    def one(k):
        k_reset, k_steps = jax.random.split(k)
        obs, es = env.reset(k_reset)

        def body(c, kt):
            es, obs, alive, ret, disc = c
            obs2, es2, r, done, _ = env.step(kt, es, policy[obs])
            ret = ret + jnp.where(alive, disc * r, 0.0)
            return (es2, obs2, alive & ~done, ret, disc * discount), None

        dt = env.mdp.dtype if hasattr(env, "mdp") else jnp.zeros(()).dtype
        init = (es, obs, jnp.array(True), jnp.zeros((), dt), jnp.ones((), dt))
        c, _ = lax.scan(body, init, jax.random.split(k_steps, max_steps))
        return c[3]

    return jax.vmap(one)(jax.random.split(key, episodes))


def evaluate_returns(
    key, env, policy, *, episodes: int = 100, max_steps: int = 1000, discount=1.0
):
    """float []: the mean of `episode_returns` (greedy rollouts, no model needed)."""
    episodes = _checks.positive_int(episodes, "episodes")
    max_steps = _checks.positive_int(max_steps, "max_steps")
    return jnp.mean(
        episode_returns(
            key, env, policy, episodes=episodes, max_steps=max_steps, discount=discount
        )
    )


def _env_step(spec, env, carry, key):
    """act, env.step, observe (no plan), end_trial when done."""
    state, es, obs = carry
    k_act, k_env, k_obs = jax.random.split(key, 3)
    a = agent_lib.act(spec, k_act, state, obs)
    obs2, es, r, done, info = env.step(k_env, es, a)
    s2, terminated = _transition(obs2, done, info)
    state = agent_lib.observe(spec, k_obs, state, obs, a, r, s2, terminated, plan=False)
    ended = agent_lib.end_trial(spec, state, plan=False)
    state = state._replace(counters=jnp.where(done, ended.counters, state.counters))
    return state, es, obs2


def run_steps(spec, env, state, env_state, obs, key, n):
    """Advances agent and environment by `n` (traced) steps, step t keyed by
    `fold_in(key, t)`; MFPT plans run between steps when due.

    Returns:
      (state, env_state, obs).
    """

    def inner_cond(c):
        go = c[3] < n
        if spec.static.uses_mfpt:
            go = go & (c[0].stats.pending == 0)
        return go

    def inner_body(c):
        state, es, obs, t = c
        state, es, obs = _env_step(
            spec, env, (state, es, obs), jax.random.fold_in(key, t)
        )
        return state, es, obs, t + 1

    init = (state, env_state, obs, jnp.zeros((), jnp.int32))
    if not spec.static.uses_mfpt:
        return lax.while_loop(inner_cond, inner_body, init)[:3]

    def outer_body(c):
        state, es, obs, t = lax.while_loop(inner_cond, inner_body, c)
        return agent_lib.plan_if_due(spec, state), es, obs, t

    return lax.while_loop(lambda c: c[3] < n, outer_body, init)[:3]


@functools.partial(
    jax.jit,
    static_argnames=("agent", "steps", "eval_every", "eval_episodes", "eval_max_steps"),
)
def _train_env(
    key,
    env,
    params,
    discount,
    *,
    agent,
    steps,
    eval_every,
    eval_episodes,
    eval_max_steps,
):
    spec = agent.spec
    k_init, k_reset, k_run, k_eval = jax.random.split(key, 4)
    state = agent_lib.init(spec, k_init, params)
    obs, es = env.reset(k_reset)
    kw = dict(episodes=eval_episodes, max_steps=eval_max_steps, discount=discount)

    def evaluate(state, i):
        pol = agent_lib.greedy(state)
        return evaluate_returns(jax.random.fold_in(k_eval, i), env, pol, **kw)

    r0 = evaluate(state, 0)

    def chunk(carry, i):
        state, es, obs = carry
        n = jnp.minimum(eval_every, steps - i * eval_every)
        state, es, obs = run_steps(
            spec, env, state, es, obs, jax.random.fold_in(k_run, i), n
        )
        out = (state.stats.iterations, state.stats.trials, evaluate(state, i + 1))
        return (state, es, obs), out

    n_chunks = -(-steps // eval_every)
    (state, _, _), (its, trials, rets) = lax.scan(
        chunk, (state, es, obs), jnp.arange(n_chunks)
    )
    zero = jnp.zeros(1, jnp.int32)
    curve = Curve(
        jnp.concatenate([zero, its]),
        jnp.concatenate([zero, trials]),
        jnp.concatenate([r0[None], rets]),
    )
    return OnlineResult(state, curve)


def train_env(
    key,
    agent,
    env,
    *,
    steps: int,
    eval_every: int,
    eval_episodes: int = 100,
    eval_max_steps: int = 1000,
    discount=1.0,
) -> OnlineResult:
    """Trains `agent` for `steps` environment steps, evaluating its greedy
    policy by returns before learning and every `eval_every` steps (compiled;
    vmap it over keys for a batch of agents).

    Equals::

        state = agent.init(k); obs = env.reset()
        for t in range(steps):
            a = agent.act(k_t, state, obs)
            obs, r, done, info = env.step(a)
            state = agent.observe(k_t', state, s, a, r, info["next_obs"],
                                  info["terminated"])
            if done: state = agent.end_trial(state)
            if (t + 1) % eval_every == 0: curve.append(evaluate_returns(...))

    Args:
      key: a jax.random key (consumed).
      agent: an `Agent` (static).
      env: a functional environment (a pytree; see the module docstring).
      steps: environment steps in total; eval_every: steps between evaluations.
      eval_episodes, eval_max_steps: rollouts per evaluation and their length.
      discount: of the evaluated returns (1: the plain episode return).

    Returns:
      `OnlineResult(state, curve)`.
    """
    if not isinstance(agent, agent_lib.Agent):
        raise TypeError(f"agent must be an Agent, got {type(agent).__name__}")
    steps = _checks.positive_int(steps, "steps")
    eval_every = _checks.positive_int(eval_every, "eval_every")
    return _train_env(
        key,
        env,
        agent.params,
        discount,
        agent=agent,
        steps=steps,
        eval_every=eval_every,
        eval_episodes=_checks.positive_int(eval_episodes, "eval_episodes"),
        eval_max_steps=_checks.positive_int(eval_max_steps, "eval_max_steps"),
    )


__all__ = [
    "Curve",
    "OnlineResult",
    "episode_returns",
    "evaluate_returns",
    "run_steps",
    "train_env",
]
