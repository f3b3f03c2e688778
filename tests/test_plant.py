"""The MuJoCo plant against independent computations: statics, slack, wrapped lengths, drums."""

import math
import pathlib
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from cspr_gym.control.baseline import baseline_setpoints, reference_table
from cspr_gym.control.budget import baseline_run, ideal_open_loop_rms_mm
from cspr_gym.control.rollout import reset_plant_to_reference, run
from cspr_gym.core.feedforward import inverse_dynamics_arrays
from cspr_gym.core.orientation import quaternion_to_matrix, tilt_torsion_quaternion
from cspr_gym.core.robot import Robot
from cspr_gym.core.trajectories import FAMILIES, Ellipse, TransitionFromRest
from cspr_gym.plant.config import RANDOMIZATION_RANGES, SOURCE_NAMES, PlantConfig, randomize
from cspr_gym.plant.mjcf import DRUM_RAIL, FREE_LENGTH_OFFSET, default_model_texts
from cspr_gym.plant.plant import CablePlant

ROOT = pathlib.Path(__file__).resolve().parents[1]
ROBOT = Robot.prototype()
POSE = (np.array([0.15, -0.1, -1.4]), tilt_torsion_quaternion(0.4, 0.2))


def static_tension(p, quat):
    Q = quaternion_to_matrix(quat)
    z = np.zeros((1, 3))
    return inverse_dynamics_arrays(ROBOT, p, Q[None], z, z, z).tension[0]


def cable_wrench(plant, tension):
    """Net force and moment about the CM of the given tensions along B_j -> A_j, computed from
    the robot data (not from MuJoCo)."""
    p, Q = plant.position.copy(), plant.rotation
    f_tot, m_tot = np.zeros(3), np.zeros(3)
    for j in range(6):
        A = p + Q @ ROBOT.a[j]
        e = (ROBOT.b[j] - A) / np.linalg.norm(ROBOT.b[j] - A)
        f_tot += tension[j] * e
        m_tot += np.cross(A - p, tension[j] * e)
    return f_tot, m_tot


@pytest.mark.parametrize("condition", ["ideal", "sources_off", "elasticity"])
def test_static_tendon_forces_equal_commands_and_balance_gravity(condition):
    plant = CablePlant(config=PlantConfig.condition(condition))
    p, quat = POSE
    T = static_tension(p, quat)
    plant.reset(p, quat, tension=T)
    if plant.ideal:
        plant.step(T)
    np.testing.assert_allclose(plant.cable_tension, T, rtol=1e-9, atol=1e-12)
    f, m = cable_wrench(plant, plant.cable_tension)
    np.testing.assert_allclose(f + ROBOT.mass * np.array([0, 0, -9.81]), 0, atol=1e-6)
    np.testing.assert_allclose(m, 0, atol=1e-7)
    plant.servo(np.tile(T, (250, 1)), *(np.zeros((250, 6)),) * 2, 0.0, 0.0)  # 0.5 s held
    assert np.linalg.norm(plant.position - p) < 2e-4


def test_slack_cable_carries_no_force():
    plant = CablePlant(config=PlantConfig.condition("elasticity"))
    p, quat = POSE
    plant.reset(p, quat, tension=static_tension(p, quat))
    plant.data.qpos[plant._idx[19]] += 0.05  # pay 5 cm more of cable 1 out
    import mujoco

    mujoco.mj_forward(plant.model, plant.data)
    assert plant.cable_tension[0] == 0.0
    assert plant.cable_tension[1:].min() > 0.1
    ideal = CablePlant(config=PlantConfig.condition("ideal"))
    ideal.reset(p, quat)
    res = ideal.step([-1.0, 0.5, 0.5, 0.5, 0.5, 0.5])
    assert res.tension[0, 0] == 0.0 and res.slack[0]


def swivel_pulley_length(A, B, r):
    """Cable coming down the vertical through B, around a pulley of radius r tangent to that
    vertical at B (centre at B + r h, h the horizontal direction to A), to A: arc + tangent."""
    h = A[:2] - B[:2]
    dh = np.linalg.norm(h)
    a_h, a_z = dh, A[2] - B[2]  # A in the pulley plane, origin at B
    cx = r
    dx, dz = a_h - cx, a_z
    D = math.hypot(dx, dz)
    tangent = math.sqrt(D * D - r * r)
    # point of contact T on the circle: (T - c) . (A - T) = 0, on the far side of the bend
    ang_A = math.atan2(dz, dx)
    ang_T = ang_A - math.acos(r / D)  # clockwise from A's direction, the cable leaves under the pulley
    wrap = (math.pi - ang_T) % (2 * math.pi)  # from B (angle pi) around the bottom to T
    wrap = 2 * math.pi - wrap if wrap > math.pi else wrap
    return r * wrap + tangent


def test_wrapped_cable_length_against_geometry():
    cfg = PlantConfig.condition("pulleys", pulley_radius=(0.02, 0.015, 0.012, 0.018, 0.015, 0.03))
    plant = CablePlant(config=cfg)
    rng = np.random.default_rng(0)
    import mujoco

    for _ in range(30):
        p = np.r_[rng.uniform(-1.3, 1.3, 2), rng.uniform(-2.3, -0.7)]
        quat = tilt_torsion_quaternion(rng.uniform(-3, 3), rng.uniform(-0.8, 0.8))
        plant.reset(p, quat, tension=np.full(6, 0.5))
        plant.data.qpos[plant._idx[19:25]] = 0.0
        mujoco.mj_forward(plant.model, plant.data)
        Q = quaternion_to_matrix(quat)
        for j in range(6):
            A = p + Q @ ROBOT.a[j]
            expect = DRUM_RAIL + swivel_pulley_length(A, ROBOT.b[j], cfg.pulley_radius[j])
            assert abs(plant.tendon_length[j] - expect) < 1e-9
            straight = DRUM_RAIL + np.linalg.norm(A - ROBOT.b[j])
            assert plant.tendon_length[j] > straight - 1e-12  # a pulley never shortens the path


def test_pulley_changes_length_by_millimetres_over_the_ellipse():
    cfg = PlantConfig.condition("pulleys")
    plant = CablePlant(config=cfg)
    import mujoco

    traj = Ellipse()
    s = traj.sample(np.linspace(0, traj.period, 200))
    diff, hand = [], []
    for i in range(len(s)):
        plant.reset(s.p[i], s.quat[i], tension=np.full(6, 0.5))
        plant.data.qpos[plant._idx[19:25]] = 0.0
        mujoco.mj_forward(plant.model, plant.data)
        A = s.p[i] + ROBOT.a @ s.Q[i].T
        hand.append([swivel_pulley_length(A[j], ROBOT.b[j], cfg.pulley_radius[j]) for j in range(6)])
        diff.append(plant.tendon_length - DRUM_RAIL - ROBOT.cable_lengths(s.p[i], s.Q[i]))
    # the change over the period, against the pulley geometry by hand
    hand = np.array(hand) - ROBOT.cable_lengths(s.p, s.Q)
    np.testing.assert_allclose(np.ptp(np.array(diff), axis=0), np.ptp(hand, axis=0), atol=1e-9)
    assert np.ptp(hand, axis=0).max() > 1e-3  # millimetres: not a rounding-level effect


def test_elastic_stretch_and_damping_act_on_stretch_only():
    """Reset with the platform moving fast: the drums reel at the cable rate, so the stretch
    rate is zero and the tension is exactly EA stretch / free length, with no damping force."""
    cfg = PlantConfig.condition("elasticity", EA_damping=5.0)
    plant = CablePlant(config=cfg)
    p, quat = POSE
    T = static_tension(p, quat)
    plant.reset(p, quat, v=(1.2, -0.8, 0.5), omega=(0.3, 0.1, -0.2), tension=T)
    np.testing.assert_allclose(plant.cable_tension, T, rtol=1e-9)
    stretch = plant.tendon_length - (DRUM_RAIL + FREE_LENGTH_OFFSET)  # = path length - free length
    np.testing.assert_allclose(500.0 * stretch / plant.free_length(), T, rtol=1e-9)


def test_drum_reflected_inertia_and_winding_error():
    cfg = PlantConfig.condition("spools", drum_inertia=(2e-5,) * 6, drum_friction=(0.0,) * 6,
                                winding_scale=(0.01,) * 6, winding_amplitude=(0.0,) * 6)
    plant = CablePlant(config=cfg)
    p, quat = POSE
    plant.reset(p, quat, tension=np.zeros(6))
    plant.data.qpos[plant._idx[19:25]] += 0.3  # all cables slack: the drums are free
    import mujoco

    mujoco.mj_forward(plant.model, plant.data)
    u = np.full(6, 1.0)  # 1 N at the drum: torque 0.015 N m
    v0 = plant.data.qvel[plant._idx[25:31]].copy()
    plant.step(u)
    accel = (plant.data.qvel[plant._idx[25:31]] - v0) / plant.control_dt
    m_d = 2e-5 / 0.015**2
    np.testing.assert_allclose(accel, -(0.015 * 1.0 / (0.015 * 1.01)) / m_d, rtol=1e-12)  # free drum: exact
    # the encoder is blind to the 1% winding scale: 10 cm paid out reads as 10 cm / 1.01
    plant.reset(p, quat, tension=static_tension(p, quat))
    l0, _ = plant.measured_cable_length()
    plant.data.qpos[plant._idx[19:25]] += 0.1
    l1, _ = plant.measured_cable_length()
    np.testing.assert_allclose(l1 - l0, 0.1 / 1.01, rtol=1e-9)


@pytest.mark.parametrize("name", list(FAMILIES))
def test_ideal_plant_open_loop_first_period_within_2mm(name):
    assert ideal_open_loop_rms_mm(TransitionFromRest(FAMILIES[name]())) < 2.0


@pytest.mark.parametrize("name", list(FAMILIES))
def test_ideal_plant_baseline_within_1mm(name):
    m = baseline_run(TransitionFromRest(FAMILIES[name]()), PlantConfig.condition("ideal"), periods=3)
    assert m["rms_position_mm"] < 1.0 and m["slack_time_s"] == 0 and not m["diverged"]


def test_each_error_source_raises_the_error():
    ref = TransitionFromRest(Ellipse())
    rms = {c: baseline_run(ref, randomize(PlantConfig.condition(c), 0) if c != "ideal"
                           else PlantConfig.condition(c), periods=1)["rms_position_mm"]
           for c in ("ideal", *SOURCE_NAMES, "all")}
    for c in (*SOURCE_NAMES, "all"):
        assert rms[c] > 3 * rms["ideal"], rms


def test_randomisation_reproducible_and_in_range():
    base = PlantConfig()
    a, b, c = randomize(base, 7), randomize(base, 7), randomize(base, 8)
    assert a == b and a != c
    for name, (lo, hi) in RANDOMIZATION_RANGES.items():
        vals = np.asarray(getattr(a, name))
        assert np.all((vals >= lo) & (vals <= hi)), name
    narrow = randomize(base, 7, {"EA": (490.0, 510.0)})
    assert all(490 <= v <= 510 for v in narrow.EA) and narrow.pulley_radius == a.pulley_radius


def test_a_new_config_sets_the_same_constants_as_mujoco_on_a_fresh_mjdata():
    """set_config refreshes MuJoCo's constants (mj_setConst) on a scratch MjData the plant keeps:
    after configs in turn, mj_setConst on a fresh MjData changes no array of the model."""
    import mujoco

    plant = CablePlant(config=randomize(PlantConfig(), 1))
    for seed in (2, 3, 4):
        plant.set_config(randomize(PlantConfig(), seed))
    m = plant.model
    arrays = [n for n in dir(mujoco.MjModel) if not n.startswith("_") and isinstance(getattr(m, n, None), np.ndarray)]
    assert "body_subtreemass" in arrays and "dof_invweight0" in arrays and len(arrays) > 100
    before = {n: getattr(m, n).copy() for n in arrays}
    stat = m.stat.meaninertia, m.stat.meanmass, m.stat.meansize
    mujoco.mj_setConst(m, mujoco.MjData(m))
    for n in arrays:
        assert np.array_equal(getattr(m, n), before[n], equal_nan=True), n
    assert (m.stat.meaninertia, m.stat.meanmass, m.stat.meansize) == stat


def test_no_nan_under_random_commands():
    rng = np.random.default_rng(0)
    plant = CablePlant(config=randomize(PlantConfig(), 3))
    p, quat = POSE
    plant.reset(p, quat, tension=static_tension(p, quat))
    for _ in range(1000):
        plant.step(rng.uniform(-3, 3, 6))
    assert np.all(np.isfinite(plant.data.qpos)) and np.all(np.isfinite(plant.data.qvel))


def test_baseline_run_records_consistent_metrics():
    ref = TransitionFromRest(Ellipse())
    cfg = PlantConfig.condition("ideal")
    plant = CablePlant(config=cfg)
    table = reference_table(ref, plant.control_dt, 500)
    sp = baseline_setpoints(table, cfg.nominal_EA)
    reset_plant_to_reference(plant, table, cfg.nominal_EA)
    ro = run(plant, table, sp)
    assert len(ro.t) == 500 and ro.tension.shape == (500, 6)
    np.testing.assert_allclose(plant.position, table.p[500], atol=1e-3)


@pytest.mark.parametrize("kw, msg", [
    (dict(EA=-5.0), r"EA must be in \(0, 100000\]; got -5"),
    (dict(EA=1e300), r"EA must be in \(0, 100000\]; got 1e\+300"),
    (dict(drum_inertia=1.0), r"drum_inertia must be in \(0, 0.001\]; got 1"),
    (dict(pulley_radius=-0.01), r"pulley_radius must be in \[0, 0.1\]; got -0.01"),
    (dict(fidelity="perfect"), "fidelity must be 'ideal' or 'realistic'; got 'perfect'"),
    (dict(EA=(500.0, 500.0)), r"EA must be a number or 6 numbers \(one per cable\); got shape \(2,\)"),
])
def test_bad_plant_parameters(kw, msg):
    with pytest.raises(ValueError, match=msg):
        PlantConfig(**kw)


def test_unknown_condition_and_missing_model_file(tmp_path):
    with pytest.raises(ValueError, match="unknown plant condition 'wind'; choose one of"):
        PlantConfig.condition("wind")
    with pytest.raises(FileNotFoundError, match="model_path .*nope.xml' does not exist"):
        CablePlant(model_path=str(tmp_path / "nope.xml"))
    bad = tmp_path / "bad.xml"
    bad.write_text('<mujoco><worldbody><body name="platform"><freejoint name="platform"/>'
                   '<geom size="0.1"/></body></worldbody></mujoco>')
    with pytest.raises(ValueError, match="lacks tendon 'cable1'"):
        CablePlant(model_path=str(bad))
    with pytest.raises(ValueError, match="control_dt must be a whole multiple of the physics timestep"):
        CablePlant(control_dt=0.0013)
    with pytest.raises(ValueError, match="unknown randomisation parameter"):
        randomize(PlantConfig(), 1, {"gravity": (1, 2)})
    with pytest.raises(ValueError, match="command must be finite"):
        CablePlant().step([0, 0, np.nan, 0, 0, 0])


def test_committed_model_files_equal_the_generator():
    for name, text in default_model_texts().items():
        assert (ROOT / "models" / "cspr" / name).read_text() == text, name


def test_model_sites_are_the_robot_data():
    tree = ET.parse(ROOT / "models" / "cspr" / "cspr.xml")
    sites = {s.get("name"): np.array(s.get("pos").split(), float) for s in tree.iter("site")
             if s.get("name") and s.get("pos")}
    for j in range(6):
        np.testing.assert_allclose(sites[f"B{j + 1}"], ROBOT.b[j], atol=1e-9)
        np.testing.assert_allclose(sites[f"A{j + 1}"], ROBOT.a[j], atol=1e-9)
    body = next(b for b in tree.iter("body") if b.get("name") == "platform")
    inertial = body.find("inertial")
    assert float(inertial.get("mass")) == ROBOT.mass
    np.testing.assert_allclose(np.array(inertial.get("diaginertia").split(), float), ROBOT.inertia)


def test_shipped_model_loads_as_plant():
    plant = CablePlant(model_path=str(ROOT / "models" / "cspr" / "scene.xml"))
    p, quat = POSE
    plant.reset(p, quat, tension=static_tension(p, quat))
    np.testing.assert_allclose(plant.cable_tension, static_tension(p, quat), rtol=1e-9)


def test_residual_tension_floor_cuts_only_the_residual():
    """One drive step from one state, with and without a residual: the command is the
    baseline's plus -kp dl - kd dr, except where that residual would take it below
    min(floor, baseline command); there it is exactly that bound, and the step is flagged.
    On the ideal plant the command is the tension, so no cable falls below the bound."""
    p, quat = POSE
    T = static_tension(p, quat)
    plant = CablePlant(config=PlantConfig.condition("ideal"))
    kp, kd = 150.0, 12.0
    ff = np.tile(T, (1, 1))
    lengths = ROBOT.cable_lengths(p, quaternion_to_matrix(quat))[None]

    def run(dl, dr, floor):
        plant.reset(p, quat, tension=T)
        return plant.servo(ff, lengths, np.zeros((1, 6)), kp, kd, dl, dr, floor)

    base = run(None, None, None)
    dl = np.array([[0.004, -0.004, 0.0, 0.02, 0.001, 0.0]])  # pay out 4 mm, take in 4 mm, ... [m]
    dr = np.array([[0.0, 0.0, 0.1, 0.0, 0.0, 0.0]])
    free = run(dl, dr, None)
    u_res = -kp * dl[0] - kd * dr[0]
    np.testing.assert_allclose(free.command[0], base.command[0] + u_res, atol=1e-12)
    assert not free.offset_limited.any()
    floor = 0.5 * T.min()
    cut = run(dl, dr, floor)
    bound = np.minimum(floor, base.command[0])
    expect = np.where(u_res < 0, np.maximum(base.command[0] + u_res, bound), base.command[0] + u_res)
    np.testing.assert_allclose(cut.command[0], expect, atol=1e-12)
    assert (expect != base.command[0] + u_res).any() and cut.offset_limited[0]
    assert (cut.tension[0] >= bound - 1e-9).all()
    np.testing.assert_array_equal(run(np.zeros((1, 6)), np.zeros((1, 6)), floor).command, base.command)
    with pytest.raises(ValueError, match="command_floor_N must be a finite number of newtons >= 0 or None; got nan"):
        plant.servo(ff, lengths, np.zeros((1, 6)), kp, kd, dl, dr, float("nan"))
    with pytest.raises(ValueError, match=r"length_offset must have shape \(1, 6\)"):
        plant.servo(ff, lengths, np.zeros((1, 6)), kp, kd, dl[:, :3], dr, None)


_CACHED_STEP = r"""
import json
import numpy as np
import gymnasium as gym
import cspr_gym
from cspr_gym.envs import tracking, vector
from cspr_gym.plant import drive_loop
env = gym.make("cspr_gym/Ellipse-v0", periods=1, transition_periods=3)
env.reset(seed=0)
obs = env.step(np.zeros(6, np.float32))[0]  # the env's one-call step, the drive loop inside
tension = env.unwrapped.plant.step(np.full(6, 1.0)).tension  # the drive loop's own kernel
venv = gym.make_vec("cspr_gym/Ellipse-v0", num_envs=2, vectorization_mode="vector_entry_point", periods=1,
                    transition_periods=3)
venv.reset(seed=0)
batch = venv.step(np.zeros((2, 6), np.float32))[0]  # the batch's one call per thread, its typed List of arguments
kernels = (tracking.advance_held, drive_loop.run_servo, vector.advance_copies, vector._held_list, vector._held_set)
print(json.dumps({"hits": [sum(k.stats.cache_hits.values()) for k in kernels],
                  "misses": [sum(k.stats.cache_misses.values()) for k in kernels],
                  "obs": obs.tolist(), "tension": tension.tolist(), "batch": batch.tolist()}))
"""


@pytest.mark.slow  # compiles every kernel from cold in a cache folder of its own: about a minute of 2 cores
def test_the_drive_loop_is_cached_on_disk_and_a_cached_kernel_steps_the_same(tmp_path):
    """The drive loop calls mj_step through an address it is given, not one compiled in, so a
    second process loads it from numba's cache, and the loaded kernel steps as the compiled one;
    so do the batched env's kernels (its step of many copies, the typed List it holds their
    arguments in: numba's own methods of a typed List would compile anew in every process)."""
    import json
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    runs = [json.loads(subprocess.run([sys.executable, "-c", _CACHED_STEP], capture_output=True, text=True,
                                      check=True, env=env).stdout.strip().splitlines()[-1]) for _ in range(2)]
    assert runs[0]["misses"] == [1] * 5 and runs[0]["hits"] == [0] * 5  # compiled in the first process
    assert runs[1]["hits"] == [1] * 5 and runs[1]["misses"] == [0] * 5  # loaded from the cache in the second
    assert all(runs[0][key] == runs[1][key] for key in ("obs", "tension", "batch"))


def test_every_kernel_of_the_package_is_checked_against_the_whole_package():
    """A cached kernel keeps its compiled copy of the kernels it calls in other files, so numba's
    check of its own file alone would keep a stale copy after an edit elsewhere: every kernel of
    cspr_gym is stamped with the digest of all the package's files (cspr_gym/kernel_cache.py)."""
    from cspr_gym import kernel_cache
    from cspr_gym.control import classical
    from cspr_gym.core import feedforward
    from cspr_gym.envs import tracking, vector
    from cspr_gym.plant import drive_loop

    kernels = [tracking._advance, tracking._after_drive, tracking.advance_held, classical.base_step,
               drive_loop.run_servo, vector._spin, vector.advance_copies, vector._held_list,
               feedforward._inverse_dynamics_kernel]
    for kernel in kernels:
        assert kernel._cache._impl.locator.get_source_stamp() == kernel_cache.package_digest(), kernel
    import numba

    @numba.njit(cache=True)
    def elsewhere(x):  # a kernel of another file (this test's): numba's own check, its file's hash
        return x

    assert elsewhere._cache._impl.locator.get_source_stamp() != kernel_cache.package_digest()
