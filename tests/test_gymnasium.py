"""Gymnasium adapters: toy-text tables in, GridWorld out."""

import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import mfpt_jax as mj  # noqa: E402
from mfpt_jax.envs import gymnasium as mg  # noqa: E402


def _make(name, **kw):
    """The newest registered version of a toy-text env (ids move between
    gymnasium releases, e.g. Taxi-v3 -> Taxi-v4)."""
    versions = sorted(
        (spec.version or 0, env_id)
        for env_id, spec in gym.registry.items()
        if spec.name == name and spec.namespace is None
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gym.make(versions[-1][1], **kw)


def _table_vi(P, gamma, tol=1e-14):
    """Independent VI on the raw table: Q = sum p (r + gamma (1 - done) V[s'])."""
    rows = [
        (s, a, p, s2, r, done) for s in P for a in P[s] for (p, s2, r, done) in P[s][a]
    ]
    s, a, p, s2, r, done = (np.array(c) for c in zip(*rows, strict=True))
    S, A = len(P), len(P[0])
    pair = s.astype(int) * A + a.astype(int)
    s2 = s2.astype(int)
    V = np.zeros(S)
    for _ in range(100_000):
        target = p * (r + gamma * (1.0 - done) * V[s2])
        Q = np.bincount(pair, target, S * A).reshape(S, A)
        new = Q.max(1)
        if np.max(np.abs(new - V)) <= tol:
            return new, Q
        V = new
    raise RuntimeError("table VI did not converge")


# `goal`: states no episode continues from (entered only by terminating steps);
# the table still lists moves out of CliffWalking's goal, which it never uses.
@pytest.mark.parametrize(
    "name, kw, gamma, goal",
    [
        ("FrozenLake", dict(map_name="8x8", is_slippery=True), 0.99, []),
        ("FrozenLake", dict(map_name="4x4", is_slippery=False), 0.9, []),
        ("CliffWalking", {}, 0.99, [47]),
        ("CliffWalking", {}, 1.0, [47]),
        ("Taxi", {}, 0.95, []),
    ],
)
def test_value_iteration_on_toy_text_envs_matches_a_solver_of_the_raw_table(
    name, kw, gamma, goal
):
    env = _make(name, **kw)
    mdp = mj.TabularMDP.from_gymnasium(env, gamma)
    sol = mj.value_iteration(mdp, tol=1e-13)
    V, Q = _table_vi(env.unwrapped.P, gamma)
    S = len(V)
    live = np.setdiff1d(np.arange(S), goal)
    assert bool(sol.converged)
    np.testing.assert_allclose(np.asarray(sol.values)[live], V[live], atol=1e-8)
    np.testing.assert_allclose(np.asarray(sol.q)[live], Q[live], atol=1e-8)
    np.testing.assert_array_equal(np.asarray(sol.values)[goal], 0.0)


def test_frozenlake_holes_and_goal_are_the_terminal_states():
    env = _make("FrozenLake", map_name="8x8", is_slippery=True)
    mdp = mg.from_gymnasium(env, 0.99)
    desc = np.asarray(env.unwrapped.desc).astype(str).ravel()
    assert mdp.num_states == 64
    np.testing.assert_array_equal(np.asarray(mdp.terminal), np.isin(desc, ["H", "G"]))


def test_cliffwalking_goal_is_the_only_terminal_state_although_its_rows_move():
    env = _make("CliffWalking")
    mdp = mg.from_gymnasium(env, 0.99)
    assert mdp.num_states == 48
    assert np.flatnonzero(np.asarray(mdp.terminal)).tolist() == [47]
    # Its own rows are kept as ordinary moves (never backed up).
    assert int(mdp.next_state[47, 0, 0]) == 35  # UP from (3, 11) is (2, 11)


def test_taxi_dropoff_goes_to_one_extra_absorbing_state():
    env = _make("Taxi")
    P = env.unwrapped.P
    mdp = mg.from_gymnasium(env, 0.95)
    assert mdp.num_states == 501
    assert np.flatnonzero(np.asarray(mdp.terminal)).tolist() == [500]
    # Every flagged table entry leads to the sink, every other one does not.
    for s in range(0, 500, 7):
        for a in range(6):
            ((p, s2, r, done),) = P[s][a]
            nxt = int(mdp.next_state[s, a, 0])
            assert nxt == (500 if done else s2)
            assert float(mdp.reward[s, a, 0]) == r
    assert np.asarray(mdp.prob[500]).sum(-1).tolist() == [1.0] * 6


def test_duplicate_successors_are_merged_and_their_probabilities_add():
    env = _make("FrozenLake", map_name="4x4", is_slippery=True)
    P = env.unwrapped.P
    mdp = mg.from_gymnasium(env, 0.9)
    ns, pr = np.asarray(mdp.next_state), np.asarray(mdp.prob)
    for s in range(16):
        for a in range(4):
            live = pr[s, a] > 0
            assert len(set(ns[s, a][live])) == live.sum()
            want = {}
            for p, s2, _, _ in P[s][a]:
                want[s2] = want.get(s2, 0.0) + p
            got = dict(zip(ns[s, a][live].tolist(), pr[s, a][live], strict=True))
            assert got.keys() == want.keys()
            for k in want:
                assert abs(got[k] - want[k]) < 1e-12
    # The corner (0, LEFT) stays put under LEFT and under the slip to UP: 2/3.
    assert abs(pr[0, 0][ns[0, 0] == 0].sum() - 2 / 3) < 1e-12


def test_wrappers_are_looked_through():
    env = _make("CliffWalking")
    wrapped = gym.wrappers.RecordEpisodeStatistics(env)
    a = mg.from_gymnasium(env, 0.9)
    b = mg.from_gymnasium(wrapped, 0.9)
    np.testing.assert_array_equal(np.asarray(a.next_state), np.asarray(b.next_state))
    np.testing.assert_array_equal(np.asarray(a.reward), np.asarray(b.reward))


def test_envs_without_a_transition_table_get_a_type_error_naming_p():
    env = _make("CartPole")
    with pytest.raises(TypeError, match="transition table"):
        mj.TabularMDP.from_gymnasium(env, 0.9)
    with pytest.raises(TypeError, match="transition table"):
        mg.from_gymnasium(object(), 0.9)


def test_a_table_that_disagrees_with_the_spaces_gets_a_value_error():
    env = _make("FrozenLake", map_name="4x4")
    P = {s: dict(env.unwrapped.P[s]) for s in range(15)}  # one state short
    env.unwrapped.P = P
    with pytest.raises(ValueError, match="P must have 16 entries"):
        mg.from_gymnasium(env, 0.9)


def test_mixed_terminal_flags_keep_unflagged_values():
    # 0 -a0-> 1 flagged (reward 5), 2 -a0-> 1 unflagged; 1 -> 1 costs 1 forever.
    P = {
        0: {0: [(1.0, 1, 5.0, True)]},
        1: {0: [(1.0, 1, -1.0, False)]},
        2: {0: [(1.0, 1, 0.0, False)]},
    }
    mdp = mg.from_transition_table(P, 0.5)
    sol = mj.value_iteration(mdp, tol=1e-13)
    V, _ = _table_vi(P, 0.5)
    np.testing.assert_allclose(np.asarray(sol.values)[:3], V, atol=1e-10)
    np.testing.assert_allclose(V, [5.0, -2.0, -1.0], atol=1e-10)


# -- Gymnasium out ------------------------------------------------------------------

MAP_2D = """
S..#
.#..
...G
"""

MAP_3D = """
S..
.#.

#..
..G
"""


@pytest.mark.parametrize("text", [MAP_2D, MAP_3D])
@pytest.mark.parametrize("render_mode", ["rgb_array", "ansi", None])
def test_gridworld_env_passes_the_gymnasium_env_checker(text, render_mode):
    world = mj.GridWorld.from_ascii(text, slip=0.3)
    env = gym.make(mg.ENV_ID, world=world, render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker warns on soft failures
        check_env(env.unwrapped)


def test_rgb_render_of_a_2d_map_colours_each_cell():
    world = mj.GridWorld.from_ascii(MAP_2D)
    env = mg.GridWorldEnv(world, render_mode="rgb_array", cell_pixels=4)
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (3 * 4, 4 * 4, 3) and img.dtype == np.uint8
    cell = lambda i, j: img[4 * i, 4 * j]  # noqa: E731 (corner pixel of a cell)
    assert tuple(cell(0, 3)) == (40, 40, 40)  # obstacle
    assert tuple(cell(2, 3)) == (210, 50, 50)  # goal
    assert tuple(cell(0, 1)) == (235, 235, 235)  # free
    assert tuple(img[2, 2]) == (40, 90, 220)  # agent at the start, cell centre
    assert tuple(cell(0, 0)) == (70, 170, 80)  # start colour around the agent


def test_rgb_render_of_a_3d_map_is_a_row_of_layers():
    world = mj.GridWorld.from_ascii(MAP_3D)
    env = mg.GridWorldEnv(world, render_mode="rgb_array", cell_pixels=4)
    env.reset()
    img = env.render()
    assert img.shape == (2 * 4, 3 * 4 + 2 + 3 * 4, 3)
    assert tuple(img[0, 14]) == (40, 40, 40)  # layer 1, cell (0, 0) is '#'
    assert tuple(img[4, 14 + 8]) == (210, 50, 50)  # layer 1, goal (1, 2)


def test_steps_follow_the_model_probabilities():
    world = mj.GridWorld.from_ascii(MAP_2D, slip=0.4)
    env = mg.GridWorldEnv(world)
    succ = world.successors()
    s, a, A, n = 3, 2, world.num_actions, 6000  # state 3 = cell (1, 0), action E
    want = np.zeros(world.num_states)
    for b in range(A):  # executed action b: (1 - slip) [b == a] + slip / A
        want[succ[s, b]] += 0.6 * (b == a) + 0.4 / A
    env.reset(seed=123)
    got = np.zeros(world.num_states)
    for _ in range(n):
        env.reset(options={"state": s})
        got[env.step(a)[0]] += 1
    sd = np.sqrt(want * (1 - want) / n)
    assert np.all(np.abs(got / n - want) <= 5 * sd + 1e-12)


def test_an_optimal_episode_ends_at_the_goal_with_the_model_return():
    world = mj.GridWorld.from_ascii(MAP_2D, goal_reward=10.0, step_reward=-1.0)
    policy = np.asarray(mj.value_iteration(world.to_mdp(gamma=0.9)).policy)
    env = mg.GridWorldEnv(world)
    s, _ = env.reset(seed=0)
    total, steps, done = 0.0, 0, False
    while not done:
        s, r, done, trunc, _ = env.step(int(policy[s]))
        total, steps = total + r, steps + 1
        assert not trunc and steps <= 10
    assert s == world.goal
    assert steps == 3 and total == -2.0 + 10.0  # E, SE, SE: 3 moves


def test_the_same_seed_gives_the_same_episode():
    world = mj.GridWorld.from_ascii(MAP_2D, slip=0.5)

    def run(seed):
        env = mg.GridWorldEnv(world, random_start=True)
        obs = [env.reset(seed=seed)[0]]
        for i in range(30):  # episodes end at the goal: reset, as gymnasium asks
            o, _, terminated, truncated, _ = env.step(i % 9)
            obs.append(o)
            if terminated or truncated:
                obs.append(env.reset()[0])
        return obs

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_bad_env_arguments_get_value_or_type_errors():
    world = mj.GridWorld.from_ascii(MAP_2D)
    with pytest.raises(ValueError, match="render_mode"):
        mg.GridWorldEnv(world, render_mode="human")
    with pytest.raises(TypeError, match="world"):
        mg.GridWorldEnv("S.G")
    with pytest.raises(ValueError, match="cell_pixels"):
        mg.GridWorldEnv(world, cell_pixels=0)
    env = mg.GridWorldEnv(world)
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(9)
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"state": 99})


def test_importing_the_package_does_not_import_gymnasium():
    import subprocess
    import sys

    code = "import sys, mfpt_jax; print('gymnasium' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"
