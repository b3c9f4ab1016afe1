"""Dtype policy: the depth rule of mfpt_jax.precision, tested on both sides against
an analytic oracle (on an open grid without slip, an action is optimal iff it
moves one Chebyshev step closer to the goal)."""

import collections
import math
import warnings

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mfpt_jax as mj
from mfpt_jax import precision


def strip(depth, slip=0.0, **kw):
    """An open 3 x (depth + 1) map, goal in the middle of the right end: the
    deepest state is `depth` king moves from the goal."""
    free = np.ones((3, depth + 1), bool)
    return mj.GridWorld.from_array(free, (0, 0), (1, depth), slip=slip, **kw)


def levels(world):
    return np.abs(world.cells - np.array(world.cell_of(world.goal))).max(1)


def first_wrong_level(world, policy):
    """Smallest depth whose action does not advance (None if all advance)."""
    d = levels(world)
    nxt = world.successors()[np.arange(world.num_states), np.asarray(policy)]
    bad = (d[nxt] != d - 1) & (d > 0)
    return int(d[bad].min()) if bad.any() else None


def to_mdp(world, gamma, dtype):
    """(model, PrecisionWarnings raised while building it)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mdp = world.to_mdp(gamma, dtype)
    return mdp, [
        w for w in caught if issubclass(w.category, precision.PrecisionWarning)
    ]


@pytest.mark.parametrize("gamma, slip", [(0.9, 0.0), (0.9, 0.1)])
def test_float32_inside_the_rule_is_optimal_and_silent(gamma, slip):
    limit = precision.max_reliable_depth(gamma, dtype="float32", slip=slip)
    world = strip(limit, slip)
    mdp, warned = to_mdp(world, gamma, jnp.float32)
    assert not warned
    sol = mj.value_iteration(mdp, tol=1e-9)
    assert first_wrong_level(world, sol.policy) is None


@pytest.mark.parametrize("gamma, slip", [(0.9, 0.0), (0.9, 0.1)])
def test_float32_beyond_the_rule_warns_and_is_really_wrong(gamma, slip):
    world = strip(200, slip)
    mdp, warned = to_mdp(world, gamma, jnp.float32)
    assert len(warned) == 1 and "float32" in str(warned[0].message)
    sol = mj.value_iteration(mdp, tol=1e-9)
    wrong = first_wrong_level(world, sol.policy)
    limit = precision.max_reliable_depth(gamma, dtype="float32", slip=slip)
    assert wrong is not None and limit < wrong <= 200


def test_float64_resolves_the_same_deep_map_without_warning():
    world = strip(200)
    mdp, warned = to_mdp(world, 0.9, jnp.float64)
    assert not warned
    sol = mj.value_iteration(mdp, tol=1e-13)
    assert first_wrong_level(world, sol.policy) is None


@pytest.mark.parametrize("tol", [1e-6, 1e-4])
def test_the_solver_tolerance_limits_depth_in_float64_too(tol):
    # Stopping at sweep change tol leaves |V - V*| <= tol gamma / (1 - gamma).
    limit = precision.max_reliable_depth(0.9, dtype="float64", tol=tol)
    inside = strip(limit)
    sol = mj.value_iteration(inside.to_mdp(0.9, jnp.float64), tol=tol)
    assert first_wrong_level(inside, sol.policy) is None
    deep = strip(200)
    sol = mj.value_iteration(deep.to_mdp(0.9, jnp.float64), tol=tol)
    assert limit < first_wrong_level(deep, sol.policy) <= 200


def test_the_rule_matches_a_scan_of_its_inequality_without_slip():
    # margin(d) = gamma^(d-1) (|c| + (1-gamma) R) >= KAPPA eps (|V_inf| + |R - V_inf|
    # gamma^(d-2)), checked depth by depth against the closed-form solution.
    d = np.arange(2, 10**5, dtype=float)
    for gamma in (0.9, 0.95, 0.99):
        for dtype in (np.float32, np.float64):
            eps = np.finfo(dtype).eps
            v_inf = -1 / (1 - gamma)
            margin = gamma ** (d - 1) * (1 + (1 - gamma) * 100)
            scale = abs(v_inf) + abs(100 - v_inf) * gamma ** (d - 2)
            want = int(d[margin >= precision.KAPPA * eps * scale].max())
            assert abs(precision.max_reliable_depth(gamma, dtype=dtype) - want) <= 1


def test_precision_grows_with_gamma_and_shrinks_with_slip_and_fewer_bits():
    f = precision.max_reliable_depth
    assert f(0.9) < f(0.95) < f(0.99)
    assert f(0.99, slip=0.5) < f(0.99, slip=0.1) < f(0.99)
    assert (
        f(0.99, dtype="float16") < f(0.99, dtype="float32") < f(0.99, dtype="float64")
    )
    assert f(0.9, goal_reward=1.0, step_reward=0.0) == float("inf")  # no offset
    assert f(1.0, dtype="float32") > 10**6  # undiscounted: offset grows linearly


def test_float16_models_are_refused_naming_the_supported_dtypes():
    # the rule gives float16 only ~60 levels at gamma 0.9: not for planning
    assert precision.max_reliable_depth(0.9, dtype="float16") < 80
    with pytest.raises(TypeError, match="float32, float64"):
        strip(80).to_mdp(gamma=0.9, dtype=jnp.float16)


def _bfs_depths(world):
    """Independent BFS on the cell graph from the goal (predecessor search)."""
    succ = world.successors()
    preds = collections.defaultdict(set)
    for s in range(world.num_states):
        for t in succ[s]:
            if t != s:
                preds[int(t)].add(s)
    depth = {world.goal: 0}
    todo = collections.deque([world.goal])
    while todo:
        t = todo.popleft()
        for s in preds[t]:
            if s not in depth:
                depth[s] = depth[t] + 1
                todo.append(s)
    return depth


@pytest.mark.parametrize("shape, seed", [((12, 15), 0), ((9, 9), 4), ((4, 5, 6), 1)])
def test_goal_depths_match_an_independent_breadth_first_search(shape, seed):
    world = mj.GridWorld.random(shape, 0.3, seed=seed)
    want = _bfs_depths(world)
    got = precision.goal_depths(world.successors(), world.goal)
    assert {s: int(d) for s, d in enumerate(got) if d >= 0} == want
    deepest = precision.grid_goal_depth(
        world.free, world.cell_of(world.goal), world.moves
    )
    assert deepest == max(want.values())


def test_check_mdp_on_a_hand_built_corridor():
    # 0 <- 1 <- ... <- n-1: action 0 moves left, action 1 stays; entering 0 pays 100.
    n = 200
    ns = np.stack([np.maximum(np.arange(n) - 1, 0), np.arange(n)], 1)[..., None]
    reward = np.where(ns == 0, 100.0, -1.0)
    terminal = np.arange(n) == 0
    args = (ns, np.ones_like(reward), reward, terminal, 0.9)
    with pytest.warns(precision.PrecisionWarning, match="check_mdp"):
        assert not precision.check_mdp(
            mj.TabularMDP.from_successors(*args, jnp.float32)
        )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert precision.check_mdp(mj.TabularMDP.from_successors(*args, jnp.float64))
        short = (ns[:100], np.ones((100, 2, 1)), reward[:100], terminal[:100], 0.9)
        assert precision.check_mdp(mj.TabularMDP.from_successors(*short, jnp.float32))


def test_toy_text_models_are_within_float32_reach():
    gym = pytest.importorskip("gymnasium")
    env = gym.make("FrozenLake-v1", map_name="8x8")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mj.TabularMDP.from_gymnasium(env, 0.99, dtype=jnp.float32)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    st.floats(1e-6, 1.0),
    st.floats(0.0, 1.0),
    st.floats(-1e6, 1e6),
    st.floats(-1e6, 1e6),
    st.sampled_from(["float16", "bfloat16", "float32", "float64"]),
    st.sampled_from([2, 3]),
    st.one_of(st.none(), st.floats(1e-15, 1e3)),
)
def test_the_rule_is_total_and_monotone_in_precision(
    gamma, slip, R, c, dtype, ndim, tol
):
    f = precision.max_reliable_depth
    kw = dict(goal_reward=R, step_reward=c, slip=slip, ndim=ndim, tol=tol)
    d = f(gamma, dtype=dtype, **kw)
    assert d == math.inf or (isinstance(d, int) and d >= 1)
    assert f(gamma, dtype="float64", **kw) >= f(gamma, dtype="float32", **kw) >= 1
