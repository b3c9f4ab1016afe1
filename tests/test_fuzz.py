"""Fuzzing the parsers and constructors, and reproducibility across processes.

Bad input of any kind must end in a ValueError or TypeError whose message names
the problem, fast; never another exception, a hang, or a model that yields NaN.
"""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import mfpt_jax as mj

FUZZ = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def outcome(f, *args, **kwargs):
    """Calls f; returns its result, or the ValueError/TypeError it raised. Any
    other exception fails the test."""
    try:
        return f(*args, **kwargs)
    except (ValueError, TypeError) as e:
        assert str(e), "the error must say what is wrong"
        return e


def is_error(x):
    return isinstance(x, ValueError | TypeError)


def assert_finite_model(mdp):
    for name in ("prob", "reward", "gamma"):
        assert np.isfinite(np.asarray(getattr(mdp, name))).all(), name
    assert mdp.num_states >= 1 and mdp.num_actions >= 1 and mdp.num_successors >= 1


# Scalars of every kind a user might pass by mistake.
weird_scalars = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**70), 2**70),
    st.booleans(),
    st.none(),
    st.text(max_size=4),
    st.complex_numbers(max_magnitude=10),
    st.lists(st.floats(-2, 2), max_size=2),
    st.sampled_from([np.float32(0.5), np.int64(3), np.array(0.5), object(), b"1"]),
)


# -- the ASCII parser ---------------------------------------------------------------

map_chars = st.sampled_from(list("#.SG") * 6 + list(" \n\n\t\r\x00é€sg0"))


@st.composite
def mutated_maps(draw):
    """A valid 2D or 3D map with a few random edits."""
    rows, cols = draw(st.integers(1, 5)), draw(st.integers(2, 6))
    layers = draw(st.integers(1, 3))
    grid = [[["."] * cols for _ in range(rows)] for _ in range(layers)]
    grid[0][0][0] = "S"
    grid[-1][-1][-1] = "G"
    text = "\n\n".join("\n".join("".join(r) for r in layer) for layer in grid)
    chars = list(text)
    for _ in range(draw(st.integers(0, 3))):
        i = draw(st.integers(0, len(chars) - 1))
        op = draw(st.sampled_from(["set", "insert", "delete"]))
        c = draw(map_chars)
        if op == "set":
            chars[i] = c
        elif op == "insert":
            chars.insert(i, c)
        elif len(chars) > 1:
            del chars[i]
    return "".join(chars)


def _check_parse(text):
    world = outcome(mj.GridWorld.from_ascii, text)
    if is_error(world):
        return world
    again = mj.GridWorld.from_ascii(world.to_ascii())
    assert np.array_equal(again.free, world.free)
    assert (again.start, again.goal) == (world.start, world.goal)
    assert_finite_model(world.to_mdp(0.9))
    return world


@FUZZ
@given(st.text(map_chars, max_size=40))
def test_random_text_parses_or_gets_a_value_error(text):
    _check_parse(text)


@FUZZ
@given(mutated_maps())
def test_mutated_maps_parse_or_get_a_value_error(text):
    _check_parse(text)


@FUZZ
@given(st.text(max_size=30))
def test_arbitrary_unicode_parses_or_gets_a_value_error(text):
    _check_parse(text)


@pytest.mark.parametrize("text", [None, b"S.G", ["S.G"], 5, 1.5, ("S", "G")])
def test_non_string_maps_get_a_type_error_naming_text(text):
    with pytest.raises(TypeError, match="text"):
        mj.GridWorld.from_ascii(text)


def test_a_large_map_parses_and_a_blank_one_is_refused():
    n = 400
    text = "S" + "." * (n - 1) + ("\n" + "." * n) * (n - 2) + "\n" + "." * (n - 1) + "G"
    world = mj.GridWorld.from_ascii(text)
    assert world.shape == (n, n) and world.num_states == n * n
    with pytest.raises(ValueError, match="empty"):
        mj.GridWorld.from_ascii("\n \n\t\n")


@FUZZ
@given(
    st.sampled_from(["slip", "goal_reward", "step_reward"]),
    weird_scalars,
    st.sampled_from([jnp.float32, jnp.float64]),
)
def test_weird_grid_parameters_get_errors_or_a_finite_model(name, value, dtype):
    world = outcome(mj.GridWorld.from_ascii, "S.#\n..G", **{name: value})
    if is_error(world):
        assert name in str(world)
        return
    mdp = outcome(world.to_mdp, 0.9, dtype)
    if is_error(mdp):
        assert "reward" in str(mdp)
        return
    assert_finite_model(mdp)
    assert not np.isnan(np.asarray(mj.value_iteration(mdp).values)).any()


# -- GridWorld.random and from_array -------------------------------------------------

weird_dims = st.one_of(st.integers(-3, 8), st.integers(10**5, 10**12), weird_scalars)


@FUZZ
@given(
    st.one_of(st.lists(weird_dims, max_size=4), weird_scalars),
    st.one_of(st.floats(-0.5, 0.8), weird_scalars),
    st.one_of(st.integers(-5, 2**40), weird_scalars),
)
def test_random_maps_with_weird_arguments_are_built_or_refused(shape, density, seed):
    world = outcome(mj.GridWorld.random, shape, density, seed, max_tries=5)
    if not is_error(world):
        assert world.connected() and world.num_states <= 8**3


@FUZZ
@given(
    st.sampled_from(
        [
            np.ones((3, 4), bool),
            np.ones((2, 2, 3), bool),
            np.ones((3, 4)),
            np.ones((3, 4), np.int8),
            np.ones((0, 4), bool),
            np.ones(5, bool),
            np.ones((1, 1, 1, 2), bool),
            np.array([["a", "b"]]),
            np.broadcast_to(True, (10**5, 10**5)),
            [[True, True, True]],
            [[True], [True, False]],
            None,
            "S.G",
        ]
    ),
    st.one_of(st.lists(weird_dims, max_size=4), weird_scalars),
    st.one_of(st.lists(weird_dims, max_size=4), weird_scalars),
)
def test_from_array_with_weird_arguments_is_built_or_refused(free, start, goal):
    world = outcome(mj.GridWorld.from_array, free, start, goal)
    if not is_error(world):
        assert world.free[world.cell_of(world.start)]
        assert world.start != world.goal


@pytest.mark.parametrize("shape", [(10**5, 10**5), (10**10, 2), (3000, 3000, 3000)])
def test_huge_grids_are_refused_before_allocating(shape):
    with pytest.raises(ValueError, match="cells"):
        mj.GridWorld.random(shape)
    with pytest.raises(ValueError, match="cells"):
        mj.GridWorld.from_array(
            np.broadcast_to(True, shape), (0,) * len(shape), (1,) * len(shape)
        )


# -- array constructors ---------------------------------------------------------------

S, A, K = 3, 2, 2


def _good():
    ns = np.zeros((S, A, K), np.int64)
    ns[..., 1] = np.arange(S)[:, None] % S
    ns[..., 0] = (np.arange(S)[:, None] + 1) % S
    prob = np.full((S, A, K), 0.5)
    reward = -np.ones((S, A, K))
    return ns, prob, reward


weird_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([-0.5, 1.5, 0.0, 1e300, -1e300, 1e30, 2.0**-1074]),
)
dtypes = st.sampled_from(
    [
        np.int8,
        np.int64,
        np.uint8,
        np.float16,
        np.float32,
        np.float64,
        np.complex64,
        np.bool_,
        object,
        str,
    ]
)


@FUZZ
@given(
    st.sampled_from(["next_state", "prob", "reward"]),
    st.lists(st.tuples(st.integers(0, S * A * K - 1), weird_values), max_size=3),
    st.one_of(st.none(), dtypes),
    st.sampled_from([None, jnp.float32, jnp.float64]),
)
def test_successor_lists_with_bad_entries_get_errors_or_a_finite_model(
    field, edits, cast, dtype
):
    arrays = dict(zip(("next_state", "prob", "reward"), _good(), strict=True))
    x = arrays[field].astype(float).ravel()
    for i, v in edits:
        x[i] = v
    x = x.reshape(S, A, K)
    if field == "next_state" and cast is None:
        cast = np.int64
    if cast is not None:
        with np.errstate(all="ignore"):
            x = np.asarray(x).astype(cast) if cast is not str else x.astype(str)
    arrays[field] = x
    mdp = outcome(mj.TabularMDP.from_successors, gamma=0.9, dtype=dtype, **arrays)
    if is_error(mdp):
        assert any(n in str(mdp) for n in ("next_state", "prob", "reward"))
        return
    assert_finite_model(mdp)
    sol = mj.value_iteration(mdp, tol=1e-6, max_sweeps=1000)
    assert not np.isnan(np.asarray(sol.values)).any()


shapes = st.lists(st.integers(0, 4), min_size=0, max_size=4).map(tuple)


@FUZZ
@given(shapes, shapes, shapes, dtypes)
def test_successor_lists_of_random_shapes_and_dtypes_get_errors(s1, s2, s3, dt):
    def make(shape):
        a = np.zeros(shape)
        return a.astype(dt) if dt is not str else a.astype(str)

    ns = np.zeros(s1, np.int64)
    mdp = outcome(mj.TabularMDP.from_successors, ns, make(s2), make(s3), gamma=0.9)
    if not is_error(mdp):
        assert_finite_model(mdp)


@FUZZ
@given(shapes, shapes, dtypes, weird_values)
def test_dense_models_of_random_shapes_dtypes_and_values_get_errors(s1, s2, dt, v):
    P = np.full(s1, v)
    with np.errstate(all="ignore"):
        P = P.astype(dt) if dt is not str else P.astype(str)
    mdp = outcome(mj.TabularMDP.from_dense, P, np.zeros(s2), gamma=0.5)
    if not is_error(mdp):
        assert_finite_model(mdp)


@pytest.mark.parametrize(
    "value",
    [
        None,
        "abc",
        [["a", "b"], ["c", "d"]],
        [[[0.5, 0.5], [1.0]]],  # ragged
        [[[None, 1.0]]],
        {"a": 1},
        object(),
        3 + 4j,
    ],
)
@pytest.mark.parametrize("field", ["next_state", "prob", "reward", "P", "R"])
def test_non_arrays_get_an_error_naming_the_parameter(field, value):
    ns, prob, reward = _good()
    if field in ("P", "R"):
        P = np.full((S, A, S), 1.0 / S)
        args = {"P": P, "R": np.zeros((S, A))} | {field: value}
        f = mj.TabularMDP.from_dense
    else:
        args = {"next_state": ns, "prob": prob, "reward": reward} | {field: value}
        f = mj.TabularMDP.from_successors
    with pytest.raises((ValueError, TypeError), match=field):
        f(**args, gamma=0.9)


@pytest.mark.parametrize(
    "name, kwargs",
    [
        ("terminal", dict(terminal=[0.5, 1.0, 0.0])),
        ("terminal", dict(terminal="abc")),
        ("terminal", dict(terminal=[True])),
        ("gamma", dict(gamma=1j)),
        ("gamma", dict(gamma=float("nan"))),
        ("gamma", dict(gamma="0.9")),
        ("gamma", dict(gamma=[0.9])),
        ("dtype", dict(dtype="no-such-dtype")),
        ("dtype", dict(dtype=np.int32)),
        ("dtype", dict(dtype="complex64")),
    ],
)
def test_bad_terminal_gamma_and_dtype_get_errors_naming_them(name, kwargs):
    ns, prob, reward = _good()
    kwargs = {"gamma": 0.9} | kwargs
    with pytest.raises((ValueError, TypeError), match=name):
        mj.TabularMDP.from_successors(ns, prob, reward, **kwargs)


@pytest.mark.parametrize("empty", [(0, A, K), (S, 0, K), (S, A, 0)])
def test_empty_models_are_refused(empty):
    with pytest.raises(ValueError, match="at least one"):
        mj.TabularMDP.from_successors(
            np.zeros(empty, int), np.ones(empty), np.zeros(empty)
        )
    if empty[2]:  # dense: (S, A, S)
        shape = (empty[0], empty[1], empty[0])
        with pytest.raises(ValueError, match="at least one"):
            mj.TabularMDP.from_dense(np.ones(shape), np.zeros(shape))


def test_huge_models_are_refused_before_any_pass_over_the_data():
    big = (10**4, 10**3, 10**3)  # 10^10 entries: broadcast views, no memory
    with pytest.raises(ValueError, match="entries"):
        mj.TabularMDP.from_successors(
            np.broadcast_to(np.int32(0), big),
            np.broadcast_to(1.0, big),
            np.broadcast_to(0.0, big),
        )
    dense = (10**5, 2, 10**5)
    with pytest.raises(ValueError, match="entries"):
        mj.TabularMDP.from_dense(np.broadcast_to(0.5, dense), np.zeros(dense[:2]))


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_rewards_too_large_for_finite_values_are_refused(dtype):
    ns, prob, reward = _good()
    limit = np.sqrt(np.finfo(dtype).max)
    mj.TabularMDP.from_successors(ns, prob, reward * limit / 2, dtype=dtype)
    with pytest.raises(ValueError, match="reward"):
        mj.TabularMDP.from_successors(ns, prob, reward * limit * 2, dtype=dtype)
    world = mj.GridWorld.from_ascii("S.G", goal_reward=float(limit) * 2)
    with pytest.raises(ValueError, match="reward"):
        world.to_mdp(0.9, dtype)


# -- the toy-text transition table -------------------------------------------------


def _table():
    return {
        0: {
            0: [(0.5, 1, -1.0, False), (0.5, 0, -1.0, False)],
            1: [(1.0, 2, 5.0, True)],
        },
        1: {0: [(1.0, 2, 1.0, True)], 1: [(1.0, 0, -1.0, False)]},
        2: {0: [(1.0, 2, 0.0, True)], 1: [(1.0, 2, 0.0, True)]},
    }


@FUZZ
@given(
    st.sampled_from(
        [
            (0,),
            (0, 0),
            (0, 0, 0),
            (0, 0, 0, 0),
            (0, 0, 0, 1),
            (0, 0, 0, 2),
            (0, 0, 0, 3),
            (1, 1, 0, 0),
            (2,),
        ]
    ),
    st.one_of(weird_scalars, weird_values, st.sampled_from([[], {}, [(1.0,)], "x"])),
)
def test_transition_tables_with_one_bad_field_get_errors_or_a_finite_model(path, value):
    pytest.importorskip("gymnasium")  # the optional extra; our adapter must import
    from mfpt_jax.envs import gymnasium as gym_mod

    P = _table()
    if len(path) == 4:  # a field of an outcome tuple
        s, a, i, f = path
        out = list(P[s][a][i])
        out[f] = value
        P[s][a][i] = tuple(out)
    else:
        node = P
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    mdp = outcome(gym_mod.from_transition_table, P, 0.9)
    if is_error(mdp):
        assert "P" in str(mdp) or "reward" in str(mdp)
        return
    assert_finite_model(mdp)
    assert not np.isnan(np.asarray(mj.value_iteration(mdp).values)).any()


# -- solver arguments ---------------------------------------------------------------


@pytest.fixture(scope="module")
def small_mdp():
    return mj.GridWorld.from_ascii("S.#\n..G", slip=0.2).to_mdp(0.9)


@FUZZ
@given(
    st.sampled_from(["tol", "max_sweeps", "v0"]),
    st.one_of(
        weird_scalars,
        st.lists(weird_values, min_size=4, max_size=4),
        st.lists(st.floats(-5, 5), min_size=5, max_size=5),
    ),
)
def test_solver_arguments_get_errors_or_finite_values(small_mdp, name, value):
    for solver in (mj.value_iteration, mj.gauss_seidel, mj.prioritized_vi):
        kwargs = {name: value}
        if name != "max_sweeps":
            kwargs["max_sweeps"] = 500
        sol = outcome(solver, small_mdp, **kwargs)
        if is_error(sol):
            assert name in str(sol)
        else:
            assert not np.isnan(np.asarray(sol.values)).any()
            assert np.isfinite(np.asarray(sol.values)).all()


@pytest.mark.parametrize(
    "name, value",
    [
        ("order", "ab"),
        ("order", [0.5, 1.0]),
        ("order", [7]),
        ("target", "a"),
        ("target", None),
        ("target", 2.5),
        ("target", [True]),
        ("target", np.zeros(5, bool)),
        ("target", 9),
        ("policy", None),
        ("policy", "abc"),
        ("policy", np.zeros(5)),
        ("policy", np.full(5, 99)),
    ],
)
def test_bad_orders_targets_and_policies_get_errors_naming_them(small_mdp, name, value):
    policy = np.zeros(5, np.int32)
    with pytest.raises((ValueError, TypeError), match=name):
        if name == "order":
            mj.gauss_seidel(small_mdp, order=value)
        elif name == "target":
            mj.mfpt(small_mdp, policy, value)
        else:
            mj.mfpt(small_mdp, value, 4)


# -- reproducibility -------------------------------------------------------------------

_RUN = """
import hashlib, json, jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import mfpt_jax as mj
world = mj.GridWorld.random((9, 11), 0.25, seed=5, slip=0.2)
mdp = world.to_mdp(0.95)
sols = [mj.value_iteration(mdp), mj.gauss_seidel(mdp)]
mu = mj.mfpt(mdp, sols[0].policy, world.goal)
h = hashlib.sha256(world.free.tobytes())
for x in [s.values for s in sols] + [s.policy for s in sols] + [mu]:
    h.update(np.asarray(x).tobytes())
print(json.dumps({"hash": h.hexdigest(), "sweeps": [int(s.sweeps) for s in sols]}))
"""


def test_solvers_give_bitwise_the_same_results_in_another_process():
    proc = subprocess.Popen(  # runs while this process computes its own
        [sys.executable, "-c", _RUN],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    here = {}
    exec(_RUN.replace("print(json.dumps(", "here.update(("), {"here": here})
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    there = json.loads(stdout.strip().splitlines()[-1])
    assert there == here


@pytest.mark.slow  # every solver compiled under vmap
def test_solvers_under_vmap_equal_a_loop_over_models():
    world = mj.GridWorld.random((5, 6), 0.2, seed=3, slip=0.1)
    base = world.to_mdp(0.9)
    gammas = jnp.array([0.5, 0.8, 0.95])
    batch = jax.tree.map(lambda x: jnp.stack([x] * 3), base)._replace(gamma=gammas)
    goal = jnp.arange(base.num_states) == world.goal
    vi = jax.vmap(lambda m: mj.value_iteration(m, tol=1e-10))(batch)
    mu = jax.vmap(lambda m, p: mj.mfpt(m, p, goal))(batch, vi.policy)
    # Same numbers up to the rounding of a batched vs. single LU solve.
    for i, g in enumerate(gammas):
        one = mj.value_iteration(base._replace(gamma=g), tol=1e-10)
        np.testing.assert_array_equal(np.asarray(vi.policy[i]), np.asarray(one.policy))
        np.testing.assert_allclose(vi.values[i], one.values, rtol=1e-13, atol=0)
        want = mj.mfpt(base, one.policy, world.goal)
        np.testing.assert_allclose(mu[i], want, rtol=1e-12, atol=0)


# -- learners: terminal sets and reproducibility ------------------------------------

_LEARN = """
import hashlib, json, jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import mfpt_jax as mj
from mfpt_jax.agents import AgentConfig, train, train_batch
n = 9  # corridor 0..8, both ends terminal; actions: left, right
ns = np.stack([np.maximum(np.arange(n) - 1, 0), np.minimum(np.arange(n) + 1, n - 1)], 1)
ends = (np.arange(n) == 0) | (np.arange(n) == n - 1)
reward = np.where(ends[ns], 10.0, -1.0)[..., None]
ns, one = ns[..., None], np.ones_like(reward)
mdp = mj.TabularMDP.from_successors(ns, one, reward, ends, 0.9)
cfg = AgentConfig(algorithm="q_learning", sampling="uniform")
keys = jax.random.split(jax.random.key(7), 2)
kw = dict(target=ends, max_iterations=2000, eval_every=100)
if BATCH:  # both seeds advanced together, as one vmapped loop
    res = train_batch(keys, mdp, cfg, vmap_size=2, **kw)
    qs = [np.asarray(res.q[i]) for i in range(2)]
    converged = [bool(c) for c in res.converged]
else:
    runs = [train(k, mdp, cfg, **kw) for k in keys]
    qs = [np.asarray(r.q) for r in runs]
    converged = [bool(r.converged) for r in runs]
h = hashlib.sha256(b"".join(q.tobytes() for q in qs)).hexdigest()
out = {"hash": h, "converged": converged, "q": [q.tolist() for q in qs]}
print(json.dumps(out))
"""


@pytest.mark.slow  # every learner, in a second process too
def test_learners_take_a_terminal_set_and_reproduce_across_processes_and_vmap():
    import mfpt_jax.agents  # noqa: F401  (a broken learner package fails here)

    # One seed at a time in another process; both seeds vmapped here: the same
    # keys must give bitwise the same Q.
    proc = subprocess.Popen(  # runs while this process computes its own
        [sys.executable, "-c", "BATCH = False\n" + _LEARN],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    here = {}
    code = "BATCH = True\n" + _LEARN.replace("print(json.dumps(", "here.update((")
    exec(code, {"here": here})
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    there = json.loads(stdout.strip().splitlines()[-1])
    assert there == here
    assert here["converged"] == [True, True]
    # Independent optimum: head for the nearer end (the middle state 4 is a tie).
    for q in map(np.asarray, here["q"]):
        greedy = q.argmax(1)
        np.testing.assert_array_equal(greedy[1:4], 0)
        np.testing.assert_array_equal(greedy[5:8], 1)
