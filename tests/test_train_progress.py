"""The progress bar of one training run (`train(..., progress=True)`) and of a
batch: fed once per evaluation point from inside the compiled loop, with the
iterations a plain count of `eval_every` chunks predicts, and results bitwise
those of the run without it."""

from __future__ import annotations

import functools
import math

import jax
import numpy as np
import pytest
import tqdm

import mfpt_jax as mj
from mfpt_jax import cli

MAP = """
S..#.
.#...
...#.
.#..G
"""
EVERY = 40
N = 120  # iterations of the batch runs: too few for Q-learning to converge


class FakeBar:
    """Stands in for tqdm.tqdm: records what the bar is told."""

    made: list[FakeBar] = []

    def __init__(self, total=None, **kw):
        self.total, self.n, self.postfix, self.closed = total, 0, [], False
        FakeBar.made.append(self)

    def set_postfix(self, refresh=True, **kw):
        self.postfix.append(kw)

    def update(self, n):
        self.n += n

    def close(self):
        self.closed = True


@pytest.fixture
def bars(monkeypatch):
    FakeBar.made = []
    monkeypatch.setattr(tqdm, "tqdm", FakeBar)
    return FakeBar.made


@functools.cache
def world():
    env = mj.GridWorld.from_ascii(MAP)
    mdp = env.to_mdp(gamma=0.95)
    return env, mdp, mj.optimal_values(mdp)


def _leaves_bytes(res):
    return [np.asarray(x).tobytes() for x in jax.tree_util.tree_leaves(res)]


def _expected_points(stop, max_iterations, every):
    """Iterations at the evaluation points of a run that stops at `stop`: 0, then
    one per chunk of `every` (the last chunk cut at max_iterations)."""
    n = math.ceil(stop / every)
    return [0] + [min(k * every, max_iterations) for k in range(1, n + 1)]


def test_one_run_reports_each_evaluation_point_and_changes_nothing(bars):
    env, mdp, v_star = world()
    cfg = mj.AgentConfig(algorithm="mfpt_q", plan_every=20)
    max_iterations = 20_000
    kw = dict(
        start=env.start,
        target=env.goal,
        max_iterations=max_iterations,
        eval_every=EVERY,
        v_star=v_star,
    )
    key = jax.random.PRNGKey(3)
    plain = mj.train(key, mdp, cfg, **kw)
    shown = mj.train(key, mdp, cfg, progress=True, **kw)
    assert _leaves_bytes(plain) == _leaves_bytes(shown)
    (bar,) = bars
    assert bar.closed and bar.total == max_iterations
    assert bool(plain.converged)
    stop = int(plain.iterations_to_optimal)
    want = _expected_points(stop, max_iterations, EVERY)
    assert len(want) > 2
    assert [p["iterations"] for p in bar.postfix] == want
    assert [p["converged"] for p in bar.postfix] == ["0/1"] * (len(want) - 1) + ["1/1"]
    assert bar.n == max_iterations  # a converged run fills its share at once


def test_a_batch_reports_every_seed_and_without_evaluation_once_per_seed(bars):
    env, mdp, v_star = world()
    cfg = mj.AgentConfig(algorithm="q_learning")
    keys = jax.numpy.stack([jax.random.PRNGKey(s) for s in range(3)])
    kw = dict(start=env.start, target=env.goal, max_iterations=N, v_star=v_star)
    plain = mj.train_batch(keys, mdp, cfg, eval_every=EVERY, **kw)
    shown = mj.train_batch(keys, mdp, cfg, eval_every=EVERY, progress=True, **kw)
    assert _leaves_bytes(plain) == _leaves_bytes(shown)
    n_points = sum(
        len(
            _expected_points(
                int(plain.iterations_to_optimal[i]) if plain.converged[i] else N,
                N,
                EVERY,
            )
        )
        for i in range(3)
    )
    assert len(bars[0].postfix) == n_points
    assert not plain.converged.all()  # a run cut at max_iterations is among them
    assert bars[0].total == bars[0].n == 3 * N
    assert bars[0].postfix[-1]["converged"] == f"{int(plain.converged.sum())}/3"
    timed = mj.train_batch(keys, mdp, cfg, eval_every=None, progress=True, **kw)
    assert [p["iterations"] for p in bars[1].postfix] == [N] * 3
    assert bars[1].n == 3 * N
    assert np.array_equal(
        timed.q, mj.train_batch(keys, mdp, cfg, eval_every=None, **kw).q
    )


def test_progress_must_be_a_bool():
    env, mdp, _ = world()
    cfg = mj.AgentConfig(algorithm="q_learning")
    with pytest.raises(TypeError, match="progress must be a bool"):
        mj.train(jax.random.PRNGKey(0), mdp, cfg, progress="yes")
    with pytest.raises(TypeError, match="progress must be a bool"):
        mj.train_batch(jax.random.PRNGKey(0)[None], mdp, cfg, progress=1)


def test_the_train_command_shows_the_bar_with_progress(bars, capsys):
    argv = ["train", "--size", "5x5", "--algorithm", "q_learning", "--seeds", "2"]
    argv += ["--max-iterations", "200", "--eval-every", "50", "--default-xla"]
    assert cli.main([*argv, "--progress"]) == 0
    (bar,) = bars
    assert bar.closed and bar.total == bar.n == 2 * 200
    assert bar.postfix[0] == {"iterations": 0, "converged": "0/2"}
