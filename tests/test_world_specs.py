"""World specs for sweeps: Dyna maze, Moving AI problems, Gymnasium toy text."""

import dataclasses
import json
from collections import deque

import numpy as np
import pytest

import mfpt_jax as mj
from mfpt_jax import experiments as ex
from mfpt_jax.envs import movingai

MAP = movingai.bundled("arena.map")
SCEN = movingai.bundled("arena.map.scen")


def fake_fns(calls):
    """(AgentConfig, train_batch, time_train) stand-ins recording start/target."""
    from standin_learner import make_fns

    config, train_batch, time_train = make_fns()

    def recording(keys, mdp, cfg, *, start, target, **kw):
        calls.append((mdp, start, target))
        return train_batch(keys, mdp, cfg, start=start, target=target, **kw)

    return config, recording, time_train


def test_movingai_spec_builds_the_problem_at_gamma_one():
    spec = ex.movingai_world("arena.map", "arena.map.scen", 5)
    json.dumps(spec)  # JSON-like, so a results row can record it
    env, mdp = ex.make_mdp(spec)
    ref = movingai.load(MAP, SCEN, 5)
    np.testing.assert_array_equal(env.free, ref.free)
    assert (env.start, env.goal) == (ref.start, ref.goal)
    assert float(mdp.gamma) == 1.0
    sol = mj.value_iteration(mdp, tol=1e-10)
    want = movingai.read_scen(SCEN)[5].optimal_length
    assert abs(-float(sol.values[env.start]) - want) <= 5e-6
    assert ex.describe(spec) == "arena.map #5"
    # a hand-written spec without gamma runs at the benchmark's gamma 1 as well
    hand = {"kind": "movingai", "map": MAP, "scen": SCEN, "scenario": 5}
    assert float(ex.make_mdp(hand)[1].gamma) == 1.0


def test_movingai_spec_takes_start_and_goal_cells_without_a_scenario_file():
    spec = ex.movingai_world(MAP, start=(11, 1), goal=(12, 3))
    env = ex.make_env(spec)
    assert env.cell_of(env.start) == (11, 1) and env.cell_of(env.goal) == (12, 3)
    assert ex.describe(spec) == "arena.map start-goal"


@pytest.mark.parametrize("k", [1, 3])
def test_dyna_maze_spec_runs_at_the_books_discount(k):
    spec = ex.dyna_maze_world(k)
    env, mdp = ex.make_mdp(spec)
    assert env.shape == (6 * k, 9 * k) and float(mdp.gamma) == 0.95
    sol = mj.value_iteration(mdp, tol=1e-13)
    np.testing.assert_allclose(float(sol.values[env.start]), 0.95 ** (14 * k - 1))
    assert ex.describe(spec) == f"dyna maze x{k}"
    assert float(ex.make_mdp({"kind": "dyna_maze"})[1].gamma) == 0.95


def frozen_lake_steps(desc):
    """Fewest moves from 'S' to 'G' on a FrozenLake map avoiding holes (BFS)."""
    rows = [bytes(r).decode() for r in desc]
    find = {
        ch: next(
            (r, c) for r, row in enumerate(rows) for c, x in enumerate(row) if x == ch
        )
        for ch in "SG"
    }
    dist, todo = {find["S"]: 0}, deque([find["S"]])
    while todo:
        r, c = todo.popleft()
        for dr, dc in ((-1, 0), (0, 1), (1, 0), (0, -1)):
            n = (r + dr, c + dc)
            if 0 <= n[0] < len(rows) and 0 <= n[1] < len(rows[0]):
                if rows[n[0]][n[1]] != "H" and n not in dist:
                    dist[n] = dist[(r, c)] + 1
                    todo.append(n)
    return dist[find["G"]], find, len(rows[0])


def test_gymnasium_spec_targets_frozen_lakes_goal_not_its_holes():
    gym = pytest.importorskip("gymnasium")
    spec = ex.gymnasium_world("FrozenLake-v1", kwargs={"is_slippery": False})
    json.dumps(spec)
    world, mdp = ex.make_mdp(spec)
    steps, cells, width = frozen_lake_steps(gym.make("FrozenLake-v1").unwrapped.desc)
    assert world.start == cells["S"][0] * width + cells["S"][1]
    assert world.goal == cells["G"][0] * width + cells["G"][1]
    assert world.num_states == mdp.num_states == 16 and world.num_actions == 4
    sol = mj.value_iteration(mdp, tol=1e-13)
    np.testing.assert_allclose(float(sol.values[world.start]), 0.99 ** (steps - 1))
    assert ex.describe(spec) == "FrozenLake-v1"


def test_gymnasium_spec_defaults_for_cliff_walking_and_taxi():
    pytest.importorskip("gymnasium")
    cliff = ex.make_env(ex.gymnasium_world("CliffWalking-v1"))
    assert (cliff.start, cliff.goal) == (36, 47)  # bottom-left, bottom-right of 4x12
    taxi = ex.make_env(ex.gymnasium_world("Taxi-v4"))
    # random starts; the target is the absorbing drop-off state appended at 500
    assert taxi.start is None and taxi.goal == 500 and taxi.num_states == 501
    chosen = ex.make_env(ex.gymnasium_world("CliffWalking-v1", start=0, goal=11))
    assert (chosen.start, chosen.goal) == (0, 11)
    with pytest.raises(ValueError, match=r"goal must lie in \[0, 48\)"):
        ex.make_env(ex.gymnasium_world("CliffWalking-v1", goal=48))


def test_sweeps_run_cells_on_the_new_worlds_with_their_start_and_target():
    pytest.importorskip("gymnasium")
    specs = [
        ex.dyna_maze_world(2),
        ex.movingai_world("arena.map", "arena.map.scen", 3),
        ex.gymnasium_world("FrozenLake-v1"),
    ]
    cells = ex.grid(["q_learning"], specs, [0, 1], max_iterations=10**9, eval_every=1)
    calls = []
    for cell, spec in zip(cells, specs, strict=True):
        cell = dataclasses.replace(cell, timing_repeats=0)
        rows = ex.run_cell(cell, fns=fake_fns(calls))
        env = ex.make_env(spec)
        mdp, start, target = calls[-1]
        assert (start, target) == (env.start, env.goal)
        assert [r["num_states"] for r in rows] == [env.num_states] * 2
        assert rows[0]["label"] == f"q_learning on {ex.describe(spec)}"
    assert calls[1][0].num_actions == 8 and float(calls[1][0].gamma) == 1.0


def test_unknown_kinds_and_missing_files_are_refused():
    with pytest.raises(ValueError, match="kind"):
        ex.make_env({"kind": "maze"})
    with pytest.raises(FileNotFoundError):
        ex.make_env(ex.movingai_world("no_such.map", "no_such.map.scen", 0))
