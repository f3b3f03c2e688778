"""What every entry of CONTROLLERS must do: a new controller gets these checks by its entry alone."""

import pathlib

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


def test_a_controller_registered_in_process_is_a_column_of_every_table_and_plot(monkeypatch, tmp_path):
    """The recipe of docs/controllers.md: a class and one line in CONTROLLERS, nothing else. The
    dummy (the PI at half gain, its own colour) is then a base of the env, a choice of `cspr tune`,
    a column of compare's, evaluate's and robustness's tables and a line of each plot."""
    import cspr_gym.control.controllers as controllers
    import cspr_gym.plotting as plotting
    from cspr_gym.control.classical import TaskSpacePI
    from cspr_gym.evaluation.evaluate import compare_controllers, evaluate, format_table
    from cspr_gym.evaluation.robustness import format_robustness, parse_vary, plot_robustness, robustness
    from cspr_gym.evaluation.scoreboard import column_color

    class HalfPI(TaskSpacePI):
        """The task-space PI at half its proportional gain (a test's dummy)."""

        name = "half_pi"
        color = "tab:purple"

        def __init__(self, context, **gains):
            super().__init__(context, **{"kp": 0.1, **gains})

    monkeypatch.setitem(controllers.CONTROLLERS, "half_pi", HalfPI)
    assert column_color("half_pi") == "tab:purple"
    env = gym.make("cspr_gym/Ellipse-v0", base_controller="half_pi", **SHORT).unwrapped
    assert env.observation_layout[-1][0] == "base_correction"
    assert make_parser().parse_args(["tune", "half_pi", "ellipse"]).controller == "half_pi"
    lines = {}

    def capture(fig, path):  # each plot's lines, by label, with their colours
        for ax in fig.axes:
            for line in ax.get_lines():
                lines.setdefault(pathlib.Path(path).name, {})[line.get_label()] = line.get_color()

    monkeypatch.setattr(plotting, "save_figure", capture)
    short = {"periods": 1}
    rep = compare_controllers("cspr_gym/Ellipse-v0", short, episodes=1, plot_dir=str(tmp_path / "plots"))
    assert "half_pi" in rep["controllers"] and "half_pi_vs_feedforward" in rep["comparisons"]
    assert "half_pi" in format_table(rep).splitlines()[0]
    assert lines["tracking_error.png"]["half_pi"] == "tab:purple"
    rep = evaluate("agents/ellipse", episodes=1, env_overrides=short)
    assert "half_pi" in rep["controllers"] and "policy_vs_half_pi" in rep["comparisons"]
    rob = robustness("agents/ellipse", parse_vary(["kp=100"]), episodes=1, env_overrides=short)
    assert all("half_pi" in row["controllers"] for row in rob["rows"])
    assert "half_pi" in format_robustness(rob)
    plot_robustness(rob, str(tmp_path / "rob.png"))
    assert lines["rob.png"]["half_pi"] == "tab:purple"

