"""The fifth family, added through the registry alone: a figure-eight that has no closed form.

Its kinematics are checked against the lemniscate written out by hand; its feasibility rests on
the exact tension check alone (the Newton-Euler residual of those tensions and the MuJoCo plant
driven by them open loop are checked for every family in test_feedforward.py and test_plant.py).
"""

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import cspr_gym
from cspr_gym.cli import main
from cspr_gym.core.errors import InfeasibleTrajectoryError
from cspr_gym.core.feasibility import assert_feasible, exact_tension_check
from cspr_gym.core.feedforward import closed_form_stiffness
from cspr_gym.core.trajectories import FAMILIES, FigureEight, TransitionFromRest, make_trajectory
from cspr_gym.core.workspace import in_static_workspace


def test_is_the_lemniscate_by_hand():
    tr = FigureEight(alpha=0.4, mu1=0.5, mu2=0.08, omega_rad_s=2.0, z_s=-1.4)
    t = np.linspace(0, 5, 37)
    x_, y_ = 0.5 * np.sin(2.0 * t), 0.08 * np.sin(4.0 * t)  # along and across the long axis
    ca, sa = math.cos(0.4), math.sin(0.4)
    s = tr.sample(t)
    np.testing.assert_allclose(s.p[:, 0], ca * x_ - sa * y_, atol=1e-15)
    np.testing.assert_allclose(s.p[:, 1], sa * x_ + ca * y_, atol=1e-15)
    np.testing.assert_allclose(s.p[:, 2], -1.4, atol=1e-15)
    ax, ay = -0.5 * 4.0 * np.sin(2.0 * t), -0.08 * 16.0 * np.sin(4.0 * t)
    np.testing.assert_allclose(s.p_ddot[:, 0], ca * ax - sa * ay, atol=1e-14)
    np.testing.assert_allclose(s.Q, np.broadcast_to(np.eye(3), (37, 3, 3)))
    assert tr.period == pytest.approx(math.pi)
    # it crosses its centre twice a period, once each way
    half = tr.sample([0.0, tr.period / 2])
    np.testing.assert_allclose(half.p, [[0, 0, -1.4], [0, 0, -1.4]], atol=1e-15)
    assert np.dot(half.p_dot[0], half.p_dot[1]) < 0


def test_registered_everywhere_by_its_class_alone():
    assert FAMILIES["figure-eight"] is FigureEight
    assert cspr_gym.ENV_IDS["cspr_gym/FigureEight-v0"] == "figure-eight"
    assert cspr_gym.env_id("figure-eight") == "cspr_gym/FigureEight-v0"
    assert make_trajectory("figure-eight", mu2=0.05, d=0.0).robot.d == 0.0
    env = gym.make("cspr_gym/FigureEight-v0", fidelity="ideal", transition_periods=3, periods=1)
    try:
        env.reset(seed=0)
        _, _, term, trunc, info = env.step(np.zeros(6))
        assert not term and not trunc and info["position_error_mm"] < 1.0
    finally:
        env.close()


def test_no_sufficient_condition_so_the_exact_check_decides():
    tr = FigureEight()
    assert tr.conditions() == []
    assert assert_feasible(TransitionFromRest(tr)) == []
    t, tension = exact_tension_check(TransitionFromRest(tr))
    assert tension.min() > 0.15  # the margin its docstring promises
    s = tr.sample(np.linspace(0, tr.period, 200, endpoint=False))
    assert (~in_static_workspace(tr.robot, s.p, s.Q)).mean() > 0.5  # beyond the static workspace
    with pytest.raises(InfeasibleTrajectoryError, match=r"figure-eight.*exact tension of cable \d is -"):
        assert_feasible(TransitionFromRest(FigureEight(mu2=0.3, omega_rad_s=None)))


def test_no_closed_form_is_refused_by_name():
    assert FigureEight().closed_form_stiffness(np.zeros(3)) is None
    with pytest.raises(ValueError, match="'figure-eight' has no closed-form stiffness"):
        closed_form_stiffness(FigureEight(), [0.0])
    with pytest.raises(ValueError, match="'figure-eight' has no closed-form stiffness"):
        gym.make("cspr_gym/FigureEight-v0", closed_form=True)


def test_report_says_what_it_lacks(capsys):
    assert main(["trajectory", "figure-eight", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["conditions"] == {} and rep["all_conditions_hold"] is None
    assert rep["closed_form_max_rel_error"] is None and rep["tension_min_N"] > 0.15
    assert main(["trajectory", "figure-eight"]) == 0
    out = capsys.readouterr().out
    assert "none in closed form for this family" in out and "closed form: none for this family" in out
