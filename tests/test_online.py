"""Learning from a functional environment (mfpt_jax.agents.online) and the
gymnax-style grid environment (mfpt_jax.envs.functional).

Oracles: the model's own probabilities (Monte Carlo frequencies of the
environment's moves), the analytic return of a shortest path, and a Python loop
over keys for the vmapped batch.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mfpt_jax as mj
from mfpt_jax.agents import online
from mfpt_jax.envs.functional import TabularEnv

MAP = """
S..#.
.#...
...#.
.#..G
"""
GOAL, STEP = 10.0, -1.0


@functools.cache
def grid(slip=0.0):
    return mj.GridWorld.from_ascii(MAP, slip=slip, goal_reward=GOAL, step_reward=STEP)


def shortest_path_length(world):
    """BFS over the grid's deterministic moves (an independent oracle)."""
    succ = np.asarray(world.to_mdp(gamma=0.9).next_state)[..., 0]
    dist = {world.goal: 0}
    frontier = [world.goal]
    while frontier:
        nxt = []
        for s in range(len(succ)):
            if s not in dist and any(t in frontier for t in succ[s]):
                dist[s] = dist[frontier[0]] + 1
                nxt.append(s)
        frontier = nxt
    return dist[world.start]


def test_the_environment_moves_with_the_models_probabilities_and_resets_itself():
    world = grid(slip=0.3)
    env = TabularEnv.from_grid(world, max_steps=50)
    mdp = env.mdp
    s, a = 6, 2
    n = 20_000
    es = mj_env_state(s)
    _, _, r, _, info = jax.vmap(env.step, in_axes=(0, None, None))(
        jax.random.split(jax.random.key(0), n), es, a
    )
    freq = np.bincount(np.asarray(info["next_obs"]), minlength=mdp.num_states) / n
    want = np.zeros(mdp.num_states)
    np.add.at(want, np.asarray(mdp.next_state[s, a]), np.asarray(mdp.prob[s, a]))
    np.testing.assert_allclose(freq, want, atol=4 * np.sqrt(0.25 / n))
    # Entering the goal terminates and resets to the start; the reward is paid.
    det = TabularEnv.from_grid(grid(), max_steps=50)
    moves = np.asarray(det.mdp.next_state[:, :, 0])
    s_in, a_in = (int(x[0]) for x in np.nonzero(moves == world.goal))
    if s_in == world.goal:  # the goal's own stay move: take the next one
        s_in, a_in = (int(x[1]) for x in np.nonzero(moves == world.goal))
    obs, es2, r, done, info = det.step(jax.random.key(1), mj_env_state(s_in), a_in)
    assert bool(done) and bool(info["terminated"]) and not bool(info["truncated"])
    assert int(info["next_obs"]) == world.goal and int(obs) == world.start
    assert float(r) == GOAL and int(es2.time) == 0
    # Truncation after max_steps, not terminal.
    short = TabularEnv.from_grid(grid(), max_steps=1)
    obs, _, r, done, info = short.step(jax.random.key(2), mj_env_state(0), 8)  # stay
    assert bool(done) and bool(info["truncated"]) and not bool(info["terminated"])
    assert float(r) == STEP


def mj_env_state(s):
    from mfpt_jax.envs.functional import EnvState

    return EnvState(jnp.int32(s), jnp.int32(0))


def test_greedy_rollouts_of_the_optimal_policy_return_the_shortest_paths_return():
    world = grid()
    env = TabularEnv.from_grid(world, max_steps=100)
    pi = mj.value_iteration(world.to_mdp(gamma=0.95), tol=1e-10).policy
    d = shortest_path_length(world)
    ret = online.evaluate_returns(jax.random.key(0), env, pi, episodes=8)
    assert float(ret) == GOAL + (d - 1) * STEP
    # A policy that never moves is truncated at max_steps, paying each step.
    stay = jnp.full(world.num_states, 8, jnp.int32)
    ret = online.evaluate_returns(
        jax.random.key(0), env, stay, episodes=4, max_steps=30
    )
    assert float(ret) == 30 * STEP


@functools.cache
def agent_and_env(alg="mfpt_q"):
    world = grid()
    env = TabularEnv.from_grid(world, max_steps=60, random_start=True)
    cfg = mj.AgentConfig(algorithm=alg, plan_every=2, epsilon=0.3)
    agent = mj.Agent(
        cfg,
        num_states=env.num_states,
        num_actions=env.num_actions,
        target=world.goal,
        gamma=0.95,
        max_successors=1,
    )
    return world, env, agent


# MFPT-Q (~70 s of compiles) runs with make test-all; Q-learning keeps the vmap
# of the functional agent in make test.
@pytest.mark.parametrize(
    "alg", ["q_learning", pytest.param("mfpt_q", marks=pytest.mark.slow)]
)
def test_a_batch_of_agents_in_one_vmapped_program_equals_a_loop_over_their_keys(alg):
    _, env, agent = agent_and_env(alg)
    keys = jax.random.split(jax.random.key(0), 4)
    kw = dict(steps=600, eval_every=200, eval_episodes=4, eval_max_steps=40)
    batched = jax.jit(jax.vmap(lambda k: online.train_env(k, agent, env, **kw)))(keys)
    for i, k in enumerate(keys):
        one = online.train_env(k, agent, env, **kw)
        np.testing.assert_allclose(
            np.asarray(batched.state.table[i]),
            np.asarray(one.state.table),
            rtol=1e-12,
            atol=1e-13,
        )
        for f in ("steps", "trials"):
            np.testing.assert_array_equal(
                getattr(batched.curve, f)[i], getattr(one.curve, f)
            )
        np.testing.assert_allclose(batched.curve.mean_return[i], one.curve.mean_return)
        if alg == "mfpt_q":
            assert int(one.state.stats.plans) == int(one.state.stats.trials) // 2
    np.testing.assert_array_equal(batched.curve.steps[0], [0, 200, 400, 600])
    assert not np.array_equal(batched.state.table[0], batched.state.table[1])


def test_mfpt_q_learns_the_shortest_path_from_its_own_experience():
    world, env, agent = agent_and_env()
    res = online.train_env(
        jax.random.key(3),
        agent,
        env,
        steps=3000,
        eval_every=1000,
        eval_episodes=16,
        eval_max_steps=60,
    )
    d_opt = GOAL + (shortest_path_length(world) - 1) * STEP  # from the start only
    fixed = TabularEnv.from_grid(world, max_steps=60)
    ret = online.evaluate_returns(
        jax.random.key(9), fixed, agent.greedy(res.state), episodes=4
    )
    assert float(ret) == d_opt
    assert float(res.curve.mean_return[-1]) > float(res.curve.mean_return[0])
    # Deterministic world: the learned model is the grid's own moves where tried.
    m = agent.model(res.state)
    tried = np.asarray(res.state.table[..., 1]) > 0
    true_next = np.asarray(world.to_mdp(gamma=0.9).next_state[..., 0])
    np.testing.assert_array_equal(
        np.asarray(m.next_state[..., 0])[tried], true_next[tried]
    )


def test_train_env_validates_its_arguments():
    _, env, agent = agent_and_env()
    with pytest.raises(TypeError, match="agent"):
        online.train_env(jax.random.key(0), "agent", env, steps=10, eval_every=5)
    with pytest.raises(ValueError, match="eval_every"):
        online.train_env(jax.random.key(0), agent, env, steps=10, eval_every=0)
    with pytest.raises(ValueError, match="max_steps"):
        TabularEnv.from_grid(grid(), max_steps=0)
