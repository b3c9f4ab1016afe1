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
from mfpt_jax.agents import _random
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


# every learner on the slippery grid in episodes; deterministic and uniform
# sampling for the learners whose code differs there (each case compiles twice)
# (two run in `make test`, the rest are marked slow: two compiles each)
FAST_CASES = {"mfpt_q", "prioritized_sweeping"}
CASES = [
    pytest.param(
        0.1,
        "episodic",
        alg,
        marks=() if alg in FAST_CASES else pytest.mark.slow,
    )
    for alg in ALGORITHMS
] + [
    pytest.param(0.0, "episodic", "prioritized_sweeping", marks=pytest.mark.slow),
    pytest.param(0.0, "episodic", "mfpt_dyna", marks=pytest.mark.slow),
    pytest.param(0.1, "uniform", "mfpt_q", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("slip, sampling, alg", CASES)
def test_the_agent_driven_by_the_training_loops_words_reproduces_train_bitwise(
    alg, slip, sampling
):
    env, mdp = world(slip)
    cfg = config(alg, sampling)
    key = jax.random.key(5)
    ref = mj.train(
        key,
        mdp,
        cfg,
        start=env.start,
        target=env.goal,
        max_iterations=N,
        eval_every=None,
        v_star=jnp.zeros(mdp.num_states),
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


# -- learning without a true model ---------------------------------------------------


def drive(agent, mdp, start, goal, steps, seed=0, key=0):
    """A Python loop: the agent acts, a NumPy sampler of the true model (which the
    agent never sees) answers. Returns the final state and the transitions."""
    rng = np.random.default_rng(seed)
    ns, prob, rew = (np.asarray(x) for x in (mdp.next_state, mdp.prob, mdp.reward))
    state = agent.init(jax.random.key(key))
    keys = jax.random.split(jax.random.key(key + 1), 2 * steps)
    s, trace = start, []
    for t in range(steps):
        a = int(agent.act(keys[2 * t], state, s))
        k = rng.choice(ns.shape[-1], p=prob[s, a])
        s2, r = int(ns[s, a, k]), float(rew[s, a, k])
        done = s2 == goal
        state = agent.observe(keys[2 * t + 1], state, s, a, r, s2, done)
        trace.append((s, a, r, s2, done, keys[2 * t + 1]))
        if done:
            state = agent.end_trial(state)
            s = start
        else:
            s = s2
    return state, trace


def numpy_learner(trace, S, A, K, gamma, alpha, planning_steps):
    """Q-learning (+ Dyna replays drawn from the same key's words) and the
    learned slots, in plain NumPy."""
    Q = np.zeros((S, A))
    succ = np.full((S, A, K), -1)
    counts = np.zeros((S, A, K))
    rsum = np.zeros((S, A, K))
    seen, term = [], np.zeros(S, bool)
    for s, a, r, s2, done, key in trace:
        boot = 0.0 if done else Q[s2].max()
        Q[s, a] += alpha * (r + gamma * boot - Q[s, a])
        term[s2] |= done
        slots = list(succ[s, a])
        k = slots.index(s2) if s2 in slots else (slots.index(-1) if -1 in slots else -1)
        if k >= 0:
            first_of_state = counts[s].sum() == 0
            succ[s, a, k] = s2
            counts[s, a, k] += 1
            rsum[s, a, k] += r
            if first_of_state:
                seen.append(s)
        if planning_steps:
            w = np.asarray(
                jax.random.bits(key, (planning_steps, 2 if K == 1 else 4), jnp.uint32)
            )
            for wm in w:
                ss = seen[below(wm[0], len(seen))]
                tried = np.flatnonzero(counts[ss].sum(-1) > 0)
                aa = tried[below(wm[1], len(tried))]
                cum = np.cumsum(counts[ss, aa])
                kk = (
                    min(int(np.sum(cum <= below(wm[2], cum[-1]))), K - 1)
                    if K > 1
                    else 0
                )
                t2 = succ[ss, aa, kk]
                rr = rsum[ss, aa, kk] / counts[ss, aa, kk]
                bb = 0.0 if term[t2] else Q[t2].max()
                Q[ss, aa] += alpha * (rr + gamma * bb - Q[ss, aa])
    return Q, succ, counts, rsum, term


def below(w, n):
    return int((int(w) * int(n)) >> 32)


@pytest.mark.parametrize("alg, K", [("q_learning", 4), ("dyna_q", 4), ("dyna_q", 16)])
def test_an_agent_without_a_model_equals_numpy_q_learning_and_dyna_on_its_transitions(
    alg, K
):
    env, mdp = world(0.2)
    S, A = mdp.num_states, mdp.num_actions
    cfg = mj.AgentConfig(algorithm=alg, planning_steps=3, alpha=0.2)
    agent = mj.Agent(
        cfg, num_states=S, num_actions=A, target=env.goal, gamma=0.9, max_successors=K
    )
    state, trace = drive(agent, mdp, env.start, env.goal, 300)
    Q, succ, counts, rsum, term = numpy_learner(
        trace, S, A, K, 0.9, 0.2, 3 if alg == "dyna_q" else 0
    )
    np.testing.assert_allclose(np.asarray(agent.q(state)), Q, rtol=1e-12, atol=1e-13)
    assert int(state.stats.iterations) == 300
    assert int(state.stats.trials) == sum(t[4] for t in trace)
    if alg == "dyna_q":
        np.testing.assert_array_equal(np.asarray(state.successors), succ)
        np.testing.assert_array_equal(np.asarray(state.table[..., 1 : 1 + K]), counts)
        np.testing.assert_allclose(np.asarray(state.table[..., 1 + K :]), rsum)
        np.testing.assert_array_equal(np.asarray(state.terminal), term)
        assert bool(term[env.goal]) and int(term.sum()) == 1
        # The learned model: normalised counts on the learned slots; untried
        # pairs (and empty slots) stay in place.
        m = agent.model(state)
        tried = counts.sum(-1) > 0
        p = np.asarray(m.prob)
        np.testing.assert_allclose(
            p[tried], (counts / np.maximum(counts.sum(-1, keepdims=True), 1))[tried]
        )
        own = np.arange(S)[:, None]
        np.testing.assert_array_equal(
            np.asarray(m.next_state)[~tried][:, 0], np.broadcast_to(own, (S, A))[~tried]
        )
        assert np.all(p[~tried][:, 0] == 1.0)


def test_more_successors_than_slots_set_overflow_and_reading_the_model_fails():
    env, mdp = world(0.5)  # slip: up to 9 distinct successors per pair
    S, A = mdp.num_states, mdp.num_actions
    agent = mj.Agent(
        mj.AgentConfig(algorithm="dyna_q", planning_steps=1),
        num_states=S,
        num_actions=A,
        target=env.goal,
        gamma=0.9,
        max_successors=1,
    )
    state, _ = drive(agent, mdp, env.start, env.goal, 200)
    assert bool(state.overflow)
    with pytest.raises(ValueError, match="max_successors=1"):
        agent.model(state)
    # Every slot holds the first successor observed; the Q update still ran.
    assert np.all(np.asarray(state.table[..., 1]) >= 0)
    assert float(np.abs(np.asarray(agent.q(state))).sum()) > 0
    dense = mj.Agent(
        agent.cfg, num_states=S, num_actions=A, target=env.goal, gamma=0.9
    )  # K = num_states
    state, _ = drive(dense, mdp, env.start, env.goal, 200)
    assert not bool(state.overflow) and dense.spec.layout.K == S
    assert dense.model(state).next_state.shape == (S, A, S)


@pytest.mark.slow  # two compiles of a vmapped MFPT-DYNA (~50 s)
def test_greedy_act_and_model_and_vmap_over_independent_agents():
    env, mdp = world(0.1)
    S, A = mdp.num_states, mdp.num_actions
    cfg = mj.AgentConfig(
        algorithm="mfpt_dyna", planning_steps=2, plan_every=2, sampling="uniform"
    )
    agent = mj.Agent(
        cfg, num_states=S, num_actions=A, target=env.goal, gamma=0.9, max_successors=9
    )
    B, T = 4, 30
    keys = jax.random.split(jax.random.key(0), B)
    rng = np.random.default_rng(0)
    s = rng.integers(0, S, (T, B))
    a = rng.integers(0, A, (T, B))
    ns = np.asarray(mdp.next_state)
    s2 = ns[s, a, rng.integers(0, 9, (T, B))]
    r = rng.normal(size=(T, B))
    term = s2 == env.goal

    def run(keys, s, a, r, s2, term):
        states = jax.vmap(agent.init)(keys)

        def body(states, x):
            k, s, a, r, s2, d = x
            return jax.vmap(agent.observe)(k, states, s, a, r, s2, d), None

        ks = jax.vmap(lambda k: jax.random.split(k, T))(keys).swapaxes(0, 1)
        return jax.lax.scan(body, states, (ks, s, a, r, s2, term))[0]

    batched = jax.jit(run)(keys, s, a, r, s2, term)
    for b in range(B):
        one = jax.jit(run)(
            keys[b : b + 1],
            s[:, b : b + 1],
            a[:, b : b + 1],
            r[:, b : b + 1],
            s2[:, b : b + 1],
            term[:, b : b + 1],
        )
        np.testing.assert_allclose(
            np.asarray(batched.table[b]),
            np.asarray(one.table[0]),
            rtol=1e-12,
            atol=1e-13,
        )
        assert int(batched.stats.plans[b]) == T // 2 == int(one.stats.plans[0])
    acts = jax.vmap(agent.act, in_axes=(0, 0, None))(keys, batched, 3)
    assert acts.shape == (B,) and acts.dtype == jnp.int32
    pi = agent.greedy(jax.tree_util.tree_map(lambda x: x[0], batched))
    np.testing.assert_array_equal(
        np.asarray(pi), np.argmax(np.asarray(batched.table[0, ..., 0]), -1)
    )
    assert hash(agent) == hash(agent) and agent != mj.Agent(cfg, support=mdp)


@pytest.mark.parametrize(
    "kw, exc, match",
    [
        (dict(num_states=None), ValueError, "num_states"),
        (dict(gamma=None), ValueError, "gamma"),
        (dict(gamma=1.5), ValueError, "gamma"),
        (dict(max_successors=0), ValueError, "max_successors"),
        (dict(max_successors=99), ValueError, "max_successors"),
        (dict(target=99), ValueError, "target"),
        (dict(num_actions=2.0), TypeError, "num_actions"),
        (
            dict(cfg=mj.AgentConfig(algorithm="prioritized_sweeping")),
            ValueError,
            "support",
        ),
    ],
)
def test_agent_arguments_are_validated_before_any_compilation(kw, exc, match):
    args = dict(cfg=mj.AgentConfig(), num_states=10, num_actions=4, target=3, gamma=0.9)
    with pytest.raises(exc, match=match):
        mj.Agent(**{**args, **kw})


def test_a_support_gives_the_slots_and_q_learning_keeps_no_model():
    env, mdp = world(0.0)
    agent = mj.Agent(
        mj.AgentConfig(algorithm="prioritized_sweeping"), support=mdp, target=env.goal
    )
    assert agent.spec.layout.K == mdp.num_successors and not agent.spec.learned
    with pytest.raises(ValueError, match="max_successors"):
        mj.Agent(agent.cfg, support=mdp, max_successors=mdp.num_successors + 1)
    q = mj.Agent(mj.AgentConfig(), support=mdp)
    with pytest.raises(ValueError, match="no model"):
        q.model(q.init(jax.random.key(0)))
