"""Learner results one can trust: random greedy ties, a tolerance relative to the
task's value scale, a warning for unreachable targets, and the sweep-order
ablation of MFPT-VI plans. Oracles: exact frequencies of stratified uniforms,
linearity of Q-learning in the rewards, and plain NumPy on the learned model.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import oracle_mfpt

import mfpt_jax as mj
from mfpt_jax.agents import _random, mfpt_planner, policy
from mfpt_jax.agents.model import LearnedModel, learned_mdp
from mfpt_jax.agents.table import Layout

MAP = """
S..#.
.#...
...#.
.#..G
"""


def stratified(n):
    """n uniforms in [0, 1), one in each of n equal cells: frequencies are then
    exact up to one count per outcome."""
    return (jnp.arange(n, dtype=jnp.float32) + 0.5) / n


# -- ties ---------------------------------------------------------------------------


@pytest.mark.parametrize("eps", [0.0, 0.3, 1.0])
def test_epsilon_greedy_breaks_ties_uniformly_and_explores_uniformly(eps):
    q = jnp.array([0.0, 1.0, 1.0, -2.0, 1.0])
    n = 30_000
    acts = jax.jit(jax.vmap(lambda u: policy.epsilon_greedy(q, eps, u)))(stratified(n))
    counts = np.bincount(np.asarray(acts), minlength=5)
    expected = np.full(5, eps / 5) + (1 - eps) * np.array([0, 1, 1, 0, 1]) / 3
    np.testing.assert_allclose(counts / n, expected, atol=3 / n)


def numpy_tie_pick(q, u, allowed):
    """The documented tie-break: the floor(u * n)-th (clipped) of the n allowed
    maxima of q, 0 when nothing is allowed."""
    acts = [a for a in range(len(q)) if allowed[a]]
    if not acts:
        return 0
    best = max(q[a] for a in acts)
    ties = [a for a in acts if q[a] == best]
    j = int(np.floor(np.float32(u) * np.float32(len(ties))))
    return ties[min(j, len(ties) - 1)]


@pytest.mark.parametrize("n", [1, 2, 5, 9, 10, 11, 17, 32, 33, 40])
def test_random_argmax_picks_the_documented_tie_at_every_row_length(n):
    """Rows of up to 10 entries use one select table, up to 32 a byte table,
    longer ones a rank matrix: all must give the formula's choice."""
    rng = np.random.default_rng(n)
    q = rng.integers(0, 3, (400, n)).astype(np.float32)
    q[rng.random(q.shape) < 0.1] = -np.inf
    allowed = rng.random(q.shape) < 0.7
    u = rng.random(400).astype(np.float32)
    u[:20] = np.float32(1 - 2**-24)  # u * n rounds up to n
    u[20:40] = 0.0
    got = policy.random_argmax(jnp.asarray(q), jnp.asarray(u))
    want = [numpy_tie_pick(q[i], u[i], np.ones(n, bool)) for i in range(400)]
    np.testing.assert_array_equal(np.asarray(got), want)
    got = policy.random_argmax(jnp.asarray(q), jnp.asarray(u), jnp.asarray(allowed))
    want = [numpy_tie_pick(q[i], u[i], allowed[i]) for i in range(400)]
    np.testing.assert_array_equal(np.asarray(got), want)


@pytest.mark.parametrize("n", [4, 9, 12, 40])
def test_epsilon_greedy_follows_its_formula_on_ties_and_exploration(n):
    rng = np.random.default_rng(100 + n)
    q = rng.integers(0, 2, (500, n)).astype(np.float32)
    u = rng.random(500).astype(np.float32)
    eps = np.float32(0.3)
    got = jax.jit(jax.vmap(lambda qi, ui: policy.epsilon_greedy(qi, eps, ui)))(
        jnp.asarray(q), jnp.asarray(u)
    )
    want = []
    for qi, ui in zip(q, u, strict=True):
        if ui < eps:
            want.append(min(int(np.floor(ui / eps * np.float32(n))), n - 1))
        else:
            v = (ui - eps) / (np.float32(1) - eps)
            want.append(numpy_tie_pick(qi, v, np.ones(n, bool)))
    np.testing.assert_array_equal(np.asarray(got), want)


def test_nth_bit_finds_the_jth_set_bit():
    rng = np.random.default_rng(7)
    for n in (3, 10, 20, 32):
        masks = rng.integers(1, 2**n, 300, dtype=np.uint64).astype(np.uint32)
        ones = [[i for i in range(n) if int(m) >> i & 1] for m in masks]
        j = np.array([rng.integers(len(o)) for o in ones], np.int32)
        got = policy.nth_bit(jnp.asarray(masks), jnp.asarray(j), n)
        np.testing.assert_array_equal(
            np.asarray(got), [o[k] for o, k in zip(ones, j, strict=True)]
        )
    assert int(policy.nth_bit(jnp.uint32(0), 0, 9)) == 0


def test_the_evaluated_policy_is_the_lowest_index_argmax():
    q = jnp.array([[0.0, 1.0, 1.0], [2.0, 2.0, 2.0]])
    assert policy.greedy_policy(q).tolist() == [1, 0]


def test_the_plans_greedy_policy_breaks_ties_among_tried_actions_at_random():
    q = jnp.array([[1.0, 1.0, 1.0, 5.0]])  # action 3 untried: never chosen
    tried = jnp.array([[True, True, True, False]])
    n = 9_000
    u = stratified(n)
    acts = jax.vmap(lambda ui: mfpt_planner.model_greedy(q, tried, ui[None])[0])(u)
    counts = np.bincount(np.asarray(acts), minlength=4)
    np.testing.assert_allclose(counts / n, [1 / 3, 1 / 3, 1 / 3, 0], atol=2 / n)
    # Without uniforms: lowest index among the tried maxima.
    assert int(mfpt_planner.model_greedy(q, tried)[0]) == 0


def test_a_zero_initialised_agent_on_a_zero_reward_task_does_not_repeat_one_action():
    """With lowest-index ties every greedy step of a zero Q table would be action
    0 (N): into the top wall forever. With random ties the walk leaves."""
    env = mj.GridWorld.from_ascii(MAP, goal_reward=1.0, step_reward=0.0)
    mdp = env.to_mdp(gamma=0.95)
    cfg = mj.AgentConfig(epsilon=0.0, start_mode="start", max_trial_steps=10_000)
    res = mj.train(
        jax.random.key(0),
        mdp,
        cfg,
        start=env.start,
        target=env.goal,
        max_iterations=5_000,
        eval_every=None,
    )
    assert int(res.trials) >= 2  # the first trial reached the goal


# -- relative tolerance -------------------------------------------------------------


@functools.cache
def scaled_run(scale, alg="q_learning"):
    env = mj.GridWorld.from_ascii(
        MAP, goal_reward=100.0 * scale, step_reward=-1.0 * scale
    )
    mdp = env.to_mdp(gamma=0.95)
    return mdp, mj.train(
        jax.random.key(3),
        mdp,
        mj.AgentConfig(algorithm=alg),
        start=env.start,
        target=env.goal,
        max_iterations=200_000,
        eval_every=250,
    )


def test_iterations_to_optimal_do_not_depend_on_the_reward_scale():
    """Q-learning from q_init = 0 is linear in the rewards, so greedy policies,
    and with a relative tolerance the iterations to optimal, are the same."""
    _, base = scaled_run(1.0)
    assert bool(base.converged)
    for scale in (1e-3, 1e3, 1e13):
        _, res = scaled_run(scale)
        assert bool(res.converged), scale
        assert int(res.iterations_to_optimal) == int(base.iterations_to_optimal)
        np.testing.assert_array_equal(
            np.argmax(res.q, -1), np.argmax(base.q, -1), err_msg=str(scale)
        )
        np.testing.assert_allclose(res.q, scale * base.q, rtol=1e-9, atol=0)


def test_a_small_reward_scale_does_not_declare_a_suboptimal_policy_optimal():
    mdp, res = scaled_run(1e-3)
    v_star = np.asarray(mj.optimal_values(mdp))
    v = np.asarray(mj.policy_evaluation(mdp, jnp.argmax(res.q, -1)))
    live = ~np.asarray(mdp.terminal)
    scale = np.max(np.abs(v_star[live]))
    assert np.max(v_star[live] - v[live]) <= mj.AgentConfig().tol * scale


# -- unreachable targets ------------------------------------------------------------


def test_training_towards_an_unreachable_target_warns_before_it_starts():
    env = mj.GridWorld.from_ascii("S.#.\n..#G\n")
    mdp = env.to_mdp(gamma=0.9)
    cfg = mj.AgentConfig(sampling="episodic", start_mode="start")
    with pytest.warns(mj.UnreachableTargetWarning, match="start"):
        mj.train(
            jax.random.key(0),
            mdp,
            cfg,
            start=env.start,
            target=env.goal,
            max_iterations=10,
            eval_every=None,
        )
    with pytest.warns(mj.UnreachableTargetWarning):
        mj.train_batch(
            jax.random.split(jax.random.key(0), 2),
            mdp,
            cfg,
            start=env.start,
            target=env.goal,
            max_iterations=10,
            eval_every=None,
        )


def test_a_reachable_target_gives_no_warning(recwarn):
    env = mj.GridWorld.from_ascii(MAP)
    mj.train(
        jax.random.key(0),
        env.to_mdp(gamma=0.9),
        mj.AgentConfig(),
        start=env.start,
        target=env.goal,
        max_iterations=10,
        eval_every=None,
    )
    assert not [w for w in recwarn if w.category is mj.UnreachableTargetWarning]


# -- plan orders --------------------------------------------------------------------


@functools.cache
def learned(seed=0):
    """A partly tried learned model on a slippery grid's support, and a Q table."""
    env = mj.GridWorld.from_ascii(MAP, slip=0.2)
    mdp = env.to_mdp(gamma=0.9)
    rng = np.random.default_rng(seed)
    S, A, K = mdp.next_state.shape
    counts = rng.integers(0, 3, size=(S, A, K)) * (np.asarray(mdp.prob) > 0)
    counts[rng.random((S, A)) < 0.4] = 0  # untried pairs
    rsum = counts * rng.normal(size=(S, A, K))
    model = LearnedModel(jnp.asarray(counts, jnp.int32), jnp.asarray(rsum))
    q = jnp.asarray(rng.integers(-3, 1, size=(S, A)).astype(float))  # many ties
    target = jnp.arange(S) == env.goal
    return mdp, model, q, target


def test_plan_orders_mfpt_reverse_index_and_random():
    mdp, model, q, target = learned()
    S = mdp.num_states
    kp = _random.run_key(jax.random.key(1))
    words = _random.plan_words(kp, 0, 0, S)

    def order(name, w=words):
        return np.asarray(
            mfpt_planner.plan_order(
                q, model, mdp, target, w, order=name, method="dense"
            )
        )

    # "mfpt": increasing MFPT (inf last, ties by index) of the learned chain under
    # the greedy policy over tried actions, with the plan's random ties.
    u = _random.unit(words[:, 0])
    pi = np.asarray(mfpt_planner.model_greedy(q, model.counts.sum(-1) > 0, u))
    lm = learned_mdp(model, mdp)
    P = np.zeros((S, S))
    for s in range(S):
        for k in range(lm.next_state.shape[-1]):
            P[s, int(lm.next_state[s, pi[s], k])] += float(lm.prob[s, pi[s], k])
    mu = oracle_mfpt(P, np.asarray(target))
    np.testing.assert_array_equal(order("mfpt"), np.argsort(mu, kind="stable"))
    np.testing.assert_array_equal(order("reverse"), order("mfpt")[::-1])
    np.testing.assert_array_equal(order("index"), np.arange(S))
    r1 = order("random")
    r2 = order("random", _random.plan_words(kp, 1, 0, S))
    np.testing.assert_array_equal(np.sort(r1), np.arange(S))
    assert not np.array_equal(r1, r2)


def numpy_learned_vi(model, mdp, tol=1e-12):
    """Optimal Q of the learned model over tried pairs (NumPy VI)."""
    n = np.asarray(model.counts, float)
    tot = n.sum(-1, keepdims=True)
    p = n / np.maximum(tot, 1)
    r = np.asarray(model.reward_sum) / np.maximum(n, 1)
    tried = tot[..., 0] > 0
    ns, term, g = np.asarray(mdp.next_state), np.asarray(mdp.terminal), float(mdp.gamma)
    v = np.zeros(ns.shape[0])
    for _ in range(100_000):
        qn = np.sum(p * (r + g * v[ns]), -1)
        vn = np.where(term, 0.0, np.where(tried, qn, -np.inf).max(-1))
        vn = np.where(np.isfinite(vn), vn, 0.0)
        if np.max(np.abs(vn - v)) < tol:
            break
        v = vn
    return v, tried


def test_the_literal_algorithm_1_plan_sweeps_until_v_settles():
    mdp, model, _, target = learned()
    S, A, K = mdp.next_state.shape
    v_ref, tried = numpy_learned_vi(model, mdp)
    # Untried actions start far below: V is then the max over tried pairs.
    q0 = jnp.where(jnp.asarray(tried), 0.0, -1e6)
    lay = Layout(K=K, model=True, prio=False)
    tab = jnp.zeros((S, A, lay.C)).at[..., 0].set(q0)
    tab = tab.at[..., lay.n0 : lay.n0 + K].set(model.counts.astype(tab.dtype))
    tab = tab.at[..., lay.r0 : lay.r0 + K].set(model.reward_sum)
    kp = _random.run_key(jax.random.key(2))
    plan_tol = 1e-8
    tab, _, backups = mfpt_planner.mfpt_plan(
        tab,
        lay,
        jnp.arange(S, dtype=jnp.int32),
        True,
        mdp,
        target,
        lambda i: _random.plan_words(kp, 0, i, S),
        method="dense",
        sweeps=10_000,
        plan_tol=plan_tol,
    )
    v = np.where(np.asarray(mdp.terminal), 0.0, np.asarray(tab[..., 0]).max(-1))
    live = np.asarray(tried).any(-1) & ~np.asarray(mdp.terminal)
    gamma = float(mdp.gamma)
    np.testing.assert_allclose(v[live], v_ref[live], atol=10 * plan_tol / (1 - gamma))
    n_tried = int((np.asarray(tried) & ~np.asarray(mdp.terminal)[:, None]).sum())
    assert int(backups) % n_tried == 0 and int(backups) // n_tried > 2


@pytest.mark.parametrize("order", ["index", "random", "reverse"])
def test_every_plan_order_learns_the_optimal_policy(order):
    env = mj.GridWorld.from_ascii(MAP)
    mdp = env.to_mdp(gamma=0.95)
    res = mj.train(
        jax.random.key(0),
        mdp,
        mj.AgentConfig(algorithm="mfpt_q", plan_every=5, plan_order=order),
        start=env.start,
        target=env.goal,
        max_iterations=60_000,
        eval_every=250,
    )
    assert bool(res.converged) and int(res.plans) > 0


def test_the_literal_algorithm_1_protocol_plans_every_iteration_and_converges():
    env = mj.GridWorld.from_ascii(MAP)
    mdp = env.to_mdp(gamma=0.95)
    cfg = mj.AgentConfig.algorithm1("mfpt_q", plan_tol=1e-6)
    assert (cfg.sampling, cfg.plan_every) == ("uniform", 1)
    res = mj.train(
        jax.random.key(0),
        mdp,
        cfg,
        start=env.start,
        target=env.goal,
        max_iterations=20_000,
        eval_every=50,
    )
    assert bool(res.converged)
    assert int(res.plans) == int(res.iterations)
    with pytest.raises(ValueError, match="algorithm"):
        mj.AgentConfig.algorithm1("q_learning")


@pytest.mark.parametrize(
    "kw, match",
    [(dict(plan_order="bfs"), "plan_order"), (dict(plan_tol=-1.0), "plan_tol")],
)
def test_new_plan_options_are_validated(kw, match):
    with pytest.raises(ValueError, match=match):
        mj.AgentConfig(**kw)


def test_a_budget_beyond_the_int32_counters_is_refused_before_compiling():
    env = mj.GridWorld.from_ascii(MAP)
    with pytest.raises(ValueError, match="max_iterations"):
        mj.train(
            jax.random.key(0),
            env.to_mdp(gamma=0.9),
            mj.AgentConfig(),
            start=env.start,
            target=env.goal,
            max_iterations=2**31,
        )


def test_the_old_solver_method_name_is_a_deprecated_alias():
    with pytest.warns(DeprecationWarning, match="block_gs"):
        cfg = mj.AgentConfig(mfpt_method="iterative")
    assert cfg.mfpt_method == "block_gs"
    with pytest.warns(DeprecationWarning, match="jacobi"):
        assert mj.AgentConfig(eval_method="iterative").eval_method == "jacobi"
    with pytest.raises(ValueError, match="eval_method"):
        mj.AgentConfig(eval_method="block_gs")


def test_a_float32_model_past_the_exact_integer_range_is_refused_for_learning():
    """Successor indices live in the packed world table in the model's float
    dtype; float32 is exact for integers only up to 2**24."""
    S = 2**24 + 1
    mdp = mj.TabularMDP(
        next_state=jnp.zeros((S, 1, 1), jnp.int32),
        prob=jnp.ones((S, 1, 1), jnp.float32),
        reward=jnp.zeros((S, 1, 1), jnp.float32),
        terminal=jnp.zeros(S, bool).at[0].set(True),
        gamma=jnp.asarray(0.9, jnp.float32),
    )
    with pytest.raises(ValueError, match="2\\*\\*24"):
        mj.train(jax.random.key(0), mdp, mj.AgentConfig(), max_iterations=10)
