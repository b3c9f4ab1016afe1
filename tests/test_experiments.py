"""Sweeps, results files, summaries, worlds and rollouts."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax
import numpy as np
import pytest
import scipy.stats
from standin_learner import expected_iterations, make_fns

import mfpt_jax as mj
from mfpt_jax import agents
from mfpt_jax import experiments as ex

TESTS = Path(__file__).parent


def _cells(n_sizes=3, seeds=range(4), algorithms=("q_learning", "mfpt_q")):
    envs = [ex.random_grid((3 + i, 4), density=0.0) for i in range(n_sizes)]
    return ex.grid(algorithms, envs, seeds, max_iterations=10**6, eval_every=100)


# -- results file --------------------------------------------------------------


def test_config_key_ignores_dict_order_and_int_float_spelling():
    a = {"x": 1, "y": [1.0, 2], "z": {"p": 0.5, "q": 3}}
    b = {"z": {"q": 3.0, "p": 0.5}, "y": [1, 2.0], "x": 1.0}
    assert ex.config_key(a) == ex.config_key(b)
    assert ex.config_key(a) != ex.config_key({**a, "x": 2})


def test_load_keeps_the_first_of_duplicate_rows_and_names_a_corrupt_line(tmp_path):
    path = tmp_path / "r.jsonl"
    path.write_text('{"key":"a","seed":0,"v":1}\n{"key":"a","seed":0,"v":9}\n')
    assert [r["v"] for r in ex.ResultsFile(path).load()] == [1]
    path.write_text('{"key":"a","seed":0}\nnot json\n{"key":"a","seed":1}\n')
    with pytest.raises(ValueError, match="line 2"):
        ex.ResultsFile(path).load()


def test_results_file_writes_infinities_as_strings_not_invalid_json(tmp_path):
    store = ex.ResultsFile(tmp_path / "r.jsonl")
    store.append([{"key": "a", "seed": 0, "gap": [1.0, float("inf")]}])
    line = (tmp_path / "r.jsonl").read_text()
    assert json.loads(line)["gap"] == [1.0, "inf"]


# -- sweeps with a stand-in learner --------------------------------------------


def test_sweep_writes_one_row_per_seed_with_its_results(tmp_path):
    calls = []
    cells = _cells()
    rows = ex.run_sweep(
        cells, tmp_path / "r.jsonl", progress=False, fns=make_fns(calls=calls)
    )
    assert len(rows) == 3 * 2 * 4
    for r in rows:
        assert r["iterations_to_optimal"] == expected_iterations(
            r["seed"], r["num_states"]
        )
        assert r["compute_time_s"] == pytest.approx(1e-6 * r["iterations_to_optimal"])
        assert r["curve_iterations"] == [100, 200]
        assert r["curve_gap"] == [5.0, 0.0]
    # one batched call per cell: seeds are batched, never one call per seed
    assert len(calls) == 6 and all(c[2] == (0, 1, 2, 3) for c in calls)


def test_rerunning_a_finished_sweep_runs_nothing_and_duplicates_nothing(tmp_path):
    path = tmp_path / "r.jsonl"
    ex.run_sweep(_cells(), path, progress=False, fns=make_fns())
    calls = []
    rows = ex.run_sweep(_cells(), path, progress=False, fns=make_fns(calls=calls))
    assert calls == []
    assert len(rows) == 24 and len(path.read_text().splitlines()) == 24


def test_a_cell_with_some_seeds_stored_runs_only_the_missing_seeds(tmp_path):
    path = tmp_path / "r.jsonl"
    ex.run_sweep(_cells(1, seeds=range(2)), path, progress=False, fns=make_fns())
    # same config and key, two more seeds: the key leaves seeds out
    bigger = _cells(1, seeds=range(4))
    calls = []
    rows = ex.run_sweep(bigger, path, progress=False, fns=make_fns(calls=calls))
    assert [c[2] for c in calls] == [(2, 3), (2, 3)]
    assert sorted((r["algorithm"], r["seed"]) for r in rows) == sorted(
        (a, s) for a in ("q_learning", "mfpt_q") for s in range(4)
    )


def test_progress_line_reports_cells_done_elapsed_and_eta(tmp_path, capsys):
    ex.run_sweep(_cells(1), tmp_path / "r.jsonl", fns=make_fns())
    err = capsys.readouterr().err
    assert "[sweep] 1/2 cells" in err and "[sweep] 2/2 cells" in err
    assert "elapsed" in err and "ETA" in err


_KILL_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from standin_learner import make_fns
    from mfpt_jax import experiments as ex
    envs = [ex.random_grid((3 + i, 4), density=0.0) for i in range(10)]
    cells = ex.grid(["q_learning", "dyna_q", "mfpt_q"], envs, range(5),
                    max_iterations=10**6, eval_every=100)
    ex.run_sweep(cells, sys.argv[1], fns=make_fns(sleep=float(sys.argv[2])))
""")


def test_a_sweep_killed_mid_run_resumes_with_every_cell_exactly_once(tmp_path):
    path = tmp_path / "r.jsonl"
    script = tmp_path / "sweep.py"
    script.write_text(_KILL_SCRIPT.format(tests=str(TESTS)))
    proc = subprocess.Popen(
        [sys.executable, str(script), str(path), "0.15"],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if path.exists() and len(path.read_bytes().splitlines()) >= 10:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    killed_rows = len(ex.ResultsFile(path).load())
    assert 10 <= killed_rows < 150, "the sweep must be cut off mid-run"
    out = subprocess.run(
        [sys.executable, str(script), str(path), "0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert "resuming" in out.stderr
    lines = path.read_text().splitlines()
    idents = [(json.loads(ln)["key"], json.loads(ln)["seed"]) for ln in lines]
    assert len(idents) == len(set(idents)) == 10 * 3 * 5


# -- summaries -----------------------------------------------------------------


@pytest.mark.parametrize("n", [6, 8, 9, 16, 25])
def test_median_coverage_matches_the_binomial_distribution(n):
    for j in range(1, (n + 1) // 2 + 1):
        # P(j <= B <= n - j), B ~ Binomial(n, 1/2)
        ref = scipy.stats.binom.cdf(n - j, n, 0.5) - scipy.stats.binom.cdf(
            j - 1, n, 0.5
        )
        assert ex.median_coverage(n, j) == pytest.approx(ref, rel=1e-12)


def test_median_interval_covers_the_true_median_at_least_95_percent_of_the_time():
    rng = np.random.default_rng(0)
    x = rng.exponential(size=(20000, 16))  # true median log 2
    hits = 0
    for row in x:
        _, lo, hi = ex.median_interval(row)
        hits += lo <= np.log(2) <= hi
    assert 0.95 <= hits / len(x) <= 0.99  # exact coverage for n = 16 is 0.979


def test_median_interval_of_8_samples_is_min_to_max_and_percentile_is_narrower():
    x = np.arange(1.0, 9.0)
    assert ex.median_interval(x) == (4.5, 1.0, 8.0)
    med, lo, hi = ex.median_interval(x, method="percentile")
    assert med == 4.5 and lo == pytest.approx(np.percentile(x, 2.5)) and hi < 8.0
    with pytest.raises(ValueError, match="level"):
        ex.median_interval(x, level=1.5)


def test_summarize_groups_by_algorithm_and_size():
    rows = [
        {
            "algorithm": a,
            "num_states": S,
            "iterations_to_optimal": S * k,
            "converged": k < 3,
            "paper_iterations": -1,
        }
        for a in ("q", "m")
        for S in (10, 20)
        for k in (1, 2, 3, 4, 5, 6, 7, 8)
    ]
    out = ex.summarize(
        rows, metrics=("iterations_to_optimal", "converged", "paper_iterations")
    )
    assert [(s["algorithm"], s["num_states"]) for s in out] == [
        ("m", 10),
        ("m", 20),
        ("q", 10),
        ("q", 20),
    ]
    s = out[1]
    assert s["n"] == 8 and s["iterations_to_optimal"] == 90.0
    assert (s["iterations_to_optimal_lo"], s["iterations_to_optimal_hi"]) == (20, 160)
    assert s["converged"] == 0.25 and np.isnan(s["paper_iterations"])


# -- worlds and rollouts -------------------------------------------------------


def test_rasterize_blocks_the_cells_whose_centres_lie_in_a_box():
    free = ex.rasterize([[[0.25, 0.25], [0.75, 0.75]]], (4, 4))
    expected = np.ones((4, 4), bool)
    expected[1:3, 1:3] = False
    np.testing.assert_array_equal(free, expected)


def test_box_world_keeps_the_same_obstacles_at_every_resolution():
    # the preset's boxes do not overlap: blocked volume = sum of box volumes
    volume = sum(np.prod(np.subtract(hi, lo)) for lo, hi in ex.WALLS_3D["boxes"])
    for r in (8, 16, 32, 64):
        env = ex.make_env(ex.box_world(r, start=ex.WALLS_3D["start"]))
        assert env.shape == (r, r, r) and env.connected()
        blocked = 1 - env.num_states / r**3
        assert abs(blocked - volume) < 1.5 / r  # rasterising error ~ surface / r
    with pytest.raises(ValueError, match="obstacle"):
        ex.make_env(ex.box_world(8, [[[0, 0], [0.5, 0.5]]], [0.1, 0.1], [0.9, 0.9]))
    with pytest.raises(ValueError, match="kind"):
        ex.make_env({"kind": "maze"})


def test_rollout_follows_a_corridor_policy_straight_to_the_goal():
    env = mj.GridWorld.from_ascii("S.....G")
    mdp = env.to_mdp()
    policy = np.full(env.num_states, 2)  # E
    path = ex.rollout(mdp, policy, env.start, seed=None)
    np.testing.assert_array_equal(path, np.arange(7))
    # with slip, a sampled walk still ends at the goal, in at least 6 moves
    slip = mj.GridWorld.from_ascii("S.....G", slip=0.3).to_mdp()
    path = ex.rollout(slip, policy, env.start, seed=1, max_steps=10_000)
    assert path[-1] == env.goal and len(path) >= 7


# -- with the real learners ----------------------------------------------------------


def _bfs_distance(env):
    """Fewest moves from start to goal (deterministic moves), by BFS on cells."""
    from conftest import MOVES_2D

    free, start, goal = env.free, env.cell_of(env.start), env.cell_of(env.goal)
    dist = {start: 0}
    frontier = [start]
    while frontier:
        nxt = []
        for r, c in frontier:
            for dr, dc in MOVES_2D:
                cell = (r + dr, c + dc)
                if (
                    0 <= cell[0] < free.shape[0]
                    and 0 <= cell[1] < free.shape[1]
                    and free[cell]
                    and cell not in dist
                ):
                    dist[cell] = dist[(r, c)] + 1
                    nxt.append(cell)
        frontier = nxt
    return dist[goal]


# One small world and the default budgets for every learner-backed test here and
# in test_cli.py, so the compiled programs are shared across tests.
TINY_WORLD = ex.box_world(6)


@pytest.mark.slow  # two learners, timed and batched: the longest sweep test
def test_sweep_rows_match_single_seed_training_runs(tmp_path):
    env, mdp = ex.make_mdp(TINY_WORLD)
    budget = lambda e, a: ex.default_budget(env.num_states, a)  # noqa: E731
    cells = ex.grid(
        ["q_learning", "mfpt_q"],
        [TINY_WORLD],
        range(2),
        max_iterations=lambda e, a: budget(e, a)[0],
        eval_every=lambda e, a: budget(e, a)[1],
    )
    rows = ex.run_sweep(cells, tmp_path / "r.jsonl", progress=False)
    assert sorted((r["algorithm"], r["seed"]) for r in rows) == [
        ("mfpt_q", 0),
        ("mfpt_q", 1),
        ("q_learning", 0),
        ("q_learning", 1),
    ]
    for r in rows:
        assert r["converged"] and r["compute_time_s"] > 0
        assert r["num_states"] == env.num_states == 31
        assert r["iterations_to_optimal"] <= r["iterations"]
    # the batched row of seed 1 equals a single run with PRNGKey(1)
    (r,) = [r for r in rows if r["algorithm"] == "mfpt_q" and r["seed"] == 1]
    max_it, every = budget(None, "mfpt_q")
    one = agents.train(
        jax.random.PRNGKey(1),
        mdp,
        agents.AgentConfig(algorithm="mfpt_q"),
        start=env.start,
        target=env.goal,
        max_iterations=max_it,
        eval_every=every,
    )
    assert r["iterations_to_optimal"] == int(one.iterations_to_optimal)
    assert r["trials"] == int(one.trials) and r["backups"] == int(one.backups)


def test_landscape_starts_unreachable_and_ends_at_the_shortest_path_length():
    env, mdp = ex.make_mdp(TINY_WORLD)
    stages = ex.landscape_stages(env, mdp, n_stages=3, seed=1)
    first, last = stages[0], stages[-1]
    assert first["iterations"] == 1
    # after one transition at most one pair is known: all but <= 2 states are inf
    assert np.isfinite(first["mu"]).sum() <= 2 and first["mu"][env.goal] == 0
    # the converged greedy policy is optimal, and without slip the learned model
    # is exact on tried pairs: MFPT from the start is the fewest moves to the goal
    assert last["mu"][env.start] == pytest.approx(_bfs_distance(env))
    its = [s["iterations"] for s in stages]
    assert its == sorted(its) and stages[-1]["converged_run"]


def test_sized_cells_use_the_size_rule_and_are_renamed(tmp_path):
    seen = []
    _, train_batch, time_train = make_fns()

    def recording_train_batch(keys, mdp, cfg, **kw):
        seen.append((cfg.algorithm, cfg.plan_every, mdp.num_states))
        return train_batch(keys, mdp, cfg, **kw)

    rows = ex.scaling_sweep(
        [6, 30],
        seeds=range(2),
        algorithms=["q_learning", "mfpt_q", "mfpt_dyna"],
        results=tmp_path / "s.jsonl",
        progress=False,
        fns=(mj.AgentConfig, recording_train_batch, time_train),
        sized=True,
    )
    # Only the MFPT variants run, each with plan_every = max(100, S // 2).
    assert {a for a, _, _ in seen} == {"mfpt_q", "mfpt_dyna"}
    assert all(pe == max(100, S // 2) for _, pe, S in seen)
    assert any(pe > 100 for _, pe, _ in seen)
    names = {r["algorithm"] for r in ex.rename_sized(rows)}
    assert names == {"mfpt_q_sized", "mfpt_dyna_sized"}
    plain = {"algorithm": "mfpt_q", "agent": {}}
    assert ex.rename_sized([plain])[0]["algorithm"] == "mfpt_q"
