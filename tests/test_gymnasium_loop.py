"""The Gymnasium example (examples/gymnasium_loop.py), shortened: MFPT-Q learns
from FrozenLake-v1 (slippery) in a plain Python loop without a model.

Oracles: the environment's own transition table (read only here, never by the
agent) and the exact value of the learned greedy policy on it.
"""

from __future__ import annotations

import importlib.util
import pathlib

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

import mfpt_jax as mj  # noqa: E402

EXAMPLE = pathlib.Path(__file__).parents[1] / "examples" / "gymnasium_loop.py"


def load_example():
    spec = importlib.util.spec_from_file_location("gymnasium_loop", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_mfpt_q_learns_frozenlake_from_its_own_transitions_in_a_python_loop():
    ex = load_example()
    row = ex.run("FrozenLake", "mfpt_q", seed=0, episodes=300, plan_every=10)
    state = row["agent"]
    true = mj.TabularMDP.from_gymnasium(gym.make("FrozenLake-v1"), gamma=0.99)
    ns, prob = np.asarray(true.next_state), np.asarray(true.prob)
    succ = np.asarray(state.successors)
    S, A, K = succ.shape
    counts = np.asarray(state.table[..., 1 : 1 + K])
    # Every learned successor is a true one, every count sits in a named slot,
    # and the counts add up to the steps taken.
    for s, a in zip(*np.nonzero(counts.sum(-1) > 0), strict=True):
        real = set(ns[s, a][prob[s, a] > 0])
        named = succ[s, a][succ[s, a] >= 0]
        assert set(named) <= real and len(set(named)) == len(named)
        assert np.all(counts[s, a][succ[s, a] < 0] == 0)
    assert int(counts.sum()) == row["steps"] and not row["overflow"]
    # Terminal states were learned from the episode ends: holes and the goal.
    learned_terminal = np.asarray(state.terminal)
    assert learned_terminal[15] and np.all(np.asarray(true.terminal)[learned_terminal])
    assert row["plans"] == row["episodes"] // 10
    # The greedy policy is close to optimal: exact success probabilities on the
    # true table (gamma 1), against value iteration's.
    success = mj.TabularMDP.from_gymnasium(gym.make("FrozenLake-v1"), gamma=1.0)
    pi = np.asarray(state.table[..., 0]).argmax(1)
    v = np.asarray(mj.policy_evaluation(success, pi))
    v_opt = np.asarray(mj.optimal_values(success))
    assert v[0] >= 0.9 * v_opt[0] > 0.7
