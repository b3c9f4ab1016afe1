"""Sutton & Barto's Dyna maze (Example 8.1, Fig. 8.2): 9 x 6, 4 actions, reward 1
on entering the goal and 0 otherwise, gamma 0.95, epsilon 0.1, alpha 0.1,
episodes from the start, Q initialised to 0.

The reference is the book's published behaviour: the first episode is a random
search of a few hundred steps (no value is known before the goal is first
reached, so with random greedy ties the walk is a random walk), and more planning
makes the following episodes shorter (Fig. 8.2: n = 0 slowest, then 5, then 50).
With lowest-index ties the first episode never ends (every greedy step is N).
"""

from __future__ import annotations

import functools

import jax
import numpy as np

import mfpt_jax as mj

SEEDS = 16
CAP = 20_000  # steps after which an episode would be cut off
STEPS = 6_000
EVERY = 5


@functools.cache
def maze():
    env = mj.GridWorld.dyna_maze()
    return env, env.to_mdp(gamma=0.95)


def config(n, **kw):
    return mj.AgentConfig(
        algorithm="q_learning" if n == 0 else "dyna_q",
        planning_steps=n,
        epsilon=0.1,
        alpha=0.1,
        start_mode="start",
        max_trial_steps=CAP,
        **kw,
    )


@functools.cache
def episode_starts(n):
    """int [SEEDS, E]: iteration at which episode e (1-based) starts, to within
    EVERY steps, over a run that never stops early (v_star is set above the
    optimum, so no evaluation point counts as optimal)."""
    env, mdp = maze()
    res = mj.train_batch(
        jax.random.split(jax.random.key(0), SEEDS),
        mdp,
        config(n),
        start=env.start,
        target=env.goal,
        max_iterations=STEPS,
        eval_every=EVERY,
        v_star=mj.optimal_values(mdp) + 1.0,
    )
    ct, ci = np.asarray(res.curve_trials), np.asarray(res.curve_iterations)

    def start_of(i, e):
        ok = ct[i] >= e
        return int(ci[i][np.argmax(ok)]) if ok.any() else STEPS

    return np.array([[start_of(i, e) for e in range(1, 12)] for i in range(SEEDS)])


def test_the_first_episode_is_a_random_search_of_hundreds_of_steps():
    first = episode_starts(0)[:, 1]  # episode 2 starts when episode 1 ended
    assert np.all(first < STEPS), first  # every seed reached the goal
    assert 100 <= np.median(first) <= 3_000, first
    # Nothing is learned before the goal is first reached: the first episode is
    # the same walk whatever the planning.
    np.testing.assert_array_equal(episode_starts(50)[:, 1], first)


def test_more_planning_makes_the_next_episodes_shorter_as_in_fig_8_2():
    """Median steps of episodes 2..10 (book: n = 0 hundreds per episode, n = 5
    and 50 close to the 14-step shortest path within a few episodes)."""
    later = {
        n: np.median(episode_starts(n)[:, 10] - episode_starts(n)[:, 1])
        for n in (0, 5, 50)
    }
    assert later[0] > 3 * later[5], later
    assert later[5] > 1.3 * later[50], later
    assert later[50] >= 9 * 14  # no episode is shorter than the shortest path
