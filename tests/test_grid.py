"""GridWorld: parsing, numbering, moves, slip, rewards, random maps, cell helpers."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MOVES_2D, can_reach, grid_dense, grid_move, grid_states

import mfpt_jax as mj

MAP_2D = """
S..#
.#..
...G
"""

MAP_3D = """
S..
.#.
...

#..
.#.
..G
"""


def test_from_ascii_2d_numbers_free_cells_row_major():
    env = mj.GridWorld.from_ascii(MAP_2D)
    assert env.shape == (3, 4) and env.ndim == 2
    assert env.num_states == 10 and env.num_actions == 9
    assert env.action_names == ("N", "NE", "E", "SE", "S", "SW", "W", "NW", "stay")
    want = np.array([[0, 1, 2, -1], [3, -1, 4, 5], [6, 7, 8, 9]])
    np.testing.assert_array_equal(env.state_grid(), want)
    assert env.start == 0 and env.goal == 9
    assert env.cell_of(env.goal) == (2, 3)


def test_from_ascii_3d_reads_layers_bottom_first_and_numbers_layer_major():
    env = mj.GridWorld.from_ascii(MAP_3D)
    assert env.shape == (2, 3, 3) and env.ndim == 3
    assert env.num_actions == 7
    assert env.action_names == ("N", "E", "S", "W", "up", "down", "stay")
    grid = env.state_grid()
    np.testing.assert_array_equal(grid[0], [[0, 1, 2], [3, -1, 4], [5, 6, 7]])
    np.testing.assert_array_equal(grid[1], [[-1, 8, 9], [10, -1, 11], [12, 13, 14]])
    assert env.cell_of(env.start) == (0, 0, 0)
    assert env.cell_of(env.goal) == (1, 2, 2)


def test_from_ascii_ignores_surrounding_whitespace_and_repeated_blank_lines():
    text = "\n\n   S.\n  .G  \n\n\n\n  ..\n  ..\n\n"
    env = mj.GridWorld.from_ascii(text)
    assert env.shape == (2, 2, 2)
    assert env.cell_of(env.goal) == (0, 1, 1)


def test_to_ascii_round_trips():
    for text in (MAP_2D, MAP_3D):
        env = mj.GridWorld.from_ascii(text)
        assert env.to_ascii() == text.strip("\n")
        again = mj.GridWorld.from_ascii(env.to_ascii())
        np.testing.assert_array_equal(again.free, env.free)
        assert (again.start, again.goal) == (env.start, env.goal)


def test_moves_follow_compass_directions_in_2d():
    env = mj.GridWorld.from_ascii("...\n.S.\n..G")
    succ = env.successors()
    s = env.start  # centre cell (1, 1)
    want = {
        "N": (0, 1),
        "NE": (0, 2),
        "E": (1, 2),
        "SE": (2, 2),
        "S": (2, 1),
        "SW": (2, 0),
        "W": (1, 0),
        "NW": (0, 0),
        "stay": (1, 1),
    }
    for a, name in enumerate(env.action_names):
        assert env.cell_of(succ[s, a]) == want[name], name


def test_moves_in_3d_go_up_to_the_next_layer():
    layer = "...\n...\n..."
    text = "\n\n".join([layer, layer.replace("...\n...", "...\n.S."), "..G\n...\n..."])
    env = mj.GridWorld.from_ascii(text)
    succ = env.successors()
    s = env.start
    assert env.cell_of(s) == (1, 1, 1)
    want = {
        "N": (1, 0, 1),
        "E": (1, 1, 2),
        "S": (1, 2, 1),
        "W": (1, 1, 0),
        "up": (2, 1, 1),
        "down": (0, 1, 1),
        "stay": (1, 1, 1),
    }
    for a, name in enumerate(env.action_names):
        assert env.cell_of(succ[s, a]) == want[name], name


def test_moves_into_obstacles_or_off_the_grid_stay_in_place():
    env = mj.GridWorld.from_ascii("S#\n.G")
    succ = env.successors()
    s = env.start  # (0, 0): N, NE, NW, W, SW off the grid; E is an obstacle
    stays = [a for a in range(9) if succ[s, a] == s]
    assert [env.action_names[a] for a in stays] == [
        "N",
        "NE",
        "E",
        "SW",
        "W",
        "NW",
        "stay",
    ]
    assert env.cell_of(succ[s, 4]) == (1, 0)  # S
    assert env.cell_of(succ[s, 3]) == (1, 1)  # SE: diagonal past the obstacle


@pytest.mark.parametrize("text,slip", [(MAP_2D, 0.0), (MAP_2D, 0.3), (MAP_3D, 0.1)])
def test_to_mdp_matches_a_model_built_cell_by_cell(text, slip):
    env = mj.GridWorld.from_ascii(text, slip=slip, goal_reward=7.0, step_reward=-0.5)
    mdp = env.to_mdp(gamma=0.9)
    P, R = mdp.to_dense()
    goal_cell = env.cell_of(env.goal)
    Po, Ro, terminal = grid_dense(env.free, goal_cell, slip, 7.0, -0.5)
    np.testing.assert_allclose(P, Po, rtol=0, atol=1e-15)
    np.testing.assert_allclose(R, Ro, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(mdp.terminal, terminal)
    assert mdp.num_successors == (1 if slip == 0 else env.num_actions)


def test_slip_puts_one_minus_slip_plus_slip_over_a_on_the_chosen_action():
    env = mj.GridWorld.from_ascii(MAP_2D, slip=0.3)
    mdp = env.to_mdp(gamma=0.9)
    A = env.num_actions
    succ = env.successors()
    prob = np.asarray(mdp.prob)
    want = np.full((A, A), 0.3 / A)
    want[np.arange(A), np.arange(A)] += 0.7
    for s in range(env.num_states):
        # slot k holds the outcome of executing action k
        np.testing.assert_array_equal(
            np.asarray(mdp.next_state[s]), np.tile(succ[s], (A, 1))
        )
        np.testing.assert_allclose(prob[s], want, rtol=0, atol=1e-16)


def test_entering_the_goal_pays_goal_reward_and_everything_else_step_reward():
    env = mj.GridWorld.from_ascii("S.G", goal_reward=10.0, step_reward=-2.0)
    mdp = env.to_mdp(gamma=0.9)
    rew = np.asarray(mdp.reward[:, :, 0])
    nxt = np.asarray(mdp.next_state[:, :, 0])
    live = ~np.asarray(mdp.terminal)
    assert np.all(rew[live][nxt[live] == env.goal] == 10.0)
    assert np.all(rew[live][nxt[live] != env.goal] == -2.0)
    assert np.asarray(mdp.terminal).tolist() == [False, False, True]


def test_to_mdp_honours_dtype_and_gamma():
    env = mj.GridWorld.from_ascii(MAP_2D, slip=0.1)
    m32 = env.to_mdp(gamma=0.5, dtype=jnp.float32)
    assert m32.prob.dtype == jnp.float32 and m32.reward.dtype == jnp.float32
    assert float(m32.gamma) == 0.5
    assert env.to_mdp().prob.dtype == jnp.float64  # x64 on in the tests


@pytest.mark.parametrize("shape", [(12, 12), (5, 5, 5)])
def test_random_maps_always_connect_start_and_goal(shape):
    for seed in range(5):
        env = mj.GridWorld.random(shape, obstacle_density=0.35, seed=seed)
        assert env.cell_of(env.start) == (0,) * len(shape)
        assert env.cell_of(env.goal) == tuple(n - 1 for n in shape)
        # independent check: deterministic moves, BFS from the definition
        P, _, _ = grid_dense(env.free, env.cell_of(env.goal), 0.0, 1.0, 0.0)
        assert can_reach(P.max(1), np.arange(env.num_states) == env.goal)[env.start]


def test_random_maps_follow_the_seed_and_the_density():
    a = mj.GridWorld.random((20, 20), obstacle_density=0.3, seed=1)
    b = mj.GridWorld.random((20, 20), obstacle_density=0.3, seed=1)
    c = mj.GridWorld.random((20, 20), obstacle_density=0.3, seed=2)
    np.testing.assert_array_equal(a.free, b.free)
    assert not np.array_equal(a.free, c.free)
    assert 0.15 < 1 - a.free.mean() < 0.45
    assert mj.GridWorld.random((20, 20), obstacle_density=0.0, seed=0).free.all()


def test_random_map_with_custom_start_and_goal_keeps_them_free():
    env = mj.GridWorld.random((8, 8), 0.3, seed=3, start=(0, 7), goal=(7, 0), slip=0.2)
    assert env.cell_of(env.start) == (0, 7) and env.cell_of(env.goal) == (7, 0)
    assert env.slip == 0.2


def test_random_fails_loudly_when_no_map_connects_start_and_goal():
    with pytest.raises(ValueError, match="max_tries=3.*obstacle_density"):
        mj.GridWorld.random((10, 10), obstacle_density=0.9, seed=0, max_tries=3)


def test_state_of_and_cell_of_are_inverse():
    for text in (MAP_2D, MAP_3D):
        env = mj.GridWorld.from_ascii(text)
        cells, index = grid_states(env.free)
        for s, cell in enumerate(cells):
            assert env.cell_of(s) == cell
            assert env.state_of(cell) == s == index[cell]
        np.testing.assert_array_equal(env.cells, np.array(cells))


def test_from_array_takes_cells_for_start_and_goal():
    free = np.ones((2, 3), bool)
    free[0, 1] = False
    env = mj.GridWorld.from_array(free, start=(1, 0), goal=(0, 2), slip=0.5)
    assert env.start == 2 and env.goal == 1
    assert env.slip == 0.5
    # moves: N from (1, 0) is (0, 0); a copy of the array is kept
    assert env.cell_of(env.successors()[env.start, MOVES_2D.index((-1, 0))]) == (0, 0)
    free[0, 0] = False
    assert env.free[0, 0]


# -- move sets: 4-connectivity, no stay, corner cutting --------------------------------

KING = dict(
    zip(("N", "NE", "E", "SE", "S", "SW", "W", "NW", "stay"), MOVES_2D, strict=True)
)


def moved(free, cell, move, corner_cutting=True):
    """Where one move leads, from the definition (diagonals past a blocked
    orthogonal neighbour stay put without corner cutting)."""
    nxt = grid_move(free, cell, move)
    (r, c), (dr, dc) = cell, move
    if not corner_cutting and dr and dc and nxt != cell:
        if not (free[r + dr, c] and free[r, c + dc]):
            return cell
    return nxt


def dense_model(free, goal_cell, names, slip=0.0, **kw):
    """Dense P, R [S, A, S] built cell by cell for the moves `names`; rewards per
    executed action (`step`: dict name -> reward), `pay` adds it on entering the
    goal."""
    step, goal_r = kw.get("step", {}), kw.get("goal_reward", 100.0)
    cells, index = grid_states(free)
    S, A = len(cells), len(names)
    goal = index[tuple(goal_cell)]
    P, PR = np.zeros((S, A, S)), np.zeros((S, A, S))
    for s, cell in enumerate(cells):
        for a in range(A):
            for b, name in enumerate(names):
                p = (1 - slip) * (a == b) + slip / A
                t = index[moved(free, cell, KING[name], kw.get("corner_cutting", True))]
                r = step.get(name, -1.0)
                if t == goal:
                    r = goal_r + r if kw.get("pay", False) else goal_r
                P[s, a, t] += p
                PR[s, a, t] += p * r
    return P, np.where(P > 0, PR / np.where(P > 0, P, 1), 0)


@pytest.mark.parametrize(
    "connectivity,stay,names",
    [
        (4, True, ("N", "E", "S", "W", "stay")),
        (4, False, ("N", "E", "S", "W")),
        (8, False, ("N", "NE", "E", "SE", "S", "SW", "W", "NW")),
    ],
)
def test_connectivity_and_stay_choose_the_actions_and_their_compass_moves(
    connectivity, stay, names
):
    env = mj.GridWorld.from_ascii("...\n.S.\n..G", connectivity=connectivity, stay=stay)
    assert env.action_names == names and env.num_actions == len(names)
    assert env.moves.shape == (len(names), 2)
    succ = env.successors()
    for a, name in enumerate(names):
        dr, dc = KING[name]
        assert env.cell_of(succ[env.start, a]) == (1 + dr, 1 + dc), name
    assert env.connectivity == connectivity and env.stay is stay


@pytest.mark.parametrize("slip", [0.0, 0.3])
@pytest.mark.parametrize("stay", [True, False])
def test_four_connected_model_matches_a_model_built_cell_by_cell(slip, stay):
    env = mj.GridWorld.from_ascii(
        MAP_2D, connectivity=4, stay=stay, slip=slip, goal_reward=7.0
    )
    P, R = (np.asarray(x) for x in env.to_mdp(gamma=0.9).to_dense())
    names = ("N", "E", "S", "W") + (("stay",) if stay else ())
    Po, Ro = dense_model(env.free, env.cell_of(env.goal), names, slip, goal_reward=7.0)
    np.testing.assert_allclose(P, Po, rtol=0, atol=1e-15)
    np.testing.assert_allclose(R, Ro, rtol=0, atol=1e-15)


def test_four_connected_grids_cannot_pass_between_diagonal_neighbours():
    # the only way on is the diagonal (0, 0) -> (1, 1)
    text = "S#\n#G"
    assert mj.GridWorld.from_ascii(text).connected()
    assert not mj.GridWorld.from_ascii(text, connectivity=4).connected()
    assert not mj.GridWorld.from_ascii(text, corner_cutting=False).connected()


def test_corner_cutting_false_blocks_a_diagonal_past_any_blocked_neighbour():
    env = mj.GridWorld.from_ascii("S#.\n...\n..G", corner_cutting=False)
    cut = mj.GridWorld.from_ascii("S#.\n...\n..G")
    names = env.action_names
    s = env.state_of((1, 1))
    succ, succ_cut = env.successors(), cut.successors()
    # NE (0, 2) and NW (0, 0) pass the obstacle (0, 1); SE and SW pass free cells
    for name, want in (("NE", (0, 2)), ("NW", (0, 0))):
        assert env.cell_of(succ[s, names.index(name)]) == (1, 1)
        assert cut.cell_of(succ_cut[s, names.index(name)]) == want
    for name, want in (("SE", (2, 2)), ("SW", (2, 0))):
        assert env.cell_of(succ[s, names.index(name)]) == want
    for seed in range(3):
        free = np.random.default_rng(seed).random((6, 7)) < 0.7
        free[0, 0] = free[-1, -1] = True
        w = mj.GridWorld.from_array(free, (0, 0), (5, 6), corner_cutting=False)
        P, _ = dense_model(w.free, (5, 6), w.action_names, corner_cutting=False)
        np.testing.assert_array_equal(np.asarray(w.to_mdp().to_dense()[0]), P)


def test_random_four_connected_maps_connect_start_and_goal_with_four_moves():
    for seed in range(5):
        env = mj.GridWorld.random((10, 10), 0.3, seed, connectivity=4, stay=False)
        assert env.num_actions == 4
        P, _ = dense_model(env.free, env.cell_of(env.goal), ("N", "E", "S", "W"))
        assert can_reach(P.max(1), np.arange(env.num_states) == env.goal)[env.start]


def test_to_ascii_round_trips_a_four_connected_map():
    env = mj.GridWorld.from_ascii(MAP_2D, connectivity=4, stay=False)
    assert env.to_ascii() == MAP_2D.strip("\n")


def test_policy_arrows_draw_four_connected_moves_and_skip_stay():
    import matplotlib

    matplotlib.use("Agg")
    from mfpt_jax import plotting

    env = mj.GridWorld.from_ascii(MAP_2D, connectivity=4)
    policy = np.array([env.action_names.index("E")] * env.num_states)
    policy[0] = env.action_names.index("stay")
    fig = plotting.policy_arrows(env, policy)
    arrows = [c for c in fig.axes[0].collections if hasattr(c, "U")]
    assert len(arrows) == 1
    assert len(arrows[0].U) == env.num_states - 2  # no arrow at stay or the goal
    np.testing.assert_allclose(arrows[0].U, 1.0)
    np.testing.assert_allclose(arrows[0].V, 0.0)


@pytest.mark.parametrize(
    "kwargs,err,match",
    [
        ({"connectivity": 6}, ValueError, r"connectivity must be one of \(4, 8\)"),
        ({"connectivity": 4.0}, TypeError, "connectivity must be an int"),
        ({"connectivity": True}, TypeError, "connectivity must be an int"),
        ({"stay": 1}, TypeError, "stay must be a bool"),
        ({"corner_cutting": None}, TypeError, "corner_cutting must be a bool"),
    ],
)
def test_bad_move_set_options_are_refused(kwargs, err, match):
    with pytest.raises(err, match=match):
        mj.GridWorld.from_ascii(MAP_2D, **kwargs)


def test_three_d_grids_accept_only_six_connectivity():
    assert mj.GridWorld.from_ascii(MAP_3D, connectivity=6).num_actions == 7
    assert mj.GridWorld.from_ascii(MAP_3D, stay=False).num_actions == 6
    with pytest.raises(ValueError, match=r"connectivity must be one of \(6,\)"):
        mj.GridWorld.from_ascii(MAP_3D, connectivity=4)


# -- Sutton & Barto's Dyna maze ----------------------------------------------------

# Example 8.1 / Fig. 8.2, written as the (row, col) lists of its description.
DYNA_WALLS = [(1, 2), (2, 2), (3, 2), (4, 5), (0, 7), (1, 7), (2, 7)]


def bfs_steps(free, start, goal, moves=((-1, 0), (0, 1), (1, 0), (0, -1))):
    """Fewest moves from start to the goal cell(s) (a set), plain Python BFS."""
    goal = {goal} if isinstance(goal[0], int) else set(goal)
    dist, todo = {start: 0}, [start]
    for cell in todo:
        if cell in goal:
            return dist[cell]
        for move in moves:
            nxt = grid_move(free, cell, move)
            if nxt not in dist:
                dist[nxt] = dist[cell] + 1
                todo.append(nxt)
    return None


def test_dyna_maze_is_the_books_six_by_nine_maze_with_four_actions():
    env = mj.GridWorld.dyna_maze()
    free = np.ones((6, 9), bool)
    free[tuple(np.array(DYNA_WALLS).T)] = False
    np.testing.assert_array_equal(env.free, free)
    assert env.cell_of(env.start) == (2, 0) and env.cell_of(env.goal) == (0, 8)
    assert env.action_names == ("N", "E", "S", "W")
    mdp = env.to_mdp(gamma=0.95)
    into = np.asarray(mdp.next_state) == env.goal
    np.testing.assert_array_equal(np.asarray(mdp.reward), np.where(into, 1.0, 0.0))
    assert np.flatnonzero(np.asarray(mdp.terminal)).tolist() == [env.goal]


def test_dyna_maze_shortest_path_is_fourteen_steps_and_vi_values_the_start():
    env = mj.GridWorld.dyna_maze()
    assert bfs_steps(env.free, (2, 0), (0, 8)) == 14
    sol = mj.value_iteration(env.to_mdp(gamma=0.95), tol=1e-13)
    np.testing.assert_allclose(float(sol.values[env.start]), 0.95**13, rtol=1e-12)


@pytest.mark.parametrize("k", [2, 3, 4])
def test_scaled_dyna_maze_turns_each_cell_into_a_block(k):
    env = mj.GridWorld.dyna_maze(scale=k)
    base = mj.GridWorld.dyna_maze().free
    for r, c in np.ndindex(env.shape):
        assert env.free[r, c] == base[r // k, c // k]
    assert env.cell_of(env.start) == (2 * k, 0)
    assert env.cell_of(env.goal) == (0, 8 * k)
    steps = bfs_steps(env.free, (2 * k, 0), (0, 8 * k))
    assert steps == 14 * k
    block = [(r, c) for r in range(k) for c in range(8 * k, 9 * k)]
    assert bfs_steps(env.free, (2 * k, 0), block) == 13 * k + 1  # extend_maze's
    sol = mj.value_iteration(env.to_mdp(gamma=0.95), tol=1e-13)
    np.testing.assert_allclose(float(sol.values[env.start]), 0.95 ** (steps - 1))


def test_dyna_maze_takes_slip_and_reward_options():
    env = mj.GridWorld.dyna_maze(slip=0.1, step_reward=-1.0)
    assert env.slip == 0.1 and env.step_reward == -1.0 and env.goal_reward == 1.0
    prob = np.asarray(env.to_mdp(gamma=0.95).prob)
    np.testing.assert_allclose(prob[0, 0], [0.925, 0.025, 0.025, 0.025])
    with pytest.raises(ValueError, match="scale"):
        mj.GridWorld.dyna_maze(scale=0)
    with pytest.raises(TypeError, match="scale"):
        mj.GridWorld.dyna_maze(scale=1.5)


# -- per-action step rewards ---------------------------------------------------------

COSTS_4 = {"N": -1.0, "E": -2.0, "S": -3.0, "W": -4.0}


@pytest.mark.parametrize("slip", [0.0, 0.2])
@pytest.mark.parametrize("pay", [False, True])
def test_per_action_step_rewards_pay_the_executed_actions_reward(slip, pay):
    env = mj.GridWorld.from_ascii(
        MAP_2D,
        connectivity=4,
        stay=False,
        slip=slip,
        goal_reward=5.0,
        step_reward=list(COSTS_4.values()),
        pay_step_into_goal=pay,
    )
    assert env.step_reward == (-1.0, -2.0, -3.0, -4.0)
    mdp = env.to_mdp(gamma=0.9)
    P, R = (np.asarray(x) for x in mdp.to_dense())
    Po, Ro = dense_model(
        env.free, (2, 3), tuple(COSTS_4), slip, step=COSTS_4, goal_reward=5.0, pay=pay
    )
    np.testing.assert_allclose(P, Po, rtol=0, atol=1e-15)
    np.testing.assert_allclose(R, Ro, rtol=0, atol=1e-15)
    # the slots themselves: slot k (or the chosen action without slip) pays its own
    costs = np.array(list(COSTS_4.values()))
    per_slot = costs[None, None, :] if slip else costs[None, :, None]
    into = np.asarray(mdp.next_state) == env.goal
    goal = 5.0 + per_slot if pay else 5.0
    want = np.where(into, goal, np.broadcast_to(per_slot, into.shape))
    np.testing.assert_array_equal(np.asarray(mdp.reward), want)


def test_octile_costs_at_gamma_one_value_each_state_at_minus_its_octile_distance():
    r2 = np.sqrt(2.0)
    costs = [-1.0, -r2, -1.0, -r2, -1.0, -r2, -1.0, -r2]
    env = mj.GridWorld.from_array(
        np.ones((5, 7), bool),
        (0, 0),
        (3, 5),
        stay=False,
        goal_reward=0.0,
        step_reward=costs,
        pay_step_into_goal=True,
    )
    sol = mj.value_iteration(env.to_mdp(gamma=1.0), tol=1e-12)
    for s, (r, c) in enumerate(env.cells):
        dr, dc = abs(r - 3), abs(c - 5)
        octile = max(dr, dc) - min(dr, dc) + r2 * min(dr, dc)
        np.testing.assert_allclose(float(sol.values[s]), -octile, atol=1e-12)


def test_step_rewards_and_reward_of_follow_the_per_action_rule():
    env = mj.GridWorld.from_ascii(
        "S.G", connectivity=4, stay=False, step_reward=(-1, -2, -3, -4), goal_reward=9
    )
    np.testing.assert_array_equal(env.step_rewards, [-1.0, -2.0, -3.0, -4.0])
    assert env.reward_of(1, env.goal) == 9.0 and env.reward_of(3, 0) == -4.0
    paid = dataclasses.replace(env, pay_step_into_goal=True)
    assert paid.reward_of(1, env.goal) == 7.0
    scalar = mj.GridWorld.from_ascii("S.G")
    np.testing.assert_array_equal(scalar.step_rewards, np.full(9, -1.0))
    assert scalar.step_reward == -1.0 and isinstance(scalar.step_reward, float)


@pytest.mark.parametrize(
    "step_reward,err,match",
    [
        ([-1.0] * 3, ValueError, r"one per action \(4: N, E, S, W\), got 3"),
        ([-1.0] * 5, ValueError, r"one per action \(4: N, E, S, W\), got 5"),
        ([-1.0, float("nan"), -1.0, -1.0], ValueError, r"step_reward\[1\] \(E\)"),
        ([-1.0, "a", -1.0, -1.0], TypeError, r"step_reward\[1\] \(E\) must be a real"),
        ([-1.0, True, -1.0, -1.0], TypeError, r"step_reward\[1\]"),
        ("-1", TypeError, "step_reward must be a real number"),
    ],
)
def test_bad_per_action_step_rewards_are_refused(step_reward, err, match):
    with pytest.raises(err, match=match):
        mj.GridWorld.from_ascii(
            MAP_2D, connectivity=4, stay=False, step_reward=step_reward
        )


def test_gymnasium_wrapper_pays_the_per_action_reward():
    pytest.importorskip("gymnasium")
    from mfpt_jax.envs.gymnasium import GridWorldEnv

    env = mj.GridWorld.from_ascii(
        "S.G",
        connectivity=4,
        stay=False,
        step_reward=(-1, -2, -3, -4),
        goal_reward=0.0,
        pay_step_into_goal=True,
    )
    gym_env = GridWorldEnv(env)
    gym_env.reset(seed=0)
    assert gym_env.step(3)[1] == -4.0  # W into the wall
    assert gym_env.step(1)[1] == -2.0  # E
    s, r, terminated, _, _ = gym_env.step(1)  # E into the goal
    assert (s, r, terminated) == (env.goal, -2.0, True)
