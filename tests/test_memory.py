"""observe_last_period: the observation repeats the errors and action of one period earlier."""

import gymnasium as gym
import numpy as np
import pytest

import cspr_gym  # noqa: F401
from cspr_gym.control.observation import OBS_DIM, observation_slice
from cspr_gym.envs.tracking import LAST_PERIOD_ENTRIES
from cspr_gym.training.agents import observation_space_for

SHORT = {"transition_periods": 3, "periods": 1}


def test_the_entries_are_those_of_one_period_earlier():
    env = gym.make("cspr_gym/Combined-v0", observe_last_period=True, base_controller="task_pi", **SHORT).unwrapped
    names = [n for n, *_ in env.observation_layout]
    assert names[-4:] == [f"{n}_last_period" for n in LAST_PERIOD_ENTRIES]
    assert env.observation_space.shape == (OBS_DIM + 6 + 18,)
    P = round(env.reference.trajectory.period / env.dt)
    assert env._period_steps == P == 123  # 2.457 s at 50 Hz, to the nearest step
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=0)
    seen = [obs]
    for _ in range(P + 10):
        seen.append(env.step(rng.uniform(-0.3, 0.3, 6))[0])
    now = np.concatenate([seen[5][observation_slice(n)] for n in LAST_PERIOD_ENTRIES])
    np.testing.assert_array_equal(seen[P + 5][OBS_DIM + 6:], now)  # written out entry by entry
    np.testing.assert_array_equal(seen[P - 1][OBS_DIM + 6:], 0.0)  # nothing before the first period
    assert np.abs(now).max() > 0
    # the rest of the observation is the env's without the option
    plain = gym.make("cspr_gym/Combined-v0", base_controller="task_pi", **SHORT).unwrapped
    o2, _ = plain.reset(seed=0)
    np.testing.assert_array_equal(o2, seen[0][:OBS_DIM + 6])


def test_the_trainer_knows_the_space():
    zoo = {"env_kwargs": {"observe_last_period": True}}
    space, _ = observation_space_for(zoo)
    assert space.shape == (OBS_DIM + 18,)
    with pytest.raises(ValueError, match="observe_last_period must be True or False; got 1"):
        gym.make("cspr_gym/Ellipse-v0", observe_last_period=1)
