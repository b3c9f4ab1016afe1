"""Bad input fails loudly, names the parameter, and fails before anything is traced."""

import jax.numpy as jnp
import numpy as np
import pytest

import mfpt_jax as mj
from mfpt_jax import mdp as mdp_module
from mfpt_jax.solvers import mfpt as mfpt_module
from mfpt_jax.solvers import vi

GOOD_MAP = "S..\n.#.\n..G"


@pytest.fixture(autouse=True)
def no_tracing(monkeypatch):
    """Replace every jitted entry point: validation must fail before reaching one."""

    def traced(*args, **kwargs):
        raise AssertionError("reached the jitted core before validation failed")

    for module, name in [
        (vi, "_value_iteration"),
        (vi, "_gauss_seidel"),
        (vi, "_prioritized_vi"),
        (vi, "_mfpt_vi"),
        (mfpt_module, "_mfpt"),
        (mdp_module, "_policy_evaluation"),
    ]:
        monkeypatch.setattr(module, name, traced)


@pytest.fixture(scope="module")
def env():
    return mj.GridWorld.from_ascii(GOOD_MAP)


@pytest.fixture(scope="module")
def mdp(env):
    return env.to_mdp(gamma=0.9)


# ----------------------------------------------------------------------------------
# maps


@pytest.mark.parametrize(
    "text,match",
    [
        ("S...\n....", "exactly one goal 'G', found 0"),
        ("S.G\n..G", "exactly one goal 'G', found 2"),
        ("S.S\n..G", "exactly one start 'S', found 2"),
        ("...\n..G", "exactly one start 'S', found 0"),
        ("S...\n..G", "ragged rows"),
        ("S.\n.G\n\n..\n.", "ragged rows"),
        ("S.\n.G\n\n..", "every layer must have 2 rows"),
        ("S.x\n..G", "unknown characters"),
        ("S. .G", "unknown characters"),
        ("", "text must contain a map"),
        ("\n  \n", "text must contain a map"),
    ],
)
def test_bad_ascii_maps_raise_value_errors_naming_the_problem(text, match):
    with pytest.raises(ValueError, match=match):
        mj.GridWorld.from_ascii(text)


def test_a_map_that_is_not_a_string_is_a_type_error():
    with pytest.raises(TypeError, match="text must be a str"):
        mj.GridWorld.from_ascii(["S.G"])


@pytest.mark.parametrize(
    "start,goal,match",
    [
        ((1, 1), (2, 2), "start cell \\(1, 1\\) is an obstacle"),
        ((0, 0), (1, 1), "goal cell \\(1, 1\\) is an obstacle"),
        ((3, 0), (2, 2), "start must be a cell inside the grid"),
        ((0, -1), (2, 2), "start must be a cell inside the grid"),
        ((0, 0, 0), (2, 2), "start must be a cell inside the grid"),
        (0, (2, 2), "start must be a cell inside the grid"),
        ((2, 2), (2, 2), "start and goal must differ"),
    ],
)
def test_from_array_rejects_bad_start_and_goal_cells(start, goal, match):
    free = np.ones((3, 3), bool)
    free[1, 1] = False
    with pytest.raises(ValueError, match=match):
        mj.GridWorld.from_array(free, start, goal)


def test_from_array_rejects_a_non_bool_or_badly_shaped_map():
    with pytest.raises(TypeError, match="free must be a bool array"):
        mj.GridWorld.from_array(np.ones((3, 3)), (0, 0), (2, 2))
    with pytest.raises(ValueError, match="free must be a non-empty 2D"):
        mj.GridWorld.from_array(np.ones(5, bool), (0,), (4,))
    with pytest.raises(ValueError, match="free must be a non-empty 2D"):
        mj.GridWorld.from_array(np.ones((0, 3), bool), (0, 0), (0, 2))


@pytest.mark.parametrize("slip", [-0.1, 1.01, float("nan"), float("inf")])
def test_slip_outside_zero_one_is_rejected(slip):
    with pytest.raises(ValueError, match="slip must lie in \\[0, 1\\]"):
        mj.GridWorld.from_ascii(GOOD_MAP, slip=slip)


def test_non_numeric_slip_and_rewards_are_type_errors():
    with pytest.raises(TypeError, match="slip must be a real number"):
        mj.GridWorld.from_ascii(GOOD_MAP, slip="0.1")
    with pytest.raises(TypeError, match="goal_reward must be a real number"):
        mj.GridWorld.from_ascii(GOOD_MAP, goal_reward=None)
    with pytest.raises(ValueError, match="step_reward must be finite"):
        mj.GridWorld.from_ascii(GOOD_MAP, step_reward=float("-inf"))


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"shape": (5,)}, "shape must be 2 or 3 positive ints"),
        ({"shape": (2, 2, 2, 2)}, "shape must be 2 or 3 positive ints"),
        ({"shape": (0, 5)}, "shape must be 2 or 3 positive ints"),
        ({"shape": (2.0, 5)}, "shape must be 2 or 3 positive ints"),
        ({"shape": (1, 1)}, "shape must have at least 2 cells"),
        ({"shape": (5, 5), "obstacle_density": 1.0}, "obstacle_density must lie in"),
        ({"shape": (5, 5), "obstacle_density": -0.1}, "obstacle_density must lie in"),
        ({"shape": (5, 5), "max_tries": 0}, "max_tries must be an int >= 1"),
        ({"shape": (5, 5), "start": (5, 0)}, "start"),
        ({"shape": (5, 5), "slip": 2.0}, "slip must lie in"),
    ],
)
def test_random_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mj.GridWorld.random(**kwargs)


def test_a_random_map_that_cannot_connect_start_and_goal_is_a_value_error():
    # a 1-wide corridor with 60 % obstacles: practically never connected
    with pytest.raises(ValueError, match="no map out of max_tries=5 .* connects"):
        mj.GridWorld.random((1, 30), obstacle_density=0.6, seed=0, max_tries=5)


@pytest.mark.parametrize("gamma", [0.0, -0.5, 1.0001, float("nan")])
def test_gamma_outside_zero_one_is_rejected_by_grids_and_models(env, gamma):
    with pytest.raises(ValueError, match="gamma must lie in \\(0, 1\\]"):
        env.to_mdp(gamma=gamma)
    P = np.ones((2, 1, 2)) / 2
    with pytest.raises(ValueError, match="gamma must lie in \\(0, 1\\]"):
        mj.TabularMDP.from_dense(P, np.zeros((2, 1)), gamma=gamma)


def test_non_numeric_gamma_is_a_type_error():
    with pytest.raises(TypeError, match="gamma must be a real scalar"):
        mj.TabularMDP.from_dense(np.ones((2, 1, 2)) / 2, np.zeros((2, 1)), gamma="0.9")
    with pytest.raises(TypeError, match="gamma must be a real scalar"):
        mj.TabularMDP.from_dense(
            np.ones((2, 1, 2)) / 2, np.zeros((2, 1)), gamma=[0.9, 0.9]
        )


def test_cell_helpers_reject_cells_and_states_outside_the_map(env):
    with pytest.raises(ValueError, match="cell \\(1, 1\\) is an obstacle"):
        env.state_of((1, 1))
    with pytest.raises(ValueError, match="cell must lie inside the grid"):
        env.state_of((-1, 0))
    with pytest.raises(ValueError, match="cell must lie inside the grid"):
        env.state_of((0, 0, 0))
    with pytest.raises(ValueError, match="state must lie in \\[0, 8\\)"):
        env.cell_of(8)
    with pytest.raises(ValueError, match="state must lie in \\[0, 8\\)"):
        env.cell_of(-1)
    with pytest.raises(TypeError, match="state must be an int"):
        env.cell_of(1.0)


# ----------------------------------------------------------------------------------
# models


def good_dense():
    P = np.zeros((3, 2, 3))
    P[:, :, 0] = 0.5
    P[:, :, 2] = 0.5
    return P, np.zeros((3, 2))


@pytest.mark.parametrize(
    "edit,match",
    [
        (lambda P: P.__setitem__((0, 0, 0), -0.5), "P must be nonnegative"),
        (lambda P: P.__setitem__((1, 1, 1), np.nan), "P must be finite"),
        (lambda P: P.__setitem__((2, 1, 1), 0.1), "P must sum to 1 .* \\(2, 1\\)"),
        (lambda P: P.__setitem__((0, 1, 0), 0.49), "P must sum to 1"),
    ],
)
def test_bad_probabilities_are_rejected(edit, match):
    P, R = good_dense()
    edit(P)
    with pytest.raises(ValueError, match=match):
        mj.TabularMDP.from_dense(P, R)


def test_probabilities_within_rounding_of_one_are_accepted():
    P, R = good_dense()
    P[0, 0, 0] += 1e-12
    mj.TabularMDP.from_dense(P, R)


@pytest.mark.parametrize(
    "P,R,terminal,match",
    [
        (
            np.ones((3, 2, 4)) / 4,
            np.zeros((3, 2)),
            None,
            "P must have shape \\[S, A, S\\]",
        ),
        (
            np.ones((3, 3)) / 3,
            np.zeros((3, 3)),
            None,
            "P must have shape \\[S, A, S\\]",
        ),
        (None, np.zeros((3, 3)), None, "R must have shape"),
        (None, np.zeros((3, 2, 2)), None, "R must have shape"),
        (None, np.full((3, 2), np.nan), None, "R must be finite"),
        (None, None, np.zeros(4, bool), "terminal must have shape"),
    ],
)
def test_mismatched_shapes_are_rejected_by_from_dense(P, R, terminal, match):
    P0, R0 = good_dense()
    P = P0 if P is None else P
    R = R0 if R is None else R
    with pytest.raises(ValueError, match=match):
        mj.TabularMDP.from_dense(P, R, terminal=terminal)


def test_wrong_types_in_models_are_type_errors():
    P, R = good_dense()
    with pytest.raises(TypeError, match="P must hold real numbers"):
        mj.TabularMDP.from_dense(P.astype(complex), R)
    with pytest.raises(TypeError, match="R must hold real numbers"):
        mj.TabularMDP.from_dense(P, np.full((3, 2), "a"))
    with pytest.raises(TypeError, match="terminal must be a boolean mask"):
        mj.TabularMDP.from_dense(P, R, terminal=np.array([0, 2, 0]))
    with pytest.raises(TypeError, match="dtype must be one of float32, float64"):
        mj.TabularMDP.from_dense(P, R, dtype=jnp.int32)


def test_bad_successor_lists_are_rejected():
    nxt = np.zeros((3, 2, 2), np.int32)
    prob = np.full((3, 2, 2), 0.5)
    rew = np.zeros((3, 2))
    with pytest.raises(ValueError, match="next_state entries must lie in \\[0, 3\\)"):
        mj.TabularMDP.from_successors(nxt + 3, prob, rew)
    with pytest.raises(ValueError, match="next_state entries must lie in \\[0, 3\\)"):
        mj.TabularMDP.from_successors(nxt - 1, prob, rew)
    with pytest.raises(TypeError, match="next_state must hold integers"):
        mj.TabularMDP.from_successors(nxt.astype(float), prob, rew)
    with pytest.raises(ValueError, match="next_state must have shape \\[S, A, K\\]"):
        mj.TabularMDP.from_successors(nxt[0], prob[0], rew)
    with pytest.raises(ValueError, match="prob must have the shape of next_state"):
        mj.TabularMDP.from_successors(nxt, prob[:, :, :1], rew)
    with pytest.raises(ValueError, match="prob must sum to 1"):
        mj.TabularMDP.from_successors(nxt, prob * 0.9, rew)
    with pytest.raises(ValueError, match="reward must have shape"):
        mj.TabularMDP.from_successors(nxt, prob, np.zeros((3, 1)))


# ----------------------------------------------------------------------------------
# solvers


SOLVERS = {
    "value_iteration": lambda m, **kw: mj.value_iteration(m, **kw),
    "gauss_seidel": lambda m, **kw: mj.gauss_seidel(m, **kw),
    "prioritized_vi": lambda m, **kw: mj.prioritized_vi(m, **kw),
    "mfpt_vi": lambda m, **kw: mj.mfpt_vi(m, 7, **kw),
}


@pytest.mark.parametrize("solver", sorted(SOLVERS))
def test_solvers_reject_bad_arguments_before_tracing(mdp, solver):
    fn = SOLVERS[solver]
    with pytest.raises(ValueError, match="tol must lie in \\(0, inf\\)"):
        fn(mdp, tol=0.0)
    with pytest.raises(ValueError, match="tol must lie in \\(0, inf\\)"):
        fn(mdp, tol=float("nan"))
    with pytest.raises(TypeError, match="tol must be a real number"):
        fn(mdp, tol="small")
    with pytest.raises(ValueError, match="max_sweeps must be an int >= 1"):
        fn(mdp, max_sweeps=0)
    with pytest.raises(TypeError, match="max_sweeps must be an int"):
        fn(mdp, max_sweeps=2.5)
    with pytest.raises(ValueError, match="v0 must have shape \\(8,\\)"):
        fn(mdp, v0=jnp.zeros(7))
    with pytest.raises(TypeError, match="mdp must be a TabularMDP"):
        fn(mdp._asdict())


@pytest.mark.parametrize(
    "field,value,error,match",
    [
        ("prob", jnp.ones((8, 9, 2)), ValueError, "mdp.prob must have shape"),
        ("reward", jnp.ones((8, 1, 1)), ValueError, "mdp.reward must have shape"),
        ("terminal", jnp.zeros(7, bool), ValueError, "mdp.terminal must have shape"),
        ("terminal", jnp.zeros(8, jnp.int32), TypeError, "mdp.terminal must be a bool"),
        ("next_state", jnp.zeros((8, 9), jnp.int32), ValueError, "mdp.next_state"),
        ("next_state", jnp.zeros((8, 9, 1)), TypeError, "mdp.next_state must hold int"),
        ("gamma", jnp.array(1.5), ValueError, "gamma must lie in \\(0, 1\\]"),
        ("gamma", jnp.array([0.9]), ValueError, "mdp.gamma must be a scalar"),
    ],
)
def test_hand_built_models_with_mismatched_fields_are_rejected(
    mdp, field, value, error, match
):
    bad = mdp._replace(**{field: value})
    for fn in (*SOLVERS.values(), lambda m: mj.mfpt(m, jnp.zeros(8, jnp.int32), 7)):
        with pytest.raises(error, match=match):
            fn(bad)


def test_gauss_seidel_rejects_bad_orders(mdp):
    with pytest.raises(ValueError, match="order entries must lie in \\[0, 8\\)"):
        mj.gauss_seidel(mdp, order=jnp.array([0, 8]))
    with pytest.raises(ValueError, match="order must be a 1-D int array"):
        mj.gauss_seidel(mdp, order=jnp.array([0.0, 1.0]))
    with pytest.raises(ValueError, match="order must be a 1-D int array"):
        mj.gauss_seidel(mdp, order=jnp.zeros((2, 2), jnp.int32))


def test_mfpt_vi_rejects_bad_targets_and_options(mdp):
    with pytest.raises(ValueError, match="target must be a state index in \\[0, 8\\)"):
        mj.mfpt_vi(mdp, 8)
    with pytest.raises(ValueError, match="mfpt_every must be an int >= 1"):
        mj.mfpt_vi(mdp, 7, mfpt_every=0)
    with pytest.raises(ValueError, match="mfpt_method must be one of"):
        mj.mfpt_vi(mdp, 7, mfpt_method="lu")
    with pytest.raises(ValueError, match="mfpt_tol must lie in"):
        mj.mfpt_vi(mdp, 7, mfpt_tol=-1.0)


def test_mfpt_rejects_bad_policies_targets_and_options(mdp):
    pol = jnp.zeros(8, jnp.int32)
    with pytest.raises(ValueError, match="policy must be an int array of shape"):
        mj.mfpt(mdp, jnp.zeros(7, jnp.int32), 7)
    with pytest.raises(ValueError, match="policy must be an int array of shape"):
        mj.mfpt(mdp, jnp.zeros(8), 7)
    with pytest.raises(ValueError, match="policy entries must lie in \\[0, 9\\)"):
        mj.mfpt(mdp, pol.at[3].set(9), 7)
    with pytest.raises(ValueError, match="target must be a state index in \\[0, 8\\)"):
        mj.mfpt(mdp, pol, -1)
    with pytest.raises(ValueError, match="target mask must contain at least one"):
        mj.mfpt(mdp, pol, jnp.zeros(8, bool))
    with pytest.raises(ValueError, match="target must be a state index or a bool mask"):
        mj.mfpt(mdp, pol, jnp.zeros(7, bool))
    with pytest.raises(TypeError, match="target must be"):
        mj.mfpt(mdp, pol, True)
    with pytest.raises(TypeError, match="target must be an int state index"):
        mj.mfpt(mdp, pol, jnp.array(7.0))
    with pytest.raises(ValueError, match="method must be one of"):
        mj.mfpt(mdp, pol, 7, method="cg")
    with pytest.raises(ValueError, match="max_iters must be an int >= 1"):
        mj.mfpt(mdp, pol, 7, max_iters=0)
    with pytest.raises(ValueError, match="tol must lie in"):
        mj.mfpt(mdp, pol, 7, tol=0.0)


def test_policy_evaluation_rejects_bad_policies_and_methods(mdp):
    with pytest.raises(ValueError, match="policy must be an int array of shape"):
        mj.policy_evaluation(mdp, jnp.zeros(3, jnp.int32))
    with pytest.raises(ValueError, match="policy entries must lie in \\[0, 9\\)"):
        mj.policy_evaluation(mdp, jnp.full(8, -1, jnp.int32))
    with pytest.raises(ValueError, match="method must be one of"):
        mj.policy_evaluation(mdp, jnp.zeros(8, jnp.int32), method="lu")


# ----------------------------------------------------------------------------------
# dtypes and counters


@pytest.mark.parametrize("dtype", ["float16", jnp.bfloat16, np.int32, "complex64", "x"])
def test_unsupported_dtypes_are_type_errors_naming_the_supported_ones(env, dtype):
    P = np.ones((2, 1, 2)) / 2
    for build in (
        lambda: mj.TabularMDP.from_dense(P, np.zeros((2, 1)), dtype=dtype),
        lambda: mj.TabularMDP.from_successors(
            np.zeros((2, 1, 1), int), np.ones((2, 1, 1)), np.zeros((2, 1)), dtype=dtype
        ),
        lambda: env.to_mdp(dtype=dtype),
    ):
        with pytest.raises(TypeError, match="dtype must be one of float32, float64"):
            build()


def test_a_float16_model_without_a_dtype_is_built_in_the_default_float():
    P = np.ones((2, 1, 2), np.float16) / 2
    mdp = mj.TabularMDP.from_dense(P, np.zeros((2, 1), np.float16))
    assert mdp.dtype == jnp.zeros(()).dtype


def test_float64_without_x64_warns_how_to_enable_it():
    import subprocess
    import sys

    code = (
        "import warnings, numpy as np, mfpt_jax as mj\n"
        "from mfpt_jax.precision import X64Warning\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    m = mj.TabularMDP.from_dense(np.ones((2, 1, 2)) / 2, np.zeros((2, 1)),"
        " dtype='float64')\n"
        "    g = mj.GridWorld.from_ascii('SG').to_mdp(dtype=np.float64)\n"
        "print(m.dtype, g.dtype, sum(issubclass(x.category, X64Warning) for x in w),"
        " str([x.message for x in w if issubclass(x.category, X64Warning)][0]))\n"
    )
    env = {**__import__("os").environ, "JAX_ENABLE_X64": "0"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("float32 float32 2 ")
    assert "JAX_ENABLE_X64=1" in out.stdout and "jax_enable_x64" in out.stdout


@pytest.mark.parametrize(
    "x,err",
    [(2**31, ValueError), (-1, ValueError), (1.0, TypeError), (True, TypeError)],
)
def test_iteration_counts_beyond_int32_are_rejected(x, err):
    from mfpt_jax import _checks

    with pytest.raises(err, match="max_iterations"):
        _checks.max_iterations(x)
    assert _checks.max_iterations(2**31 - 1) == 2**31 - 1


def test_mfpt_and_policy_evaluation_take_the_new_method_names(mdp, monkeypatch):
    seen = []
    monkeypatch.setattr(mfpt_module, "_mfpt", lambda *a, **k: seen.append(k["method"]))
    monkeypatch.setattr(
        mdp_module, "_policy_evaluation", lambda *a, **k: seen.append(k["method"])
    )
    pi = np.zeros(mdp.num_states, np.int32)
    mj.mfpt(mdp, pi, 7, method="block_gs")
    mj.mfpt(mdp, pi, 7, method="jacobi")
    mj.policy_evaluation(mdp, pi, method="jacobi")
    with pytest.warns(DeprecationWarning, match='use method="block_gs"'):
        mj.mfpt(mdp, pi, 7, method="iterative")
    with pytest.warns(DeprecationWarning, match='use method="jacobi"'):
        mj.policy_evaluation(mdp, pi, method="iterative")
    assert seen == ["block_gs", "jacobi", "jacobi", "block_gs", "jacobi"]
    with pytest.raises(ValueError, match="method must be one of"):
        mj.policy_evaluation(mdp, pi, method="block_gs")
