"""GridWorldEnv after its episode ended: Gymnasium's convention (warn, stay put)."""

import warnings

import pytest

gym = pytest.importorskip("gymnasium")  # the optional `gym` extra

import mfpt_jax as mj  # noqa: E402
from mfpt_jax.envs import gymnasium as mg  # noqa: E402


def _ended_env():
    env = mg.GridWorldEnv(mj.GridWorld.from_ascii("SG"))
    env.reset(seed=0)
    obs, reward, terminated, truncated, _ = env.step(2)  # E: onto the goal
    assert (obs, reward, terminated, truncated) == (1, 100.0, True, False)
    return env


def test_step_after_termination_warns_once_and_stays_on_the_goal_with_reward_0():
    env = _ended_env()
    with pytest.warns(UserWarning, match=r"already returned terminated = True"):
        assert env.step(6) == (1, 0.0, True, False, {})  # W would leave the goal
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once per episode, like CartPole
        assert env.step(6) == (1, 0.0, True, False, {})


def test_reset_starts_a_new_episode_without_a_warning():
    env = _ended_env()
    env.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert env.step(2)[:3] == (1, 100.0, True)


def test_an_episode_reset_onto_the_goal_has_already_ended():
    env = mg.GridWorldEnv(mj.GridWorld.from_ascii("SG"))
    env.reset(options={"state": 1})
    with pytest.warns(UserWarning, match="reset"):
        assert env.step(6)[:3] == (1, 0.0, True)


def test_the_registered_env_with_gymnasiums_wrappers_keeps_the_convention():
    env = gym.make(mg.ENV_ID, world=mj.GridWorld.from_ascii("SG"))
    with pytest.raises(gym.error.ResetNeeded):  # OrderEnforcing: reset first
        env.step(2)
    env.reset(seed=0)
    assert env.step(2)[2] is True
    with pytest.warns(UserWarning, match="reset"):
        assert env.step(2)[:3] == (1, 0.0, True)
