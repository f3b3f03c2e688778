"""Trajectory distributions: every draw feasible, seeds split, bad ranges refused by name."""

import gymnasium as gym
import numpy as np
import pytest

import cspr_gym  # noqa: F401
from cspr_gym.core.distributions import (
    TRAJECTORY_SEED_SETS,
    TrajectoryDistribution,
    held_out_trajectory_seeds,
    trajectory_seed,
)
from cspr_gym.core.feedforward import inverse_dynamics
from cspr_gym.envs.tracking import PLANT_SEED_SETS

ELLIPSES = {"mu1": [0.6, 1.2], "mu2": [0.3, 0.8], "alpha": [0.0, 3.14159], "mu_zc": [0.0, 0.5]}
# the figure-eight's cross lobe slackens a cable past mu2 ~ 0.1 at the pendulum frequency
EIGHTS = {"mu2": [0.02, 0.3]}


def _min_tension(ref):
    t = np.linspace(0, ref.duration + ref.trajectory.period, 6001)
    return inverse_dynamics(ref.robot, ref.sample(t)).tension.min()


def test_every_draw_is_feasible_and_in_range_and_redraws_are_counted():
    dist = TrajectoryDistribution("figure-eight", EIGHTS, {"omega_rad_s": None})
    redraws = []
    for seed in range(40):
        ref, params, n = dist.draw(seed)
        assert 0.02 <= params["mu2"] <= 0.3 and ref.trajectory.mu2 == params["mu2"]
        assert ref.trajectory.omega_rad_s is None  # the fixed parameter stays fixed
        assert _min_tension(ref) > 0  # the exact tensions, on a grid of their own
        redraws.append(n)
    assert max(redraws) > 0  # part of these ranges is infeasible: those draws were redrawn
    again = dist.draw(7)
    assert again[1] == dist.draw(7)[1]  # one seed, one trajectory
    acc = dist.acceptance(40)
    assert 0 < acc["acceptance"] < 1 and acc["max_redraws"] == max(redraws)


def test_a_wholly_infeasible_distribution_is_refused():
    dist = TrajectoryDistribution("figure-eight", {"mu2": [0.4, 0.5]}, {"omega_rad_s": None})
    with pytest.raises(ValueError, match=r"200 draws for trajectory seed 3 were all refused .*narrow the ranges"):
        dist.draw(3)


def test_seed_sets_are_disjoint():
    sets = sorted(TRAJECTORY_SEED_SETS.values())
    assert all(a[1] <= b[0] for a, b in zip(sets, sets[1:]))
    rng = np.random.default_rng(0)
    lo, hi = TRAJECTORY_SEED_SETS["train"]
    assert all(lo <= trajectory_seed("train", rng) < hi for _ in range(100))
    test = held_out_trajectory_seeds(50, 0, "test")
    val = held_out_trajectory_seeds(50, 0, "validation")
    assert not set(test) & set(val) and all(TRAJECTORY_SEED_SETS["test"][0] <= s for s in test)
    assert held_out_trajectory_seeds(50, 1, "test")[0] == test[-1] + 1
    assert TRAJECTORY_SEED_SETS == PLANT_SEED_SETS  # the same split, a generator of its own


@pytest.mark.parametrize("family, ranges, fixed, words", [
    ("ellipse", {"mu3": [0, 1]}, {}, ["'mu3' is not a numeric design parameter of 'ellipse'", "mu1"]),
    ("natural-combined", {"direction": [0, 1]}, {}, ["'direction' is not a numeric design parameter"]),
    ("ellipse", {"mu1": [1.2, 0.6]}, {}, ["trajectory_distribution['mu1'] high must be in [1.2, inf)", "0.6"]),
    ("ellipse", {"mu1": 1.0}, {}, ["trajectory_distribution['mu1'] must be [low, high]", "1.0"]),
    ("ellipse", {"mu1": [0, float("inf")]}, {}, ["trajectory_distribution['mu1'] high must be finite"]),
    ("ellipse", {}, {}, ["must be a non-empty dict"]),
    ("ellipse", {"mu1": [0.6, 1.2]}, {"mu1": 1.0}, ["both set ['mu1']"]),
    ("spiral", {"mu1": [0, 1]}, {}, ["unknown trajectory 'spiral'"]),
])
def test_bad_ranges_are_refused_by_name(family, ranges, fixed, words):
    with pytest.raises(ValueError) as err:
        TrajectoryDistribution(family, ranges, fixed)
    for w in words:
        assert w in str(err.value)


def test_the_env_draws_per_episode_and_observes_the_parameters():
    env = gym.make("cspr_gym/Ellipse-v0", trajectory_distribution=ELLIPSES, transition_periods=3, periods=1,
                   base_controller="task_pi").unwrapped
    layout = [name for name, *_ in env.observation_layout]
    assert layout[-2:] == ["base_correction", "trajectory_parameters"] and env.observation_space.shape == (39 + 6 + 4,)
    obs, info = env.reset(seed=0, options={"trajectory_seed": 2_000_005})
    ref_p = env.table.p.copy()
    assert info["trajectory_seed"] == 2_000_005 and set(info["trajectory_parameters"]) == set(ELLIPSES)
    dist = TrajectoryDistribution("ellipse", ELLIPSES, {}, 3)
    np.testing.assert_allclose(obs[-4:], dist.scaled(info["trajectory_parameters"]), atol=1e-6)
    assert np.all(np.abs(obs[-4:]) <= 1)
    e = env.reference.trajectory
    assert (e.mu1, e.mu2, e.alpha, e.mu_zc) == tuple(info["trajectory_parameters"][k] for k in ("mu1", "mu2", "alpha",
                                                                                               "mu_zc"))
    obs2, info2 = env.reset(seed=1)
    assert TRAJECTORY_SEED_SETS["train"][0] <= info2["trajectory_seed"] < TRAJECTORY_SEED_SETS["train"][1]
    assert not np.array_equal(env.table.p, ref_p)
    for _ in range(3):
        _, _, term, trunc, step_info = env.step(np.zeros(6))
        assert not term and step_info["position_error_mm"] < 20
    env.reset(seed=5, options={"trajectory_seed": 2_000_005})
    np.testing.assert_array_equal(env.table.p, ref_p)


def test_distribution_keywords_refused_where_they_mean_nothing():
    with pytest.raises(ValueError, match="trajectory_seeds='test' picks drawn trajectories, but this env has no"):
        gym.make("cspr_gym/Ellipse-v0", trajectory_seeds="test")
    with pytest.raises(ValueError, match="trajectory_seeds must be one of"):
        gym.make("cspr_gym/Ellipse-v0", trajectory_distribution=ELLIPSES, trajectory_seeds="holdout")
    env = gym.make("cspr_gym/Ellipse-v0").unwrapped
    with pytest.raises(ValueError, match="trajectory_seed=3 picks a drawn trajectory, but this env has no"):
        env.reset(options={"trajectory_seed": 3})


def test_nominal_scores_the_generalist_on_the_specialists_trajectory():
    env = gym.make("cspr_gym/Ellipse-v0", trajectory_distribution=ELLIPSES, trajectory_nominal=True,
                   transition_periods=3, periods=1).unwrapped
    _, info = env.reset(seed=0, options={"trajectory_seed": 2_000_001})  # a seed changes nothing here
    assert info["trajectory_seed"] is None
    assert info["trajectory_parameters"] == {"mu1": 1.0, "mu2": 0.6, "alpha": pytest.approx(np.pi / 4), "mu_zc": 0.4}
    special = gym.make("cspr_gym/Ellipse-v0", transition_periods=3, periods=1).unwrapped
    np.testing.assert_array_equal(env.table.p, special.table.p)  # the paper's ellipse itself
    with pytest.raises(ValueError, match=r"the nominal 'ellipse' has \{'mu1': 1.0\} outside"):
        gym.make("cspr_gym/Ellipse-v0", trajectory_distribution={"mu1": [0.1, 0.5]}, trajectory_nominal=True)
    with pytest.raises(ValueError, match="trajectory_nominal=True scores a generalist .* no trajectory_distribution"):
        gym.make("cspr_gym/Ellipse-v0", trajectory_nominal=True)


@pytest.mark.parametrize("name", ["ellipse_family", "combined_family"])
def test_shipped_family_agents_score_held_out_pairs(name):
    """The family agents load and are scored on test plant i with test trajectory i, every
    controller on the same pair; the policy's observation carries the drawn parameters."""
    from cspr_gym.evaluation.evaluate import evaluate
    from cspr_gym.training.agents import load_agent, shipped_agent_dir

    folder = shipped_agent_dir(name)
    model, _, cfg, _ = load_agent(folder)
    drawn = cfg["zoo"]["env_kwargs"]["trajectory_distribution"]
    assert model.observation_space.shape[0] == 39 + 6 + len(drawn)
    rep = evaluate(str(folder), episodes=2, env_overrides={"periods": 1, "transition_periods": 3})
    assert rep["trajectory_seeds"] == [2_000_000, 2_000_001] == rep["plant_seeds"]
    assert rep["policy"]["rms_position_mm"] > 0 and set(rep["controllers"]) == {"feedforward", "task_pi",
                                                                                 "repetitive", "policy"}


def test_a_generalist_against_its_specialist_on_the_nominal_trajectory(capsys):
    from cspr_gym.cli import main
    from cspr_gym.training.agents import shipped_agent_dir

    short = ["--set", "periods=1", "--set", "transition_periods=3", "--episodes", "2"]
    family, special = str(shipped_agent_dir("ellipse_family")), str(shipped_agent_dir("ellipse"))
    assert main(["evaluate", family, *short, "--set", "trajectory_nominal=true", "--against", special]) == 0
    out = capsys.readouterr().out
    assert "against" in out.splitlines()[1] and "policy_vs_against: RMS ratio" in out
    assert main(["evaluate", family, *short, "--against", special]) == 2  # drawn trajectories: not the same motion
    assert "tracks another trajectory than this agent's env" in capsys.readouterr().err
