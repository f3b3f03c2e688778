"""What every entry of CONTROLLERS must do: a new controller gets these checks by its entry alone."""

import gymnasium as gym
import numpy as np
import pytest

import cspr_gym  # noqa: F401
from cspr_gym.cli import make_parser
from cspr_gym.control.controllers import CONTROLLERS, make_controller

SHORT = {"periods": 1}  # the default transition: the shipped ILC table fits it


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_controller_contract(name):
    cls = CONTROLLERS[name]
    assert cls.name == name and cls.__doc__
    assert set(cls.tuning_grid) <= set(cls.gain_names)  # cspr tune searches gains the class takes
    env = gym.make("cspr_gym/Ellipse-v0", **SHORT).unwrapped
    ctrl = make_controller(name, env.control_context())
    runs = []
    for _ in range(2):  # reset() makes the run repeat exactly
        obs, _ = env.reset(seed=0, options={"plant_seed": 5})
        ctrl.reset()
        actions = []
        for _ in range(60):
            a = ctrl(obs)
            assert a.shape == (6,) and np.all(np.abs(a) <= 1)
            actions.append(a)
            obs = env.step(a)[0]
        runs.append(np.array(actions))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[0]).max() > 0  # it acts


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_every_controller_is_a_choice_of_every_command(name):
    parser = make_parser()
    assert parser.parse_args(["tune", name, "ellipse"]).controller == name
    sub = parser._subparsers._group_actions[0].choices
    for command in ("evaluate", "compare"):
        helps = " ".join(a.help or "" for a in sub[command]._actions)
        assert name in helps, command
    env = gym.make("cspr_gym/Ellipse-v0", base_controller=name, **SHORT).unwrapped  # a base under the residual
    assert env.observation_layout[-1][0] == "base_correction"
