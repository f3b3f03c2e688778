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
from cspr_gym.envs import PLANT_SEED_SETS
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
    assert env.observation_space.shape == (39,)  # the README table: 3+3+3+3+2+1+6+6+6+6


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


def test_episode_protocol():
    """step() before reset() and after termination is refused; reset() starts a new episode."""
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, divergence_mm=0.5).unwrapped
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        env.step(np.zeros(6, np.float32))
    env.reset(seed=0)
    for _ in range(500):
        *_, term, _, info = env.step(np.ones(6, np.float32))
        if term:
            break
    assert term and info["termination_reason"] == "diverged"
    with pytest.raises(RuntimeError, match=r"after the episode terminated \(diverged\)"):
        env.step(np.zeros(6, np.float32))
    env.reset(seed=0)
    env.step(np.zeros(6, np.float32))


def test_an_action_of_exactly_one_keeps_its_observation_in_bounds():
    """The range rule is |a| <= 1 exactly, everywhere: a full action is an in-space observation."""
    env = gym.make("cspr_gym/Ellipse-v0", periods=1).unwrapped
    env.reset(seed=0)
    obs, _, term, _, _ = env.step(np.ones(6, np.float32))
    assert not term and env.observation_space.contains(obs) and np.all(obs[33:] == 1.0)


def test_sustained_slack_is_per_cable():
    """The runs are per cable: cables 1 and 2 slack in turn keep some cable slack at every drive
    step for 12 steps, yet neither has a run over 4; a run carries over whole slack env steps."""
    from cspr_gym.envs.tracking import slack_runs

    flags = np.zeros((12, 6), bool)
    flags[0:4, 0] = flags[3:7, 1] = flags[7:12, 0] = True
    runs = np.zeros(6, np.int64)
    for step in (flags[0:6], flags[6:12]):  # two env steps of 6 drive steps
        runs = slack_runs(runs, step)
    np.testing.assert_array_equal(runs, [5, 0, 0, 0, 0, 0])
    assert flags.any(axis=1).all()
    np.testing.assert_array_equal(slack_runs(runs, np.ones((6, 6), bool)), [11, 6, 6, 6, 6, 6])
    # in the env: one cable paid out 80 mm stays slack until max_slack_s ends the episode
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, fidelity="ideal", action_scale_mm=80.0, max_slack_s=0.15,
                   divergence_mm=1e4).unwrapped
    env.reset(seed=0)
    a = np.zeros(6, np.float32)
    a[0] = 1.0
    steps = 0
    while steps < 60:
        *_, term, _, info = env.step(a)
        steps += 1
        if term:
            break
    assert info["termination_reason"] == "sustained_slack" and info["cable_slack_time_s"][0] == pytest.approx(0.02)
    assert steps >= 0.15 / 0.02


def test_nan_state_terminates_and_mujoco_warnings_reach_the_user(tmp_path, monkeypatch):
    """A state gone bad ends the episode as "nan" with a zero observation and reward -1; MuJoCo's
    warnings are counted in info and logged (its own log file lands in the working folder, here
    a temporary one, never the repository)."""
    monkeypatch.chdir(tmp_path)
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, fidelity="ideal").unwrapped
    env.reset(seed=0)
    env.data.qvel[:] = np.inf
    with pytest.warns(UserWarning, match="MuJoCo warned"):
        obs, reward, term, trunc, info = env.step(np.zeros(6, np.float32))
    assert info["mujoco_warnings"] >= 1
    assert term and info["termination_reason"] == "nan" and reward == -1.0 and not obs.any()


def test_observation_entries_by_hand_from_mujoco_state():
    """Each observation entry recomputed here from MuJoCo's qpos/qvel and the analytic core's
    reference sample (ideal plant, no noise, where the encoder is the geometric cable length),
    with SciPy's rotations for the orientation error: nothing of the env's own observation code."""
    from scipy.spatial.transform import Rotation

    from cspr_gym.core.feedforward import inverse_dynamics

    env = gym.make("cspr_gym/Combined-v0", periods=1, fidelity="ideal", position_noise_mm=0.0,
                   orientation_noise_deg=0.0, velocity_noise=0.0, length_noise_mm=0.0).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    steps = 299
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-0.5, 0.5, 6).astype(np.float32))
    t = steps * env.dt
    ref = env.reference.sample(np.array([t]))
    qpos, qvel = env.data.qpos, env.data.qvel  # the free joint is the model's only joint
    p, quat, v, w = qpos[0:3], qpos[3:7], qvel[0:3], qvel[3:6]
    R = Rotation.from_quat(quat, scalar_first=True)
    R_ref = Rotation.from_quat(ref.quat[0], scalar_first=True)
    np.testing.assert_allclose(obs[0:3], 1000 * (p - ref.p[0]), atol=1e-3)
    np.testing.assert_allclose(obs[3:6], np.degrees((R_ref.inv() * R).as_rotvec()), atol=1e-4)
    np.testing.assert_allclose(obs[6:9], v - ref.p_dot[0], atol=1e-6)
    np.testing.assert_allclose(obs[9:12], w - ref.omega[0], atol=1e-5)
    omega = env.reference.trajectory.omega
    np.testing.assert_allclose(obs[12:14], [np.cos(omega * t), np.sin(omega * t)], atol=1e-6)
    assert obs[14] == pytest.approx(min(t / env.reference.duration, 1.0), abs=1e-6)
    robot = env.reference.robot
    np.testing.assert_allclose(obs[15:21], inverse_dynamics(robot, ref).tension[0], rtol=1e-5)
    lengths = np.linalg.norm(p[:, None] + R.as_matrix() @ robot.a.T - robot.b.T, axis=0)
    np.testing.assert_allclose(obs[21:27], lengths, atol=1e-6)
    np.testing.assert_allclose(obs[27:33], 1000 * (lengths - robot.cable_lengths(ref.p[0], ref.Q[0])), atol=1e-3)
