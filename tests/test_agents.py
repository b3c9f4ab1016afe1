"""Learners (mfpt_jax.agents) against independent NumPy oracles.

Compiles dominate the cost here, so the runs are few and shared: one tiny 2D world
without slip and one 3D world with slip, two seeds per run, the same iteration
budget everywhere (so `train_batch` compiles once per algorithm and world), and 3
planning steps (unrolled in the compiled loop) instead of the default 10.

Slip makes near-ties: in the 3D world below, Q* separates actions by 1e-4 .. 0.07,
below what sampled learning resolves in a test budget (the model's counts after
60k iterations still carry ~0.1 of noise). "Optimal" there is checked within
SLIP_TOL of V*; without slip the smallest action gap is > 1, and the default
tol (1e-4 of the value scale 100, i.e. 1e-2) means exactly optimal.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from conftest import grid_dense, oracle_mfpt, oracle_policy_value, oracle_q, oracle_vi

import mfpt_jax as mj
from mfpt_jax.agents import _random, mfpt_planner
from mfpt_jax.agents.config import ALGORITHMS
from mfpt_jax.agents.model import LearnedModel, learned_mdp

MAP_2D = """
S..#.
.#...
...#.
.#..G
"""
BUDGET = 60_000  # iterations; every run below converges well within it
EVERY = 250
SLIP_TOL = 0.25  # absolute
SCALE = 100.0  # max |V*| of these worlds (the goal reward): tol is relative to it


@functools.cache
def world(name):
    if name == "2d":
        env = mj.GridWorld.from_ascii(MAP_2D)
    elif name == "3d_slip":
        env = mj.GridWorld.random((3, 3, 3), obstacle_density=0.2, seed=1, slip=0.1)
    elif name == "2d_slip":
        env = mj.GridWorld.from_ascii(MAP_2D, slip=0.1)
    elif name == "3d":
        env = mj.GridWorld.random((3, 3, 3), obstacle_density=0.2, seed=1)
    else:
        raise KeyError(name)
    mdp = env.to_mdp(gamma=0.95)
    goal_cell = env.cells[env.goal]
    dense = grid_dense(env.free, goal_cell, env.slip, 100.0, -1.0)
    return env, mdp, dense


def keys(n=2, seed=0):
    return jax.random.split(jax.random.key(seed), n)


def tol_of(name):
    """Absolute optimality tolerance of a world."""
    return SLIP_TOL if "slip" in name else mj.AgentConfig().tol * SCALE


def config(alg, name):
    sampling = "uniform" if name.startswith("3d") else "episodic"
    return mj.AgentConfig(
        algorithm=alg,
        sampling=sampling,
        plan_every=5,
        planning_steps=3,
        tol=tol_of(name) / SCALE,
    )


@functools.cache
def batch_run(alg, name):
    env, mdp, _ = world(name)
    return mj.train_batch(
        keys(),
        mdp,
        config(alg, name),
        start=env.start,
        target=env.goal,
        max_iterations=BUDGET,
        eval_every=EVERY,
    )


def assert_optimal(q, name, tol):
    """The greedy policy of q is optimal on every state that can reach the goal,
    by NumPy value iteration and an exact NumPy policy evaluation."""
    _, mdp, (P, R, terminal) = world(name)
    gamma = float(mdp.gamma)
    v_star = oracle_vi(P, R, terminal, gamma)
    policy = np.asarray(q).argmax(1)
    v = oracle_policy_value(P, R, terminal, gamma, policy)
    reach = v_star > -1 / (1 - gamma) + 1e-6  # cells that can reach the goal
    assert reach.sum() > 5
    assert np.max((v_star - v)[reach]) <= tol


# -- convergence to the optimal policy ----------------------------------------------


# the 3D slippery world for Dyna-Q in `make test` (another test reuses its run),
# for the other learners in the slow set
@pytest.mark.parametrize(
    "name, alg",
    [("2d", alg) for alg in ALGORITHMS]
    + [
        pytest.param("3d_slip", alg, marks=() if alg == "dyna_q" else pytest.mark.slow)
        for alg in ALGORITHMS
    ],
)
def test_each_algorithm_reaches_the_optimal_policy(alg, name):
    res = batch_run(alg, name)
    assert res.converged.tolist() == [True, True]
    assert np.all(res.iterations_to_optimal < BUDGET)
    assert np.all(res.iterations_to_optimal == res.iterations)
    assert np.all(res.iterations_to_optimal % EVERY == 0)
    for i in range(2):
        assert_optimal(res.q[i], name, tol=tol_of(name))
        # The curve ends at the point where it stopped, with a gap within tol.
        n = int((res.curve_iterations[i] >= 0).sum())
        assert int(res.curve_iterations[i, n - 1]) == int(res.iterations[i])
        assert float(res.curve_gap[i, n - 1]) <= tol_of(name)
        assert np.all(np.isfinite(res.q[i]))
    model_based = alg != "q_learning"
    assert (res.model is not None) == model_based
    if alg in ("dyna_q", "mfpt_dyna", "mfpt_q", "prioritized_sweeping"):
        assert np.all(res.backups > 0)
    if alg in ("mfpt_q", "mfpt_dyna"):
        assert np.all(res.plans > 0)
    else:
        assert np.all(res.plans == 0)
    if name == "3d_slip":  # uniform sampling: every iteration is a one-step trial
        np.testing.assert_array_equal(res.trials, res.iterations)


@pytest.mark.slow
@pytest.mark.parametrize("alg", ALGORITHMS)
@pytest.mark.parametrize("name", ["2d_slip"])  # "3d" (no slip) passes too, ~30 s more
def test_each_algorithm_reaches_the_optimal_policy_in_the_other_worlds(alg, name):
    res = batch_run(alg, name)
    assert res.converged.tolist() == [True, True]
    for i in range(2):
        assert_optimal(res.q[i], name, tol=tol_of(name))


def test_model_based_agents_need_fewer_samples_than_q_learning_here():
    q = batch_run("q_learning", "2d").iterations_to_optimal
    for alg in ("dyna_q", "mfpt_q", "mfpt_dyna", "prioritized_sweeping"):
        assert np.all(batch_run(alg, "2d").iterations_to_optimal < q.max())


def test_q_learning_approaches_q_star_on_a_tiny_deterministic_mdp():
    # 0 -> 1 -> 2 (terminal) with a detour action; rewards differ per action.
    P = np.zeros((3, 2, 3))
    P[0, 0, 1] = P[0, 1, 0] = 1.0
    P[1, 0, 2] = P[1, 1, 0] = 1.0
    P[2, :, 2] = 1.0
    R = np.zeros((3, 2, 3))
    R[0, 0, 1], R[0, 1, 0], R[1, 0, 2], R[1, 1, 0] = -1.0, -0.5, 10.0, 2.0
    terminal = np.array([False, False, True])
    gamma = 0.9
    mdp = mj.TabularMDP.from_dense(P, R, terminal=terminal, gamma=gamma)
    cfg = mj.AgentConfig(
        sampling="uniform", alpha=optax.constant_schedule(0.5), epsilon=1.0
    )
    res = mj.train(jax.random.key(3), mdp, cfg, max_iterations=4000, eval_every=None)
    q_star = oracle_q(P, R, terminal, gamma, oracle_vi(P, R, terminal, gamma))
    np.testing.assert_allclose(np.asarray(res.q), q_star, atol=1e-9)
    assert int(res.iterations) == 4000 and not bool(res.converged)


# -- equalities between configurations and runs -------------------------------------


def test_dyna_with_zero_planning_steps_equals_q_learning_bitwise():
    env, mdp, _ = world("2d")
    ref = batch_run("q_learning", "2d")
    cfg = config("dyna_q", "2d").replace(planning_steps=0)
    res = mj.train_batch(
        keys(),
        mdp,
        cfg,
        start=env.start,
        target=env.goal,
        max_iterations=BUDGET,
        eval_every=EVERY,
    )
    np.testing.assert_array_equal(np.asarray(res.q), np.asarray(ref.q))
    for f in ("iterations", "trials", "curve_gap", "curve_iterations", "converged"):
        np.testing.assert_array_equal(getattr(res, f), getattr(ref, f))
    assert int(res.backups.sum()) == 0


def test_batch_rows_equal_single_runs_and_keys_matter():
    env, mdp, _ = world("2d")
    res = batch_run("mfpt_dyna", "2d")
    for i, k in enumerate(keys()):
        one = mj.train(
            k,
            mdp,
            config("mfpt_dyna", "2d"),
            start=env.start,
            target=env.goal,
            max_iterations=BUDGET,
            eval_every=EVERY,
        )
        for f in one._fields:
            a, b = getattr(one, f), getattr(res, f)
            if f == "model":
                np.testing.assert_array_equal(a.counts, b.counts[i])
                np.testing.assert_array_equal(a.reward_sum, b.reward_sum[i])
            else:
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b[i]))
    # Different keys, different runs; the same keys again, the same runs.
    assert not np.array_equal(np.asarray(res.q[0]), np.asarray(res.q[1]))
    again = mj.train_batch(
        keys(),
        mdp,
        config("mfpt_dyna", "2d"),
        start=env.start,
        target=env.goal,
        max_iterations=BUDGET,
        eval_every=EVERY,
    )
    np.testing.assert_array_equal(np.asarray(again.q), np.asarray(res.q))


def test_an_unevaluated_rerun_follows_the_same_trajectory_and_times():
    env, mdp, _ = world("2d")
    res = batch_run("q_learning", "2d")
    n = int(res.iterations_to_optimal[0])
    cfg = config("q_learning", "2d")
    kw = dict(start=env.start, target=env.goal, eval_every=None)
    again = mj.train(keys()[0], mdp, cfg, max_iterations=n, **kw)
    assert int(again.iterations) == n and not bool(again.converged)
    np.testing.assert_array_equal(np.asarray(again.q), np.asarray(res.q[0]))
    assert int(again.trials) == int(res.trials[0])
    # A different max_iterations reuses the compiled program and stops exactly.
    short = mj.train(keys()[0], mdp, cfg, max_iterations=n // 3 + 7, **kw)
    assert int(short.iterations) == n // 3 + 7
    seconds = mj.time_train(
        keys()[0], mdp, cfg, start=env.start, target=env.goal, iterations=n, repeats=1
    )
    assert 0 < seconds < 60


# -- the learned model ---------------------------------------------------------------


def test_learned_probabilities_converge_to_the_true_ones():
    env, mdp, (P, R, terminal) = world("3d_slip")
    # tol is a traced leaf: an unreachable one runs the whole budget with the
    # program compiled for the convergence test.
    cfg = config("dyna_q", "3d_slip").replace(tol=1e-12)
    res = mj.train_batch(
        keys(),
        mdp,
        cfg,
        start=env.start,
        target=env.goal,
        max_iterations=BUDGET,
        eval_every=EVERY,
    )
    assert int(res.iterations[0]) == BUDGET
    model = LearnedModel(res.model.counts[0], res.model.reward_sum[0])
    assert int(model.counts.sum()) == BUDGET
    est = learned_mdp(model, mdp)
    P_hat, R_hat = (np.asarray(x) for x in est.to_dense())
    n = np.asarray(model.counts).sum(-1)  # [S, A]
    tried = n > 0
    assert tried[~terminal].all()
    # Law of large numbers: |p_hat - p| <= 5 sd + 1/n on every tried pair, and
    # the error shrinks like 1/sqrt(n).
    sd = np.sqrt(P * (1 - P) / np.maximum(n, 1)[..., None])
    err = np.abs(P_hat - P)
    bound = 5 * sd + 1.0 / np.maximum(n, 1)[..., None]
    assert np.all(err[tried] <= bound[tried])
    heavy = n >= 1000
    assert heavy.sum() > 10 and err[heavy].max() < 0.04
    light = tried & (n < 300)
    assert err[heavy].max() < err[light].max()
    # Rewards are deterministic per successor here: learned exactly where seen.
    seen = (P_hat > 0) & tried[..., None]
    np.testing.assert_allclose(R_hat[seen], R[seen], atol=1e-9)
    # Untried pairs (terminal rows) are a self-loop with reward 0.
    for s, a in zip(*np.nonzero(~tried), strict=True):
        assert P_hat[s, a, s] == 1.0 and R_hat[s, a, s] == 0.0


def test_the_learned_model_reads_only_the_support():
    _, mdp, _ = world("3d_slip")
    res = batch_run("dyna_q", "3d_slip")
    model = LearnedModel(res.model.counts[0], res.model.reward_sum[0])
    rng = np.random.default_rng(0)
    junk = rng.random(mdp.prob.shape)
    fake = mdp._replace(
        prob=jnp.asarray(junk / junk.sum(-1, keepdims=True)),
        reward=jnp.asarray(rng.normal(size=mdp.reward.shape)),
    )
    a, b = learned_mdp(model, mdp), learned_mdp(model, fake)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_mfpt_of_a_mostly_untried_model_is_finite_on_the_tried_path_and_never_nan():
    env, mdp, _ = world("2d")
    S, A, K = mdp.next_state.shape
    succ = np.asarray(mdp.next_state[..., 0])
    # Try only the moves of one shortest path to the goal (BFS on the grid).
    dist = np.full(S, -1)
    dist[env.goal] = 0
    frontier, d = {env.goal}, 0
    while frontier:
        d += 1
        new = {s for s in range(S) if dist[s] < 0 and frontier & set(succ[s])}
        dist[list(new)] = d
        frontier = new
    counts = np.zeros((S, A, K), np.int32)
    path, s = [], env.start
    while s != env.goal:
        a = next(a for a in range(A) if dist[succ[s, a]] == dist[s] - 1)
        counts[s, a, 0] = 3
        path.append(s)
        s = succ[s, a]
    model = LearnedModel(jnp.asarray(counts), jnp.asarray(-3.0 * counts))
    q = jnp.zeros((S, A), mdp.dtype)
    target = jnp.arange(S) == env.goal
    mu = np.asarray(mfpt_planner.mfpt_of_model(q, model, mdp, target, method="dense"))
    assert not np.any(np.isnan(mu))
    # Independent: the learned chain is the tried path (others stay in place).
    Pc = np.zeros((S, S))
    for s in range(S):
        a = int(np.argmax(counts[s, :, 0] > 0))
        Pc[s, succ[s, a] if counts[s, a, 0] else s] = 1.0
    np.testing.assert_allclose(mu, oracle_mfpt(Pc, np.asarray(target)))
    assert np.all(np.isfinite(mu[path]))
    assert np.all(np.isinf(np.delete(mu, path + [env.goal])))
    np.testing.assert_array_equal(mu[path], dist[path])


# -- counter-based random words ------------------------------------------------------


def test_random_words_are_uniform_and_do_not_depend_on_blocking():
    kp = _random.run_key(jax.random.key(0))
    w = _random.words(kp, jnp.array(10, jnp.uint32), 20_000, (0, 3))
    again = _random.words(kp, jnp.array(5010, jnp.uint32), 8, (0, 3))
    np.testing.assert_array_equal(np.asarray(w[5000:5008]), np.asarray(again))
    n = 7
    draws = np.asarray(_random.below(w.ravel(), n))
    assert draws.min() == 0 and draws.max() == n - 1
    freq = np.bincount(draws, minlength=n) / draws.size
    assert np.max(np.abs(freq - 1 / n)) < 5 * np.sqrt(1 / n / draws.size)
    u = np.asarray(_random.unit(w.ravel()))
    assert 0 <= u.min() and u.max() < 1 and abs(u.mean() - 0.5) < 0.01
    # below() is floor(w * n / 2^32), exactly, for large n too (NumPy in 64 bits).
    big = 1_234_567
    ref = (np.asarray(w.ravel(), np.uint64) * big) >> np.uint64(32)
    np.testing.assert_array_equal(np.asarray(_random.below(w.ravel(), big)), ref)


# -- validation ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "kw, exc, match",
    [
        (dict(algorithm="sarsa"), ValueError, "algorithm"),
        (dict(sampling="random"), ValueError, "sampling"),
        (dict(alpha=0.0), ValueError, "alpha"),
        (dict(alpha=1.5), ValueError, "alpha"),
        (dict(alpha="fast"), TypeError, "alpha"),
        (dict(epsilon=-0.1), ValueError, "epsilon"),
        (dict(planning_steps=-1), ValueError, "planning_steps"),
        (dict(planning_steps=2.0), TypeError, "planning_steps"),
        (dict(plan_every=0), ValueError, "plan_every"),
        (dict(mfpt_every=0), ValueError, "mfpt_every"),
        (dict(sweeps_per_plan=0), ValueError, "sweeps_per_plan"),
        (dict(max_trial_steps=0), ValueError, "max_trial_steps"),
        (dict(start_mode="goal"), ValueError, "start_mode"),
        (dict(tol=0.0), ValueError, "tol"),
        (dict(dq_tol=-1.0), ValueError, "dq_tol"),
        (dict(q_init=float("nan")), ValueError, "q_init"),
        (dict(ps_threshold=-1e-3), ValueError, "ps_threshold"),
        (dict(mfpt_method="lu"), ValueError, "mfpt_method"),
    ],
)
def test_config_validation_names_the_field(kw, exc, match):
    with pytest.raises(exc, match=match):
        mj.AgentConfig(**kw)


def test_config_is_hashable_and_has_the_authors_defaults():
    cfg = mj.AgentConfig(algorithm="mfpt_dyna")
    assert hash(cfg) == hash(mj.AgentConfig(algorithm="mfpt_dyna"))
    assert (cfg.alpha, cfg.epsilon, cfg.planning_steps) == (0.1, 0.5, 10)
    assert (cfg.plan_every, cfg.mfpt_every, cfg.sweeps_per_plan) == (100, 1, 2)
    assert (cfg.max_trial_steps, cfg.start_mode, cfg.sampling) == (
        50,
        "random",
        "episodic",
    )


def test_train_validates_its_arguments():
    env, mdp, _ = world("2d")
    cfg = mj.AgentConfig()
    k = jax.random.key(0)
    with pytest.raises(ValueError, match="start"):
        mj.train(k, mdp, cfg.replace(start_mode="start"), max_iterations=10)
    with pytest.raises(ValueError, match="start"):
        mj.train(k, mdp, cfg, start=mdp.num_states, max_iterations=10)
    with pytest.raises(ValueError, match="max_iterations"):
        mj.train(k, mdp, cfg, max_iterations=-1)
    with pytest.raises(TypeError, match="max_iterations"):
        mj.train(k, mdp, cfg, max_iterations=10.0)
    with pytest.raises(ValueError, match="eval_every"):
        mj.train(k, mdp, cfg, max_iterations=10, eval_every=0)
    with pytest.raises(ValueError, match="target"):
        mj.train(k, mdp, cfg, target=mdp.num_states, max_iterations=10)
    with pytest.raises(ValueError, match="v_star"):
        mj.train(k, mdp, cfg, max_iterations=10, v_star=jnp.zeros(3))
    with pytest.raises(TypeError, match="cfg"):
        mj.train(k, mdp, {"algorithm": "q_learning"}, max_iterations=10)
    with pytest.raises(ValueError, match="vmap_size"):
        mj.train_batch(keys(), mdp, cfg, max_iterations=10, vmap_size=0)


def test_fast_cpu_loops_edits_xla_flags_only_before_the_backend_starts(monkeypatch):
    from mfpt_jax.agents import cpu

    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    jnp.zeros(1).block_until_ready()  # the backend is running in this process
    with pytest.warns(RuntimeWarning, match="already started"):
        assert cpu.fast_cpu_loops() is False
    monkeypatch.setattr(cpu, "_backend_started", lambda: False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_extra_options=a=1 --xla_dump_to=/x")
    assert cpu.fast_cpu_loops(123) is True
    assert cpu.os.environ["XLA_FLAGS"] == (
        "--xla_backend_extra_options=a=1,"
        "xla_cpu_small_while_loop_byte_threshold=123 --xla_dump_to=/x"
    )
    assert cpu.fast_cpu_loops() is True  # already present: left as it is
    with pytest.raises(ValueError, match="byte_threshold"):
        cpu.fast_cpu_loops(-1)
