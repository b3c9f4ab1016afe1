"""The training loop's hot loop runs `step.TRIP` iterations per loop trip for
Q-learning and Dyna-Q; one iteration per trip (the plain loop) is the oracle:
the results must be bitwise the same, across block boundaries and with a
remainder of iterations that does not fill a trip."""

import jax
import numpy as np
import pytest

import mfpt_jax as mj
from mfpt_jax.agents import step


# Dyna-Q: its trip body holds Q-learning's step and the replays (Q-learning runs
# the same loop with no replays).
@pytest.mark.parametrize("algorithm", ["dyna_q"])
def test_several_iterations_per_trip_equal_the_plain_loop_bitwise(
    algorithm, monkeypatch
):
    assert step.TRIP > 1
    env = mj.GridWorld.random((6, 6), obstacle_density=0.2, seed=1)
    mdp = env.to_mdp(gamma=0.95)
    cfg = mj.AgentConfig(algorithm=algorithm, planning_steps=3)
    # 2 blocks and an odd remainder; odd evaluation points cut trips short.
    kw = dict(max_iterations=step.BLOCK + 1001, eval_every=777, target=env.goal)

    def run():
        jax.clear_caches()  # TRIP is read when the loop is traced
        return mj.train(jax.random.key(5), mdp, cfg, **kw)

    fast = run()
    monkeypatch.setattr(step, "TRIP", 1)
    plain = run()
    assert int(fast.iterations) == int(plain.iterations) == kw["max_iterations"]
    np.testing.assert_array_equal(np.asarray(fast.q), np.asarray(plain.q))
    np.testing.assert_array_equal(fast.curve_iterations, plain.curve_iterations)
    np.testing.assert_array_equal(fast.curve_gap, plain.curve_gap)
    np.testing.assert_array_equal(fast.trials, plain.trials)
    if algorithm == "dyna_q":
        np.testing.assert_array_equal(fast.model.counts, plain.model.counts)
