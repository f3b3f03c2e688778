"""The Gymnasium environments: checkers, baseline equivalence, determinism, errors, rendering."""

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cspr_gym
from cspr_gym.control.baseline import baseline_setpoints, reference_table
from cspr_gym.control.rollout import reset_plant_to_reference
from cspr_gym.core.trajectories import Combined, TransitionFromRest
from cspr_gym.envs import PLANT_SEED_SETS
from cspr_gym.plant.config import PlantConfig, randomize
from cspr_gym.plant.plant import CablePlant

ALL_IDS = list(cspr_gym.ENV_IDS) + list(cspr_gym.ENV_VERSIONS) + [cspr_gym.GENERAL_ENV_ID]


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_checkers_pass_without_warnings(env_id):
    with warnings.catch_warnings():  # Gymnasium's registry says Combined-v0 has a -v1: not the checkers' concern
        warnings.filterwarnings("ignore", message=".*is out of date", category=DeprecationWarning)
        env = gym.make(env_id, periods=1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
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
    """The env with a zero action is the baseline streamed alone, set-points built here from the
    reference and the plant's nominal values (not the env's own tables)."""
    env = gym.make("cspr_gym/Combined-v0", periods=1).unwrapped
    env.reset(seed=5)
    seed = env.plant_seed
    infos = []
    for _ in range(env.n_steps):
        *_, info = env.step(np.zeros(6, np.float32))
        infos.append(info)
    qpos_env = env.data.qpos.copy()
    reference = TransitionFromRest(Combined(), n_periods=4)
    cfg = PlantConfig()
    plant = CablePlant(reference.robot, cfg, control_dt=0.002)
    plant.set_config(randomize(cfg, seed))
    n = int(round((reference.duration + Combined().period) / 0.02)) * 10
    table = reference_table(reference, 0.002, n)
    sp = baseline_setpoints(table, cfg.nominal_EA, cfg.nominal_drum_mass, kp=150.0, kd=12.0)
    reset_plant_to_reference(plant, table, cfg.nominal_EA)
    res = plant.servo(sp.ff, sp.length, sp.rate, sp.kp, sp.kd)
    np.testing.assert_array_equal(plant.data.qpos, qpos_env)
    k = np.arange(1, env.n_steps + 1) * 10 - 1
    err = 1000 * np.linalg.norm(res.pose[k, :3] - table.p[k + 1], axis=1)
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


def test_reward_is_the_documented_formula_and_the_episode_truncates():
    """The reward recomputed from the README's formula, with the errors read off MuJoCo's state
    and the analytic reference (not from info): w_p exp(-(e_p/5 mm)^2) + w_o exp(-(e_o/1 deg)^2)
    - w_a |a - a_prev|^2 - w_s (slack drive steps / drive steps) - w_m mean(max(0, 1 - T_min/m)).
    The margin term needs each drive step's tension, so it is checked exactly where the whole
    step stays above the margin (term 0) and bounded elsewhere."""
    from scipy.spatial.transform import Rotation

    w = dict(w_position=0.7, w_orientation=0.4, w_action_rate=0.2, w_slack=1.5, w_tension_margin=0.3)
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, transition_periods=0, tension_margin_N=0.2, **w).unwrapped
    env.reset(seed=0)
    n = env.n_steps
    rng = np.random.default_rng(1)
    prev = np.zeros(6)
    exact = bounded = slack = 0
    for i in range(n):
        a = rng.uniform(-0.1, 0.1, 6).astype(np.float32) if i % 3 else np.zeros(6, np.float32)
        obs, r, term, trunc, info = env.step(a)
        ref = env.reference.sample(np.array([(i + 1) * env.dt]))
        qpos = env.data.joint("platform").qpos  # the free joint's [x, y, z, qw, qx, qy, qz]
        e_p = 1000 * np.linalg.norm(qpos[0:3] - ref.p[0])
        e_o = np.degrees(np.linalg.norm((Rotation.from_quat(ref.quat[0], scalar_first=True).inv()
                                         * Rotation.from_quat(qpos[3:7], scalar_first=True)).as_rotvec()))
        slack_steps = round(info["slack_time_s"] / env.plant.control_dt)
        slack += slack_steps > 0
        formula = (0.7 * np.exp(-(e_p / 5.0) ** 2) + 0.4 * np.exp(-(e_o / 1.0) ** 2)
                   - 0.2 * float(np.sum((a.astype(float) - prev) ** 2)) - 1.5 * slack_steps / env.drive_steps)
        prev = a.astype(float)
        if info["tension_min_N"] >= 0.2:
            assert r == pytest.approx(formula, rel=1e-9, abs=1e-9)
            exact += 1
        else:
            worst = 0.3 * (1 - max(info["tension_min_N"], 0.0) / 0.2)
            assert formula - worst - 1e-9 <= r < formula
            bounded += 1
        assert not term and trunc == (i == n - 1)
    assert exact > 10 and bounded > 10 and slack > 5  # every branch seen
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


def _zero_action_rms_mm(env, seed=0):
    env.reset(seed=seed)
    errors, done = [], False
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(6, np.float32))
        errors.append(info["position_error_mm"])
        done = term or trunc
    return float(np.sqrt(np.mean(np.square(errors))))


def test_ideal_fidelity_and_sources_switched_off():
    """fidelity="ideal" is the paper's plant, fixed (no draw, no plant seed), tracked by the
    baseline within the 1 mm bound; each error source is switched by its keyword, as in the
    error budget's conditions, and the pulleys are in the model only when switched on."""
    import mujoco

    ideal = gym.make("cspr_gym/Ellipse-v0", periods=1, fidelity="ideal").unwrapped
    assert ideal.base_config == PlantConfig.condition("ideal") and not ideal.randomize
    assert ideal.reset(seed=3)[1]["plant_seed"] is None
    assert _zero_action_rms_mm(ideal) < 1.0
    for name, (e, p, s) in (("sources_off", (False, False, False)), ("elasticity", (True, False, False)),
                            ("pulleys", (False, True, False)), ("spools", (False, False, True))):
        env = gym.make("cspr_gym/Ellipse-v0", periods=1, elasticity=e, pulleys=p, spools=s).unwrapped
        assert env.base_config == PlantConfig.condition(name), name
        n_pulleys = sum(mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, f"pulley{j}") >= 0 for j in range(1, 7))
        assert n_pulleys == (6 if p else 0), name
    off = gym.make("cspr_gym/Ellipse-v0", periods=1, elasticity=False, pulleys=False, spools=False).unwrapped
    on = gym.make("cspr_gym/Ellipse-v0", periods=1).unwrapped
    assert _zero_action_rms_mm(off) < 1.0 < _zero_action_rms_mm(on)


def test_plant_seeds_as_a_list():
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, plant_seeds=[7, 11]).unwrapped
    drawn = {env.reset(seed=i)[1]["plant_seed"] for i in range(20)}
    assert drawn == {7, 11}
    env.reset(seed=0, options={"plant_seed": 7})
    assert env.plant.config == randomize(env.base_config, 7)


def test_closed_form_feedforward_on_the_periodic_phase():
    """closed_form=True: the paper's closed form on the periodic phase, the exact solve during the
    transition. For the ellipse the closed form (68) is exact, so the set-points equal the exact
    ones to rounding; for the combined motion it is the paper's approximation, within 2%."""
    for traj, exact_cf in (("ellipse", True), ("combined", False)):
        kw = dict(trajectory=traj, periods=1, fidelity="ideal")
        exact = gym.make("cspr_gym/Tracking-v0", **kw).unwrapped
        cf = gym.make("cspr_gym/Tracking-v0", closed_form=True, **kw).unwrapped
        t_mid = exact.table.t[:-1] + exact.table.dt / 2
        periodic = t_mid >= exact.reference.duration
        np.testing.assert_array_equal(cf.setpoints.ff[~periodic], exact.setpoints.ff[~periodic])
        rel = np.abs(cf.setpoints.ff[periodic] / exact.setpoints.ff[periodic] - 1).max()
        assert (rel < 1e-9) if exact_cf else (1e-4 < rel < 0.02), (traj, rel)


def test_the_compiled_slack_runs_are_slack_runs():
    """The env's step counts each cable's slack run in a kernel (_cable_slack); slack_runs, in
    numpy, is its reference: the same runs and per-cable counts over random slack flags."""
    from cspr_gym.envs.tracking import _cable_slack, slack_runs

    rng = np.random.default_rng(4)
    runs, compiled = np.zeros(6, np.int64), np.zeros(6, np.int64)
    for _ in range(300):
        cable = rng.random((10, 6)) < rng.choice([0.0, 0.3, 0.9, 1.0])
        flags = np.zeros((10, 9))
        flags[:, 3:] = cable
        flags[:, 0] = cable.any(axis=1)
        steps = int(flags[:, 0].sum())
        want = slack_runs(runs, cable) if steps else np.zeros(6, np.int64)
        counts = _cable_slack(flags, steps, compiled)
        np.testing.assert_array_equal(compiled, want)
        np.testing.assert_array_equal(counts, cable.sum(axis=0))
        runs = want
    assert runs.max() > 10  # runs carried over whole slack env steps


def test_the_correction_is_ramped_over_the_env_step():
    """The README's ramp: over the n drive steps of an env step the length correction goes
    linearly from the previous action's to this one's, dl_i = prev + (i+1)/n (now - prev) (in m,
    action x action_scale_mm), with the rate (now - prev)/dt; no correction at all is none."""
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, action_scale_mm=8.0).unwrapped
    env.reset(seed=0)
    seen = []
    a1 = np.array([1, -1, 0.5, 0, 0.25, -0.5], np.float32)
    a2 = np.array([-1, 0, 0.5, 1, 0, 0], np.float32)
    for a in (np.zeros(6, np.float32), a1, a2):
        env.step(a)
        drives = env.last_drive_steps()  # what the drive loop was given
        seen.append((drives["length_offset_m"], drives["rate_offset_m_s"]))
    n, scale = env.drive_steps, 0.008
    frac = (np.arange(1, n + 1) / n)[:, None]
    assert not seen[0][0].any() and not seen[0][1].any()
    for (dl, dr), prev, now in ((seen[1], np.zeros(6), a1), (seen[2], a1, a2)):
        prev, now = prev.astype(float) * scale, now.astype(float) * scale
        np.testing.assert_allclose(dl, prev + frac * (now - prev), rtol=0, atol=1e-15)
        np.testing.assert_allclose(dr, np.broadcast_to((now - prev) / 0.02, (n, 6)), rtol=1e-12)


def _advance_in_parts(env, a, obs, row, noise):
    """CsprTrackingEnv.advance composed step by step in Python from the kernels it is made of
    (the correction, the ramp, the plant's drive(), _after_drive, the observation's extensions
    in Python with the base controller's own __call__, the termination rules): the reference
    that the one-call compiled step must equal bit for bit."""
    from cspr_gym.envs import tracking as T

    applied = np.empty(6)
    T._applied(a, env.residual_scale, env._base_action, env.base is not None, applied)
    if env.action_delay:
        chosen, applied = applied, env._pending[0].copy()
        env._pending[:-1] = env._pending[1:]
        env._pending[-1] = chosen
    sp, n, k0 = env.setpoints, env.drive_steps, env._k
    dl = dr = None
    ramp_dl, ramp_dr = np.zeros((n, 6)), np.zeros((n, 6))
    if T._ramp(applied, env._prev_applied, env.action_scale, env._ramp, env.dt, ramp_dl, ramp_dr):
        dl, dr = ramp_dl, ramp_dr
    i0 = k0 * n
    tension, flags, command, _ = env.plant.drive(sp.ff[i0:i0 + n], sp.length[i0:i0 + n], sp.rate[i0:i0 + n], sp.kp,
                                                 sp.kd, dl, dr, env.residual_floor)
    env._k = k = k0 + 1
    env._prev_applied[:] = applied
    pl = env.plant
    T._after_drive(pl._idx, pl._par, pl._scal, env.data.qpos, env.data.qvel, pl._b, pl._a, pl._q_state,
                   pl._q_scratch, pl._length, pl._rate, pl._r_eff, env._ref_p, env._ref_quat, env._ref_v,
                   env._ref_omega, env._ref_phase, env._ref_blend, env._ref_ff, env._ref_len, k, a,
                   env._prev_action, noise, env._noise_scale, obs[:T.OBS_DIM], tension, flags, command,
                   env._slack_run, env._warning_counts, env._warnings_seen, env._weights, env.position_scale,
                   env.orientation_scale, env.drive_steps, env.tension_margin, pl.control_dt, env.dt,
                   env._last_tension, row)
    env._extend_observation(obs)  # the base controller's Python __call__, the last period, preview, parameters
    code = T._status(obs, env.obs_bound, row[T.R_P_ERR], env.divergence_mm, int(row[T.R_WARNINGS]), env._slack_run,
                     env.max_slack_steps)
    if code == 1:
        row[T.R_REWARD] = -1.0
    row[T.R_TRUNCATED] = code == 0 and k >= env.n_steps
    row[T.R_STATUS] = code
    return code


@pytest.mark.parametrize("env_id, kwargs", [
    ("cspr_gym/Ellipse-v0", {"base_controller": "task_pi", "action_delay_steps": 2, "observe_last_period": True,
                             "preview_steps": [1, 5], "base_controller_kwargs": {"tension_floor_N": 0.05}}),
    ("cspr_gym/Ellipse-v0", {"base_controller": "repetitive", "base_controller_kwargs": {"smoothing": 1.0},
                             "residual_tension_floor_N": 0.5, "w_tension_margin": 0.5}),
    ("cspr_gym/Ellipse-v0", {"base_controller": "repetitive", "fidelity": "ideal", "divergence_mm": 6.0}),
    ("cspr_gym/Ellipse-v0", {"trajectory_distribution": {"mu1": [0.6, 1.2]}, "residual_scale": 0.5}),
    ("cspr_gym/Combined-v1", {"base_controller": "ilc", "divergence_mm": 4.0}),
])
def test_the_one_call_step_is_its_parts_composed_in_python_bit_for_bit(env_id, kwargs):
    """advance() (one compiled call: _advance) against the same step composed in Python of its
    kernels and the base controller's own __call__ (_advance_in_parts), on two envs of the same
    seed, through episodes' ends: observations, rows, reasons and the base's state identical."""
    # the ILC runs its table's own episode
    short = {} if kwargs.get("base_controller") == "ilc" else {"periods": 1, "transition_periods": 3}
    one, parts = (gym.make(env_id, **short, **kwargs).unwrapped for _ in range(2))
    rng = np.random.default_rng(7)
    ends = 0
    for env in (one, parts):
        env.reset(seed=5)
    for _ in range(700):
        a = rng.uniform(-1.0, 1.0, 6)
        noise = rng.standard_normal(18)
        obs1, obs2 = np.empty(one.obs_dim, np.float32), np.empty(parts.obs_dim, np.float32)
        row1, row2 = np.zeros(len(one._row)), np.zeros(len(parts._row))
        reason = one.advance(a, obs1, row1, noise.copy())
        code = _advance_in_parts(parts, a, obs2, row2, noise.copy())
        np.testing.assert_array_equal(obs1, obs2)
        np.testing.assert_array_equal(row1, row2)
        assert reason == cspr_gym.envs.tracking.REASONS[code]
        if one.base is not None:
            for name in ("integral", "filtered_rate", "_dl"):
                np.testing.assert_array_equal(getattr(one.base, name), getattr(parts.base, name))
            assert one.base.k == parts.base.k
            for name in ("memory", "errors"):
                if hasattr(one.base, name):
                    np.testing.assert_array_equal(getattr(one.base, name), getattr(parts.base, name))
        if code or row1[cspr_gym.envs.tracking.R_TRUNCATED]:
            ends += 1
            s = int(rng.integers(1000))
            np.testing.assert_array_equal(one.reset(seed=s)[0], parts.reset(seed=s)[0])
    assert ends >= 1
