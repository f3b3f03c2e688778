"""The Gymnasium environments: checkers, baseline equivalence, determinism, errors, rendering."""

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cspr_gym
from cspr_gym.control.rollout import reset_plant_to_reference
from cspr_gym.envs import OBSERVATION_LAYOUT, PLANT_SEED_SETS
from cspr_gym.plant.config import randomize
from cspr_gym.plant.plant import CablePlant

ALL_IDS = list(cspr_gym.ENV_IDS) + [cspr_gym.GENERAL_ENV_ID]


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_checkers_pass_without_warnings(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id, periods=1)
        check_env(env.unwrapped, skip_render_check=True)  # "human" would abort a headless process
        sb3_check_env(env.unwrapped, warn=True)
        env.close()
    assert [str(w.message) for w in caught] == []


def test_model_dt_and_spaces():
    env = gym.make("cspr_gym/Ellipse-v0").unwrapped
    assert env.dt == pytest.approx(0.02)
    assert env.model.opt.timestep == 0.0005
    assert env.action_space.shape == (6,) and env.action_space.dtype == np.float32
    assert env.observation_space.shape == (sum(n for _, n, _, _, _ in OBSERVATION_LAYOUT),)


def test_zero_action_reproduces_the_baseline_bit_for_bit():
    env = gym.make("cspr_gym/Combined-v0", periods=1).unwrapped
    env.reset(seed=5)
    seed = env.plant_seed
    infos = []
    for _ in range(env.n_steps):
        *_, info = env.step(np.zeros(6, np.float32))
        infos.append(info)
    qpos_env = env.data.qpos.copy()
    plant = CablePlant(env.reference.robot, env.base_config, control_dt=env.plant.control_dt)
    plant.set_config(randomize(env.base_config, seed))
    reset_plant_to_reference(plant, env.table, env.base_config.nominal_EA)
    sp = env.setpoints
    res = plant.servo(sp.ff, sp.length, sp.rate, sp.kp, sp.kd)
    np.testing.assert_array_equal(plant.data.qpos, qpos_env)
    k = np.arange(1, env.n_steps + 1) * env.drive_steps - 1
    err = 1000 * np.linalg.norm(res.pose[k, :3] - env.table.p[k + 1], axis=1)
    np.testing.assert_array_equal(err, [i["position_error_mm"] for i in infos])


def test_same_seed_same_actions_same_episode():
    def episode(seed):
        env = gym.make("cspr_gym/Ellipse-v0", periods=1)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(200):
            obs, r, *_ = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            out.append(np.r_[obs, r])
        return np.concatenate(out)

    np.testing.assert_array_equal(episode(3), episode(3))
    assert not np.array_equal(episode(3), episode(4))


def test_plant_seed_sets_are_disjoint():
    ranges = sorted(PLANT_SEED_SETS.values())
    assert all(a[1] <= b[0] for a, b in zip(ranges[:-1], ranges[1:]))
    for name, (lo, hi) in PLANT_SEED_SETS.items():
        env = gym.make("cspr_gym/Ellipse-v0", periods=1, plant_seeds=name).unwrapped
        seeds = {env.reset(seed=i)[1]["plant_seed"] for i in range(10)}
        assert all(lo <= s < hi for s in seeds) and len(seeds) > 5
    assert env.reset(options={"plant_seed": 42})[1]["plant_seed"] == 42


def test_reward_terms_in_info_and_truncation():
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, transition_periods=0)
    env.reset(seed=0)
    n = env.unwrapped.n_steps
    for i in range(n):
        obs, r, term, trunc, info = env.step(np.zeros(6, np.float32))
        terms = [v for k, v in info.items() if k.startswith("reward_")]
        assert r == pytest.approx(sum(terms)) and len(terms) == 5
        assert not term and trunc == (i == n - 1)
    for key in ("position_error_mm", "orientation_error_deg", "tension_min_N", "slack_time_s",
                "residual_limited_time_s"):
        assert key in info
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step(np.zeros(6, np.float32))


def test_terminates_on_divergence_and_sustained_slack():
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, divergence_mm=0.5)
    env.reset(seed=0)
    for _ in range(500):
        *_, term, trunc, info = env.step(np.ones(6, np.float32))
        if term:
            break
    assert term and info["termination_reason"] == "diverged"
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, action_scale_mm=300, max_slack_s=0.05, divergence_mm=1e4)
    env.reset(seed=0)
    for _ in range(500):
        *_, term, trunc, info = env.step(np.ones(6, np.float32))
        if term:
            break
    assert term and info["termination_reason"] == "sustained_slack"


@pytest.mark.filterwarnings("ignore:.*render_mode='ascii'")
@pytest.mark.parametrize("kwargs, err, msg", [
    (dict(colour="red"), TypeError, "unexpected keyword argument 'colour'"),
    (dict(w_position=-1.0), ValueError, "w_position must be a finite number >= 0; got -1.0"),
    (dict(control_rate_hz=0), ValueError, "control_rate_hz must be a finite number > 0; got 0"),
    (dict(control_rate_hz=30), ValueError, r"drive_rate_hz \(500\) must be a whole multiple of control_rate_hz \(30\)"),
    (dict(trajectory="spiral"), ValueError, "unknown trajectory 'spiral'"),
    (dict(residual_tension_floor_N="0.1"), ValueError,
     "residual_tension_floor_N must be a finite number of newtons or None; got '0.1'"),
    (dict(tension_margin_N=0.0), ValueError, "tension_margin_N must be a finite number > 0; got 0.0"),
    (dict(w_tension_margin=-2.0), ValueError, "w_tension_margin must be a finite number >= 0; got -2.0"),
    (dict(plant_seeds="holdout"), ValueError, "plant_seeds must be one of"),
    (dict(render_mode="ascii"), ValueError, "render_mode must be None, 'human' or 'rgb_array'"),
    (dict(trajectory="ellipse", trajectory_params={"mu1": 2.5}), ValueError, r"condition \(69\)"),
])
def test_bad_kwargs(kwargs, err, msg):
    with pytest.raises(err, match=msg):
        gym.make(cspr_gym.GENERAL_ENV_ID, **kwargs)


@pytest.mark.parametrize("action, msg", [
    ([0, 0, np.nan, 0, 0, 0], "action must be finite"),
    ([0, 0, 1.5, 0, 0, 0], r"action must lie in the action space \[-1, 1\]\^6"),
    ([0, 0, 0], r"action must have shape \(6,\)"),
])
def test_bad_actions(action, msg):
    env = gym.make("cspr_gym/Ellipse-v0", periods=1).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=msg):
        env.step(np.array(action, np.float64))


def test_rgb_array_render_headless():
    env = gym.make("cspr_gym/Combined-v0", periods=1, render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    env.step(np.zeros(6, np.float32))
    img = env.render()
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8 and img.std() > 5
    env.close()


def test_pickle_and_subprocess_vectorisation():
    env = gym.make("cspr_gym/Ellipse-v0", periods=1).unwrapped
    clone = pickle.loads(pickle.dumps(env))
    o1, _ = env.reset(seed=1)
    o2, _ = clone.reset(seed=1)
    np.testing.assert_array_equal(o1, o2)
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # "module:id" makes each worker import cspr_gym (which registers the ids) before gym.make
    venv = make_vec_env("cspr_gym:cspr_gym/Ellipse-v0", n_envs=2, vec_env_cls=SubprocVecEnv,
                        env_kwargs={"periods": 1})
    venv.reset()
    obs, rew, done, info = venv.step(np.zeros((2, 6), np.float32))
    assert obs.shape == (2, venv.observation_space.shape[0]) and np.all(np.isfinite(rew))
    venv.close()


def test_tension_floor_and_margin_penalty():
    """The floor keeps a pay-out correction from slackening cables: with every cable paid out
    by the full 10 mm (1.5 N less command at kp = 150 N/m), the unguarded env goes slack and
    the guarded one limits the residual instead. The margin term is -w mean(max(0, 1 - T_min /
    margin)): with a margin far above every tension it is -w (1 - mean T_min / margin)."""
    kw = dict(periods=1, randomize=False)
    runs = {}
    for floor in (None, 0.1):
        env = gym.make("cspr_gym/Ellipse-v0", residual_tension_floor_N=floor, w_tension_margin=2.0,
                       tension_margin_N=1e4, **kw).unwrapped
        env.reset(seed=0)
        slack = limited = 0.0
        for _ in range(100):
            _, _, term, _, info = env.step(np.ones(6, np.float32))
            slack += info["slack_time_s"]
            limited += info["residual_limited_time_s"]
            assert -2.0 <= info["reward_tension_margin"] <= -2.0 * (1 - info["tension_max_N"] / 1e4)
            assert info["reward_tension_margin"] >= -2.0 * (1 - info["tension_min_N"] / 1e4)
            if term:
                break
        runs[floor] = slack, limited
    assert runs[None][0] > 0.0 and runs[None][1] == 0.0
    assert runs[0.1][1] > 0.0 and runs[0.1][0] < runs[None][0]
    env = gym.make("cspr_gym/Ellipse-v0", **kw).unwrapped
    env.reset(seed=0)
    assert env.step(np.zeros(6, np.float32))[4]["reward_tension_margin"] == 0.0
