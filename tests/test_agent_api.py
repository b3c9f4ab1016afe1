"""The functional Agent (mfpt_jax.agents.agent): init / act / observe / end_trial /
greedy / model, learning without a true model.

Oracles: the compiled training loop driven through the same random words (the
agent is its update, so the Q tables agree bitwise), plain NumPy Q-learning fed
the agent's own transitions, and counts of the transitions fed to it.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mfpt_jax as mj
from mfpt_jax.agents import _random, dyna
from mfpt_jax.agents import agent as agent_lib
from mfpt_jax.agents.config import ALGORITHMS
from mfpt_jax.agents.learn import prepare
from mfpt_jax.agents.step import sample_world, slots

MAP = """
S..#.
.#...
...#.
.#..G
"""
N = 400  # iterations of the replayed runs


@functools.cache
def world(slip):
    env = mj.GridWorld.from_ascii(MAP, slip=slip)
    return env, env.to_mdp(gamma=0.95)


def config(alg, sampling):
    return mj.AgentConfig(
        algorithm=alg, sampling=sampling, plan_every=3, planning_steps=3
    )


def replay_train(key, params, world_arrays, agent, n):
    """The training loop written with the Agent's functions: the same words,
    the same world samples, act / observe / end_trial in place of the fused
    step (a lax.scan)."""
    spec = agent.spec
    st, K = spec.static, spec.layout.K
    state = agent.init_from(key, params)
    kp = state.key
    w0 = _random.words(kp, jnp.array(_random.INIT_COUNTER, jnp.uint32), 1, (0,))[0]
    starts, n_starts = world_arrays.starts, world_arrays.n_starts
    s0 = starts[_random.below(w0[1], n_starts)]
    w = _random.words(kp, jnp.zeros((), jnp.uint32), n, slots(spec))
    steps, per = agent_lib.words_per_observe(spec)

    def body(carry, wi):
        state, s_cur = carry
        drawn = starts[_random.below(wi[1], n_starts)]
        s = drawn if st.sampling == "uniform" else s_cur
        a = agent_lib.act_with_uniform(spec, state, s, _random.unit(wi[0]))
        s2, r, _, _ = sample_world(world_arrays, s, a, wi, K)
        flags = world_arrays.flags[s2]
        words = wi[2 * (1 if K == 1 else 2) :][: steps * per].reshape(steps, per)
        state = agent_lib.observe_with_words(
            spec, state, s, a, r, s2, (flags & 1) != 0, words
        )
        if st.sampling == "uniform":
            ended = jnp.array(True)
        else:
            ended = ((flags & 2) != 0) | (state.stats.trial_step >= st.max_trial_steps)
        state = lax_cond(ended, lambda x: agent_lib.end_trial(spec, x), state)
        return (state, jnp.where(ended, drawn, s2)), (s, a, r, s2, flags & 1)

    (state, _), trace = jax.lax.scan(body, (state, s0), w)
    return state, trace


def lax_cond(pred, fn, x):
    return jax.lax.cond(pred, fn, lambda y: y, x)


@pytest.mark.parametrize("alg", ALGORITHMS)
@pytest.mark.parametrize(
    "slip, sampling", [(0.0, "episodic"), (0.1, "episodic"), (0.1, "uniform")]
)
def test_the_agent_driven_by_the_training_loops_words_reproduces_train_bitwise(
    alg, slip, sampling
):
    env, mdp = world(slip)
    cfg = config(alg, sampling)
    key = jax.random.key(5)
    ref = mj.train(
        key, mdp, cfg, start=env.start, target=env.goal, max_iterations=N,
        eval_every=None, v_star=jnp.zeros(mdp.num_states),
    )
    agent = mj.Agent(cfg, target=env.goal, support=mdp)
    _, run, _, _ = prepare(mdp, cfg, env.start, env.goal, N, None, ref.q[:, 0] * 0)
    replay = jax.jit(replay_train, static_argnums=(3, 4))
    state, _ = replay(key, agent.params, run.world, agent, N)
    np.testing.assert_array_equal(np.asarray(agent.q(state)), np.asarray(ref.q))
    assert int(state.stats.iterations) == N
    assert int(state.stats.backups) == int(ref.backups)
    assert int(state.stats.plans) == int(ref.plans)
    if ref.model is not None:
        counts = np.asarray(state.table[..., 1 : 1 + mdp.num_successors])
        np.testing.assert_array_equal(counts, np.asarray(ref.model.counts))
