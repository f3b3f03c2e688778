"""Residual tracking of the paper's periodic trajectories on the MuJoCo plant.

The analytic baseline (exact feedforward tensions and stretch-compensated cable lengths,
tracked by the drives' 500 Hz PD loop) runs underneath; the policy adds a correction to the
drives' cable-length set-points. See docs/environment.md for the observation table,
the action, the reward and every keyword.
"""

from __future__ import annotations

import math
import os
import sys

import gymnasium as gym
import numba
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from cspr_gym.control.baseline import DRIVE_KD, DRIVE_KP, baseline_setpoints, reference_table
from cspr_gym.control.classical import NO_BASE_STEP as _NO_BASE
from cspr_gym.control.classical import ClockSlot, ControlContext, base_step
from cspr_gym.control.controllers import CONTROLLERS, FEEDFORWARD, base_controllers, default_gains, make_controller
from cspr_gym.control.observation import (  # noqa: F401  (OBS_DIM, OBS_BOUND, observation_bound: the env's public names)
    BASE_CORRECTION_ENTRY,
    OBS_BOUND,
    OBS_DIM,
    OBS_OFFSET,
    OBSERVATION_LAYOUT,
    observation_bound,
)
from cspr_gym.control.rollout import reset_plant_to_reference
from cspr_gym.core.distributions import TRAJECTORY_SEED_SETS, TrajectoryDistribution, trajectory_seed
from cspr_gym.core.errors import check_int
from cspr_gym.core.feasibility import assert_feasible
from cspr_gym.core.orientation import relative_rotation_vector
from cspr_gym.core.trajectories import TransitionFromRest, make_trajectory
from cspr_gym.envs.keywords import (  # noqa: F401  (PLANT_SEED_SETS, MAX_*: the env's public names)
    MAX_ACTION_DELAY,
    MAX_PREVIEW_POINTS,
    MAX_PREVIEW_STEPS,
    MAX_RENDER_SIZE,
    PLANT_SEED_SETS,
    check_keywords,
    keyword_docstring,
)
from cspr_gym.kernel_cache import PackageLocator  # noqa: F401  (numba's cache of the kernels checked against the whole package)
from cspr_gym.plant import drive_loop
from cspr_gym.plant.config import SOURCE_NAMES, PlantConfig, randomization_ranges, randomize
from cspr_gym.plant.mjcf import TIMESTEP
from cspr_gym.plant.plant import CablePlant, command_floor

MAX_TABLE_ROWS = 2_000_000  # drive steps of an episode's reference table
MAX_PHYSICS_STEPS = 10**8  # MuJoCo steps of one episode (minutes of this machine; the default episode has 34,400)

# the kernel's offsets, from the layout (numba compiles module constants in)
_P, _O, _V, _W = (OBS_OFFSET[k] for k in ("position_error", "orientation_error", "velocity_error",
                                          "angular_velocity_error"))
_PH, _TR, _FF, _L = (OBS_OFFSET[k] for k in ("phase", "transition", "feedforward_tension", "cable_length"))
_LE, _PA = OBS_OFFSET["cable_length_error"], OBS_OFFSET["previous_action"]



def _check_human_render() -> None:
    """Refuse render_mode 'human' where no window can open: headless, MuJoCo's viewer would end
    the whole process in GLFW instead of raising (Gymnasium's check_env makes every mode of
    metadata, so headless it needs skip_render_check=True)."""
    if sys.platform == "linux" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise ValueError("render_mode 'human' needs a display, and this process has none (DISPLAY and "
                         "WAYLAND_DISPLAY are unset); use render_mode='rgb_array' (headless with MUJOCO_GL=egl)")
    try:
        import glfw

        ok = bool(glfw.init())
    except Exception:  # no GLFW library, or it cannot talk to the display
        ok = False
    if not ok:
        raise ValueError(f"render_mode 'human': GLFW cannot open a window on display "
                         f"{os.environ.get('DISPLAY') or os.environ.get('WAYLAND_DISPLAY')!r}; use "
                         "render_mode='rgb_array' (headless with MUJOCO_GL=egl)")


# what observe_last_period repeats from one period earlier: the errors a repetitive controller learns from
LAST_PERIOD_ENTRIES = ("position_error", "orientation_error", "cable_length_error", "previous_action")
_LAST_PERIOD_INDEX = np.concatenate([np.arange(OBS_OFFSET[name], OBS_OFFSET[name] + n)
                                     for name, n, *_ in OBSERVATION_LAYOUT if name in LAST_PERIOD_ENTRIES])


def observation_layout(base_controller: str = FEEDFORWARD, trajectory_parameters: int = 0,
                       last_period: bool = False, preview_steps=None) -> tuple:
    """The observation's entries for an env on this base: OBSERVATION_LAYOUT, plus the base's
    correction for a classical base, plus the same errors one period earlier for an env that
    observes its last period, plus the reference preview for an env with preview_steps, plus
    the drawn trajectory's parameters for an env with a trajectory_distribution (so the
    observation of the other envs never changes)."""
    layout = OBSERVATION_LAYOUT if base_controller == FEEDFORWARD else OBSERVATION_LAYOUT + (BASE_CORRECTION_ENTRY,)
    if last_period:
        layout += tuple((f"{name}_last_period", n, unit, bound, f"{name} one period earlier (0 in the first period)")
                        for name, n, unit, bound, _ in OBSERVATION_LAYOUT if name in LAST_PERIOD_ENTRIES)
    for h in preview_steps or ():
        layout += ((f"preview_{h}_position", 3, "mm", 1e4,
                    f"reference position {h} steps ahead minus this step's, fixed frame"),
                   (f"preview_{h}_rotation", 3, "deg", 360.0,
                    f"rotation vector from this step's reference orientation to the one {h} steps ahead, its frame"),
                   (f"preview_{h}_feedforward_tension", 6, "N", 1e3,
                    f"analytic feedforward tension of each cable {h} steps ahead"))
    if trajectory_parameters:
        layout += (("trajectory_parameters", trajectory_parameters, "-", 1.0,
                    "the drawn trajectory's design parameters, each mapped to [-1, 1] over its range"),)
    return layout


def config_observation_layout(env_kwargs: dict) -> tuple:
    """observation_layout of the env that these env keywords (a config's env_kwargs) make."""
    return observation_layout(env_kwargs.get("base_controller", FEEDFORWARD),
                              len(env_kwargs.get("trajectory_distribution") or {}),
                              bool(env_kwargs.get("observe_last_period", False)), env_kwargs.get("preview_steps"))


def preview_table(p: np.ndarray, quat: np.ndarray, tension: np.ndarray, preview_steps) -> np.ndarray | None:
    """The preview entries of every control step k (rows, float32): for each offset h, the
    reference position at k + h minus at k [mm], the rotation vector of quat[k]^T quat[k + h]
    [deg] and the feedforward tensions at k + h [N]; k + h beyond the last step is the last step.
    None without preview_steps."""
    if not preview_steps:
        return None
    n = len(p)
    k = np.arange(n)
    parts = []
    for h in preview_steps:
        j = np.minimum(k + h, n - 1)
        rot = relative_rotation_vector(*quat[k].T, *quat[j].T)
        parts += [1000.0 * (p[j] - p[k]), np.degrees(np.stack(rot, 1)), tension[j]]
    return np.concatenate(parts, 1).astype(np.float32)


_rotation_vector = numba.njit(relative_rotation_vector, nogil=True, cache=True)  # the core's formula, compiled


@numba.njit(cache=True)  # keeps the GIL: microseconds, where a release costs the batched env a hand-over
def _fill_observation(obs, pos, quat, vel, omega, ref_p, ref_q, ref_v, ref_w, phase, blend, ff, length,
                      length_ref, prev_action, noise):
    """The observation (OBSERVATION_LAYOUT) into obs; returns the true position error [mm] and
    orientation error [deg]. noise: 18 draws already scaled (p, orientation, v, omega, lengths)."""
    e2 = 0.0
    for i in range(3):
        e = pos[i] - ref_p[i]
        e2 += e * e
        obs[_P + i] = 1000.0 * (e + noise[i])
        obs[_V + i] = vel[i] - ref_v[i] + noise[6 + i]
        obs[_W + i] = omega[i] - ref_w[i] + noise[9 + i]
    rx, ry, rz = _rotation_vector(ref_q[0], ref_q[1], ref_q[2], ref_q[3], quat[0], quat[1], quat[2], quat[3])
    obs[_O] = math.degrees(rx + noise[3])
    obs[_O + 1] = math.degrees(ry + noise[4])
    obs[_O + 2] = math.degrees(rz + noise[5])
    obs[_PH] = phase[0]
    obs[_PH + 1] = phase[1]
    obs[_TR] = blend
    for j in range(6):
        lm = length[j] + noise[12 + j]
        obs[_FF + j] = ff[j]
        obs[_L + j] = lm
        obs[_LE + j] = 1000.0 * (lm - length_ref[j])
        obs[_PA + j] = prev_action[j]
    return 1000.0 * math.sqrt(e2), math.degrees(math.sqrt(rx * rx + ry * ry + rz * rz))


# the scalars of one step, in the row that _after_drive fills (the info's numbers, one place)
(R_REWARD, R_POSITION, R_ORIENTATION, R_ACTION_RATE, R_SLACK, R_TENSION_MARGIN, R_P_ERR, R_O_ERR, R_T_MIN, R_T_MAX,
 R_SLACK_TIME, R_SATURATED, R_LIMITED, R_EFFORT, R_WARNINGS, R_T, R_TRUNCATED) = range(17)
R_TENSION, R_CABLE_SLACK = 17, 23
R_STATUS = 29  # _status's code (REASONS): 0 while the episode goes on
ROW = 30
# info key -> its column of the row (the numbers; tension_N and cable_slack_time_s are 6 columns each)
INFO_COLUMNS = {"reward_position": R_POSITION, "reward_orientation": R_ORIENTATION,
                "reward_action_rate": R_ACTION_RATE, "reward_slack": R_SLACK,
                "reward_tension_margin": R_TENSION_MARGIN, "position_error_mm": R_P_ERR,
                "orientation_error_deg": R_O_ERR, "tension_min_N": R_T_MIN, "tension_max_N": R_T_MAX,
                "tension_N": R_TENSION, "slack_time_s": R_SLACK_TIME, "cable_slack_time_s": R_CABLE_SLACK,
                "saturated_time_s": R_SATURATED, "residual_limited_time_s": R_LIMITED,
                "control_effort_N": R_EFFORT, "mujoco_warnings": R_WARNINGS}
REASONS = (None, "nan", "diverged", "sustained_slack")  # _status's codes


@numba.njit(cache=True)  # keeps the GIL: microseconds, where a release costs the batched env a hand-over
def _applied(a, residual_scale, base_action, has_base, out):
    """The drives' correction in action units: the residual's share of the bound times the
    action, on top of the base's correction (clipped to [-1, 1]) where there is a base."""
    for j in range(6):
        r = a[j] if residual_scale == 1.0 else residual_scale * a[j]
        out[j] = min(max(base_action[j] + r, -1.0), 1.0) if has_base else r


@numba.njit(cache=True)  # keeps the GIL: microseconds, where a release costs the batched env a hand-over
def _ramp(applied, prev_applied, scale, ramp, dt, dl, dr):
    """The length set-point offset over one env step, ramped from the previous correction to
    this one, and its rate, into dl and dr (drive steps, 6) [m, m/s]; False (dl, dr untouched)
    where both corrections are zero: the drives then get exactly the baseline's set-points."""
    nonzero = False
    for j in range(6):
        if applied[j] * scale != 0.0 or prev_applied[j] * scale != 0.0:
            nonzero = True
    if not nonzero:
        return False
    for j in range(6):
        prev, corr = prev_applied[j] * scale, applied[j] * scale
        for s in range(ramp.shape[0]):
            dl[s, j] = ramp[s, 0] * (corr - prev) + prev
            dr[s, j] = (corr - prev) / dt
    return True


@numba.njit(cache=True)  # keeps the GIL: microseconds, where a release costs the batched env a hand-over
def _cable_slack(flags, slack_steps, slack_run):
    """Each cable's slack drive steps in this env step (flags (n, 9), columns 3.. per cable), and
    its run of consecutive slack drive steps updated in place: slack_runs, compiled (the numpy
    function is its reference, tests/test_envs.py)."""
    n = flags.shape[0]
    counts = np.zeros(6, np.int64)
    for j in range(6):
        trailing = 0
        for s in range(n):
            if flags[s, 3 + j] > 0:
                counts[j] += 1
                trailing += 1
            else:
                trailing = 0
        if slack_steps == 0:
            slack_run[j] = 0
        elif counts[j] == n:
            slack_run[j] += n
        else:
            slack_run[j] = trailing
    return counts


@numba.njit(cache=True)  # keeps the GIL: microseconds, where a release costs the batched env a hand-over
def _after_drive(idx, par, scal, qpos, qvel, b, a_pts, q_state, q_scratch, length, rate, r_eff, ref_p, ref_q, ref_v,
                 ref_w, ref_phase, ref_blend, ref_ff, ref_len, k, action, prev_action, draws, noise_scale, obs, tension,
                 flags,
                 command, slack_run, warnings, warnings_seen, weights, position_scale, orientation_scale,
                 drive_steps, tension_margin, drive_dt, dt, last_tension, row):
    """Everything of one env step after the drive loop, compiled (no Python per copy of a batched
    env): the drives' measurement, the observation's own entries (OBSERVATION_LAYOUT) into obs,
    the step's tensions, slack (and each cable's slack run), saturation and effort, MuJoCo's new
    warnings, and the reward and its terms, into `row` (R_*). weights: position, orientation,
    action rate, slack, tension margin; draws: the observation noise's 18 standard normal draws,
    scaled here by noise_scale. Every sum runs in one fixed order."""
    noise = np.empty(18)
    for i in range(18):
        noise[i] = draws[i] * noise_scale[i]
    for j in range(6):
        q_scratch[j] = q_state[j]  # reading the encoders must not change the drives' state
    drive_loop.measure(idx, par, scal, qpos, qvel, b, a_pts, q_scratch, length, rate, r_eff)
    qp, qv = idx[drive_loop.I_QP], idx[drive_loop.I_QV]
    p_err, o_err = _fill_observation(obs, qpos[qp:qp + 3], qpos[qp + 3:qp + 7], qvel[qv:qv + 3],
                                     qvel[qv + 3:qv + 6], ref_p[k], ref_q[k], ref_v[k], ref_w[k], ref_phase[k],
                                     ref_blend[k], ref_ff[k], length, ref_len[k], action, noise)
    n = tension.shape[0]
    slack_steps = saturated = limited = 0
    t_min, t_max, u2, margin = np.inf, -np.inf, 0.0, 0.0
    for s in range(n):
        slack_steps += flags[s, 0] > 0
        saturated += flags[s, 1] > 0
        limited += flags[s, 2] > 0
        low = np.inf
        for j in range(6):
            t = tension[s, j]
            t_min = min(t_min, t)
            t_max = max(t_max, t)
            low = min(low, t)
            u2 += command[s, j] * command[s, j]
        margin += max(0.0, 1.0 - low / tension_margin)
    counts = _cable_slack(flags, slack_steps, slack_run)
    for j in range(6):
        row[R_CABLE_SLACK + j] = counts[j] * drive_dt
        row[R_TENSION + j] = tension[n - 1, j] + 0.0
        last_tension[j] = tension[n - 1, j]
    total = 0
    for w in range(warnings.shape[0]):
        total += warnings[w]
    rate2 = 0.0
    for j in range(6):
        d = action[j] - prev_action[j]
        rate2 += d * d
    row[R_POSITION] = weights[0] * math.exp(-(p_err / position_scale) ** 2)
    row[R_ORIENTATION] = weights[1] * math.exp(-(o_err / orientation_scale) ** 2)
    row[R_ACTION_RATE] = -weights[2] * rate2
    row[R_SLACK] = -weights[3] * slack_steps / drive_steps
    row[R_TENSION_MARGIN] = 0.0 if weights[4] == 0.0 else -weights[4] * (margin / n)
    row[R_REWARD] = row[R_POSITION] + row[R_ORIENTATION] + row[R_ACTION_RATE] + row[R_SLACK] + row[R_TENSION_MARGIN]
    row[R_P_ERR], row[R_O_ERR] = p_err, o_err
    row[R_T_MIN], row[R_T_MAX] = t_min, t_max
    row[R_SLACK_TIME] = slack_steps * drive_dt
    row[R_SATURATED] = saturated * drive_dt
    row[R_LIMITED] = limited * drive_dt
    row[R_EFFORT] = math.sqrt(u2 / (n * 6))
    row[R_WARNINGS] = total - warnings_seen
    row[R_T] = k * dt
    for j in range(6):
        prev_action[j] = action[j]


@numba.njit(cache=True)  # keeps the GIL: microseconds, where a release costs the batched env a hand-over
def _status(obs, bound, p_err, divergence, new_warnings, slack_run, max_slack_steps):
    """The termination rules in order (docs/environment.md, "Termination"), an index of REASONS:
    1 nan (obs zeroed), 2 diverged (obs clipped to the bound), 3 sustained slack, 0 none."""
    finite = math.isfinite(p_err)
    inside = True
    for i in range(obs.shape[0]):
        x = obs[i]
        if not math.isfinite(x):
            finite = False
        if not abs(x) <= bound[i]:
            inside = False
    if new_warnings or not finite:
        obs[:] = 0.0
        return 1
    if p_err > divergence or not inside:
        for i in range(obs.shape[0]):
            obs[i] = min(max(obs[i], -bound[i]), bound[i])
        return 2
    for j in range(6):
        if slack_run[j] >= max_slack_steps:
            return 3
    return 0


_NO_TABLE = np.zeros((1, 1), np.float32)  # the preview of an env without one
_NO_ROW = np.zeros(1, np.float32)  # the trajectory parameters of an env that draws none


# the env's constants as the compiled step takes them (CsprTrackingEnv._set_step_arguments)
(F_RESIDUAL_SCALE, F_ACTION_SCALE, F_DT, F_KP, F_KD, F_FLOOR, F_POSITION_SCALE, F_ORIENTATION_SCALE,
 F_TENSION_MARGIN, F_DRIVE_DT, F_DIVERGENCE) = range(11)
(I_DELAY, I_DRIVE_STEPS, I_N_STEPS, I_MAX_SLACK, I_PERIOD_STEPS, I_LAST_PERIOD, I_PREVIEW, I_TRAJECTORY) = range(8)


@numba.njit(nogil=True, cache=True)
def _advance(a, obs, row, draws, k, warnings_seen,
             fn, m_ptr, d_ptr, idx, par, scal, qpos, qvel, ctrl, mocap_quat, biasprm, act_force, b, a_pts, q_state,
             swivel, q_scratch, length, rate, r_eff, out_t, out_f, out_u, out_p,
             sp_ff, sp_len, sp_rate, fc, ic, noise_scale, weights, obs_bound, ramp, dl, dr,
             prev_applied, base_action, pending, prev_action, slack_run, warning_counts, last_tension,
             ref_p, ref_q, ref_v, ref_w, ref_phase, ref_blend, ref_ff, ref_len, history, last_index, preview, traj_obs,
             bk, kind, jacobian, pose_scale, bc, filtered, bdl, integral, memory, forget_w, gain_w, q_offsets,
             q_weights, periodic, bins, correction, errors):
    """One env step, compiled and without the GIL: the correction on its base (action delay
    included) and its ramp, the drive loop (MuJoCo's mj_step inside), everything after it
    (_after_drive), the base controller's step on the new observation (classical.base_step),
    the observation's extensions (the base's correction, the last period, the preview, the
    trajectory's parameters) and the termination rules. k: the step's clock after it; the
    arguments after the draws are CsprTrackingEnv._set_step_arguments's (the plant's, the tables',
    the constants F_*/I_*), then the base's clock bk and the rest of its arguments
    (TaskSpacePI.compiled_step; kind BASE_NONE: no base).
    Returns _status's code (also row[R_STATUS]); row[R_TRUNCATED] says whether the episode
    reached its end. The
    same kernels in the same order as step by step in Python (tests/test_envs.py holds that
    composition and checks the one against the other)."""
    applied = np.empty(6)
    _applied(a, fc[F_RESIDUAL_SCALE], base_action, kind != 0, applied)
    delay = ic[I_DELAY]
    if delay > 0:  # latency: deliver the oldest correction pending, queue this one
        oldest = pending[0].copy()
        for r in range(delay - 1):
            for j in range(6):
                pending[r, j] = pending[r + 1, j]
        for j in range(6):
            pending[delay - 1, j] = applied[j]
        applied = oldest
    n = ic[I_DRIVE_STEPS]
    i0 = (k - 1) * n
    if not _ramp(applied, prev_applied, fc[F_ACTION_SCALE], ramp, fc[F_DT], dl, dr):
        dl[:] = 0.0  # no correction: the drives get exactly the baseline's set-points
        dr[:] = 0.0
    drive_loop.run_servo(fn, m_ptr, d_ptr, idx, par, scal, qpos, qvel, ctrl, mocap_quat, biasprm, act_force, b, a_pts,
                         q_state, swivel, sp_ff[i0:i0 + n], sp_len[i0:i0 + n], sp_rate[i0:i0 + n], dl, dr, fc[F_FLOOR],
                         fc[F_KP], fc[F_KD], out_t, out_f, out_u, out_p)
    for j in range(6):
        prev_applied[j] = applied[j]
    _after_drive(idx, par, scal, qpos, qvel, b, a_pts, q_state, q_scratch, length, rate, r_eff, ref_p, ref_q, ref_v,
                 ref_w, ref_phase, ref_blend, ref_ff, ref_len, k, a, prev_action, draws, noise_scale, obs[:OBS_DIM],
                 out_t, out_f, out_u, slack_run, warning_counts, warnings_seen, weights, fc[F_POSITION_SCALE],
                 fc[F_ORIENTATION_SCALE], n, fc[F_TENSION_MARGIN], fc[F_DRIVE_DT], fc[F_DT], last_tension, row)
    i = OBS_DIM
    if kind != 0:
        base_step(obs[:OBS_DIM], kind, bk, jacobian, pose_scale, bc, filtered, bdl, integral, memory, forget_w, gain_w,
                  q_offsets, q_weights, periodic, bins, correction, errors, base_action)
        for j in range(6):
            obs[i + j] = base_action[j]
        i += 6
    if ic[I_LAST_PERIOD]:
        m = last_index.shape[0]
        for c in range(m):
            history[k, c] = obs[last_index[c]]
        back = k - ic[I_PERIOD_STEPS]
        for c in range(m):
            obs[i + c] = history[back, c] if back >= 0 else 0.0
        i += m
    if ic[I_PREVIEW]:
        for c in range(preview.shape[1]):
            obs[i + c] = preview[k, c]
        i += preview.shape[1]
    if ic[I_TRAJECTORY]:
        for c in range(traj_obs.shape[0]):
            obs[i + c] = traj_obs[c]
    new_warnings = int(row[R_WARNINGS])
    code = _status(obs, obs_bound, row[R_P_ERR], fc[F_DIVERGENCE], new_warnings, slack_run, ic[I_MAX_SLACK])
    if code == 1:
        row[R_REWARD] = -1.0
    row[R_TRUNCATED] = 1.0 if code == 0 and k >= ic[I_N_STEPS] else 0.0
    row[R_STATUS] = code
    return code


@numba.njit(nogil=True, cache=True)
def advance_held(a, obs, row, draws, clock, base_clock, arguments, base_arguments):
    """_advance on what the env holds (CsprTrackingEnv.held): its clock [k, warnings seen] and
    its base's [k], both advanced here in place, and its arguments (the plant's and the step's;
    the base's). Returns _advance's code."""
    clock[0] += 1
    code = _advance(a, obs, row, draws, clock[0], clock[1], *arguments, base_clock[0], *base_arguments)
    base_clock[0] += 1
    return code


def slack_runs(runs: np.ndarray, cable_slack: np.ndarray) -> np.ndarray:
    """Each cable's run of consecutive slack drive steps after a step's (n, 6) slack flags: the run
    goes on where the cable was slack all step long, else it is the slack steps at the step's end."""
    whole = cable_slack.all(axis=0)
    return np.where(whole, runs + len(cable_slack), np.argmin(cable_slack[::-1], axis=0))


def _check_keywords(**kw) -> None:
    """Refuse a bad env keyword by name, before anything is built: each by its entry of
    cspr_gym.envs.keywords.KEYWORDS, then the checks that relate keywords to one another."""
    check_keywords(kw)
    base_controller, base_controller_kwargs = kw["base_controller"], kw["base_controller_kwargs"]
    if base_controller not in base_controllers():
        raise ValueError(f"unknown base_controller {base_controller!r}; choose one of {list(base_controllers())}")
    if base_controller == FEEDFORWARD and base_controller_kwargs:
        raise ValueError(f"base_controller 'feedforward' takes no gains; got base_controller_kwargs="
                         f"{base_controller_kwargs!r}")
    if kw["render_mode"] == "human":
        _check_human_render()


class CsprTrackingEnv(gym.Env, EzPickle):
    """Track a periodic CSPR trajectory with a residual on the analytic baseline.

    Keywords (all optional), one entry each: names [defaults]: meaning. The list is made from
    cspr_gym.envs.keywords.KEYWORDS (their one description: default, what is allowed, meaning and
    check), as is docs/environment.md's table; tests/test_docs.py checks both against the signature.

{keywords}    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}
    __doc__ = __doc__.replace("{keywords}", keyword_docstring())

    def __init__(self, trajectory: str = "ellipse", trajectory_params: dict | None = None,
                 fidelity: str = "realistic", randomize: bool = True, plant_seeds="train",
                 control_rate_hz: float = 50.0, drive_rate_hz: float = 500.0, physics_dt: float = TIMESTEP,
                 transition_periods: int = 4, periods: int = 3, action_scale_mm: float = 10.0,
                 residual_scale: float = 1.0, kp: float = DRIVE_KP, kd: float = DRIVE_KD, w_position: float = 1.0,
                 w_orientation: float = 0.5,
                 w_action_rate: float = 0.05, w_slack: float = 1.0, position_scale_mm: float = 5.0,
                 orientation_scale_deg: float = 1.0, position_noise_mm: float = 0.1,
                 orientation_noise_deg: float = 0.05, velocity_noise: float = 0.005,
                 length_noise_mm: float = 0.01, divergence_mm: float = 250.0, max_slack_s: float = 0.5,
                 closed_form: bool = False, allow_infeasible: bool = False, render_mode: str | None = None,
                 width: int = 640, height: int = 480, camera: str = "oblique",
                 residual_tension_floor_N: float | None = None, w_tension_margin: float = 0.0,
                 tension_margin_N: float = 0.1, base_controller: str = "feedforward",
                 base_controller_kwargs: dict | None = None, randomization: dict | None = None,
                 action_delay_steps: int = 0, trajectory_distribution: dict | None = None,
                 trajectory_seeds="train", trajectory_nominal: bool = False, observe_last_period: bool = False,
                 preview_steps: list | None = None, **source_flags):
        # every keyword by name (a copy re-made from the pickle gets the same keywords); the error
        # sources' flags (elasticity, pulleys, spools: ERROR_SOURCES) are keywords too, each True
        # by default, listed in the signature that help() shows (_with_source_flags)
        unknown = sorted(set(source_flags) - set(SOURCE_NAMES))
        if unknown:
            raise TypeError(f"CsprTrackingEnv.__init__() got an unexpected keyword argument {unknown[0]!r} (its "
                            f"keywords: docs/environment.md; the error sources' flags: {list(SOURCE_NAMES)})")
        kw = {k: v for k, v in locals().items() if k not in ("self", "__class__", "source_flags", "unknown")}
        kw.update({name: source_flags.get(name, True) for name in SOURCE_NAMES})
        EzPickle.__init__(self, **kw)
        _check_keywords(**kw)
        self.preview_steps = None if preview_steps is None else tuple(int(h) for h in preview_steps)
        self.dt = 1.0 / float(control_rate_hz)  # every keyword was checked by its KEYWORDS entry above
        drive_dt = 1.0 / float(drive_rate_hz)
        ratio = self.dt / drive_dt
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"drive_rate_hz ({drive_rate_hz:g}) must be a whole multiple of control_rate_hz "
                             f"({control_rate_hz:g})")
        self.drive_steps = int(round(ratio))
        self._set_reference(trajectory, trajectory_params, trajectory_distribution, trajectory_seeds,
                            trajectory_nominal, transition_periods, allow_infeasible)
        self.trajectory_seeds = trajectory_seeds
        self.trajectory_seed = None
        if fidelity == "ideal":
            self.base_config = PlantConfig.condition("ideal")
        else:
            self.base_config = PlantConfig(fidelity=fidelity, **{name: bool(kw[name]) for name in SOURCE_NAMES})
        self.randomize = bool(randomize) and fidelity != "ideal"
        if not self.randomize and plant_seeds != "train":
            raise ValueError(f"plant_seeds={plant_seeds!r} picks randomised plants, but this env's plant is fixed "
                             f"({'fidelity ideal' if fidelity == 'ideal' else 'randomize False'}): leave plant_seeds "
                             "out")
        if not self.randomize and randomization is not None:
            raise ValueError(f"randomization={randomization!r} sets the ranges plants are drawn from, but this env's "
                             f"plant is fixed ({'fidelity ideal' if fidelity == 'ideal' else 'randomize False'})")
        self.plant_seeds = plant_seeds
        self.ranges = randomization_ranges(randomization)
        self.action_delay = int(action_delay_steps)
        self._pending = np.zeros((self.action_delay, 6))  # corrections chosen, not yet delivered (oldest first)
        self.plant = CablePlant(self.reference.robot, self.base_config, control_dt=drive_dt, physics_dt=physics_dt)
        self.model = self.plant.model
        self.data = self.plant.data
        self._warning_counts = self.data.warning.number  # a live view of MuJoCo's counters
        cameras = [self.model.camera(i).name for i in range(self.model.ncam)]
        if camera not in cameras:
            raise ValueError(f"camera must be one of the model's cameras {cameras}; got {camera!r}")
        self._table_args = (periods, drive_dt, closed_form, kp, kd)
        self._tabulate_reference(*self._table_args)
        self._ramp = (np.arange(1, self.drive_steps + 1) / self.drive_steps)[:, None]
        self.action_scale = action_scale_mm / 1000.0
        self.residual_scale = float(residual_scale)  # the policy's share of the bound (1: all of it)
        self.residual_floor = command_floor("residual_tension_floor_N", residual_tension_floor_N)
        self._dl = np.zeros((self.drive_steps, 6))
        self._dr = np.zeros((self.drive_steps, 6))
        self._set_reward_and_termination(w_position, w_orientation, w_action_rate, w_slack, w_tension_margin,
                                         tension_margin_N, position_scale_mm, orientation_scale_deg, divergence_mm,
                                         max_slack_s, drive_dt)
        self._noise_scale = np.repeat([position_noise_mm / 1000.0, math.radians(orientation_noise_deg), velocity_noise,
                                       velocity_noise, length_noise_mm / 1000.0], [3, 3, 3, 3, 6])
        self.observe_last_period = bool(observe_last_period)
        self._set_base_and_spaces(base_controller, base_controller_kwargs, trajectory)
        self.metadata = {**self.metadata, "render_fps": int(round(control_rate_hz))}
        self.render_mode = render_mode
        self._render_args = (width, height, camera)
        self._renderer = None
        self._viewer = None
        self._clock = np.zeros(2, np.int64)  # the step k and MuJoCo's warnings seen (advanced in place: advance_held)
        self._no_base_clock = np.zeros(1, np.int64)  # the base's clock, without a base
        self._k = 0
        self._prev_action = np.zeros(6)
        self._slack_run = np.zeros(6, np.int64)
        self._episode_over = "before reset()"
        self._last_tension = None
        self._row = np.zeros(ROW)  # the last step's numbers (advance)
        self.plant_seed = None

    def _set_reference(self, trajectory, trajectory_params, trajectory_distribution, trajectory_seeds,
                       trajectory_nominal, transition_periods, allow_infeasible) -> None:
        """The reference: the named trajectory, or for a trajectory distribution the draw of its
        first seed (or its nominal), which sizes the spaces; each reset draws again."""
        self.distribution = None
        self.trajectory_nominal = bool(trajectory_nominal)
        if trajectory_distribution is None:
            if trajectory_seeds != "train":
                raise ValueError(f"trajectory_seeds={trajectory_seeds!r} picks drawn trajectories, but this env has "
                                 "no trajectory_distribution: leave trajectory_seeds out")
            if trajectory_nominal:
                raise ValueError("trajectory_nominal=True scores a generalist on its family's own trajectory, but "
                                 "this env has no trajectory_distribution")
            self.reference = TransitionFromRest(make_trajectory(trajectory, **(trajectory_params or {})),
                                                n_periods=transition_periods)
            assert_feasible(self.reference, allow_infeasible=allow_infeasible)
            return
        self.distribution = TrajectoryDistribution(trajectory, trajectory_distribution, dict(trajectory_params or {}),
                                                   transition_periods)
        if self.trajectory_nominal:
            self.reference, params, _ = self.distribution.nominal()
        else:
            first = trajectory_seeds if not isinstance(trajectory_seeds, str) else [
                TRAJECTORY_SEED_SETS[trajectory_seeds][0]]
            self.reference, params, _ = self.distribution.draw(first[0])
        self._trajectory_obs = self.distribution.scaled(params).astype(np.float32)

    def _tabulate_reference(self, periods: int, drive_dt: float, closed_form: bool, kp: float, kd: float) -> None:
        """The episode's reference and baseline set-points on the drive grid, and the reference
        entries of the observation at each control step."""
        n_steps = self.reference.episode_steps(periods, self.dt)
        n_drive = n_steps * self.drive_steps
        if n_drive > MAX_TABLE_ROWS:  # refused before allocating anything of its size: each row holds ~100 float64s
            raise ValueError(f"periods={periods} and transition_periods={self.reference.n_periods} at drive_rate_hz="
                             f"{1 / drive_dt:g} make {n_drive:,} drive steps; at most {MAX_TABLE_ROWS:,} are allowed")
        if n_drive * self.plant.n_substeps > MAX_PHYSICS_STEPS:  # bounded work: physics steps of one episode
            raise ValueError(f"an episode of {n_drive:,} drive steps at physics_dt={self.model.opt.timestep:g} s is "
                             f"{n_drive * self.plant.n_substeps:,} physics steps; at most {MAX_PHYSICS_STEPS:,} are "
                             "allowed: raise physics_dt or lower periods")
        self.n_steps = n_steps
        self._period_steps = max(1, int(round(self.reference.trajectory.period / self.dt)))
        self._history = np.zeros((self.n_steps + 1, len(_LAST_PERIOD_INDEX)), np.float32)  # for observe_last_period
        self.table = reference_table(self.reference, drive_dt, n_drive, closed_form=closed_form)
        self.setpoints = baseline_setpoints(self.table, self.base_config.nominal_EA,
                                            self.base_config.nominal_drum_mass, kp=kp, kd=kd)
        k = np.arange(self.n_steps + 1) * self.drive_steps
        self._ref_p, self._ref_v = self.table.p[k], self.table.v[k]
        self._ref_quat, self._ref_omega = self.table.quat[k], self.table.omega[k]
        self._ref_phase = np.stack([np.cos(self.table.phase[k]), np.sin(self.table.phase[k])], 1)
        self._ref_blend = np.clip(self.table.t[k] / max(self.reference.duration, 1e-12), 0.0, 1.0)
        self._ref_ff = self.table.tension_at_t[k]
        self._ref_len = np.vstack([self.setpoints.length, self.setpoints.length[-1:]])[k]
        self._preview = preview_table(self._ref_p, self._ref_quat, self._ref_ff, self.preview_steps)

    def _set_reward_and_termination(self, w_position, w_orientation, w_action_rate, w_slack, w_tension_margin,
                                    tension_margin_N, position_scale_mm, orientation_scale_deg, divergence_mm,
                                    max_slack_s, drive_dt) -> None:
        """The reward's weights and widths and the termination limits (checked by KEYWORDS)."""
        self.weights = dict(position=w_position, orientation=w_orientation, action_rate=w_action_rate,
                            slack=w_slack, tension_margin=w_tension_margin)
        self._weights = np.array(list(self.weights.values()), float)  # the compiled step's, in that order
        self.tension_margin = float(tension_margin_N)
        self.position_scale = float(position_scale_mm)
        self.orientation_scale = float(orientation_scale_deg)
        self.divergence_mm = float(divergence_mm)
        self.max_slack_steps = int(math.ceil(float(max_slack_s) / drive_dt - 1e-9))

    def _set_base_and_spaces(self, base_controller: str, base_controller_kwargs: dict | None, trajectory: str) -> None:
        """The base controller under the residual (None for the feedforward baseline alone), and
        the spaces: the observation is the layout of this base."""
        self.base_controller_name = base_controller
        self.base = None
        self._base_gains = {}
        if base_controller != FEEDFORWARD:
            if self.distribution is not None and getattr(CONTROLLERS[base_controller], "one_trajectory", False):
                raise ValueError(f"base_controller {base_controller!r} plays back a table learned on one trajectory; "
                                 "this env draws its trajectory per episode (trajectory_distribution)")
            self._base_gains = {**default_gains(base_controller, trajectory), **(base_controller_kwargs or {})}
            self.base = make_controller(base_controller, self.control_context(), **self._base_gains)
        n_drawn = 0 if self.distribution is None else len(self.distribution.names)
        self.observation_layout = observation_layout(base_controller, n_drawn, self.observe_last_period,
                                                     self.preview_steps)
        self.obs_dim = sum(n for _, n, _, _, _ in self.observation_layout)
        self.obs_bound = observation_bound(self.observation_layout)
        self._base_action = np.zeros(6)
        self._prev_applied = np.zeros(6)
        self.action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
        self.observation_space = spaces.Box(-self.obs_bound, self.obs_bound, (self.obs_dim,), np.float32)

    def control_context(self) -> ControlContext:
        """What a classical controller of this env may know besides the observation."""
        k = np.arange(self.n_steps + 1) * self.drive_steps
        t = self.table
        return ControlContext(robot=self.reference.robot, p_ref=t.p[k], Q_ref=t.Q[k], phase=t.phase[k],
                              periodic=t.t[k] >= self.reference.duration, dt=self.dt,
                              period_s=self.reference.trajectory.period, action_scale_m=self.action_scale,
                              drive_kp=self.setpoints.kp,
                              setting={"trajectory": self.reference.trajectory.name, "control_dt": self.dt,
                                       "drive_dt": self.plant.control_dt, "physics_dt": float(self.model.opt.timestep),
                                       "action_scale_m": self.action_scale})

    # ------------------------------------------------------------------ gym API

    def _draw_seed(self) -> int:
        s = self.plant_seeds
        if isinstance(s, str):
            lo, hi = PLANT_SEED_SETS[s]
            return int(self.np_random.integers(lo, hi))
        seeds = list(s)
        return int(seeds[int(self.np_random.integers(len(seeds)))])

    def check_reset_options(self, options) -> dict:
        """reset's options, checked ({} for None): a dict of 'plant_seed' and 'trajectory_seed',
        each a whole number >= 0 that this env can use."""
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"reset options must be a dict or None; got {options!r}")
        options = options or {}
        unknown = set(options) - {"plant_seed", "trajectory_seed"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(map(str, unknown))}; allowed: ['plant_seed', "
                             "'trajectory_seed']")
        if "trajectory_seed" in options:
            check_int("reset option trajectory_seed", options["trajectory_seed"], low=0)
            if self.distribution is None:
                raise ValueError(f"reset option trajectory_seed={options['trajectory_seed']!r} picks a drawn "
                                 "trajectory, but this env has no trajectory_distribution")
        if "plant_seed" in options:
            check_int("reset option plant_seed", options["plant_seed"], low=0)
            if not self.randomize:
                raise ValueError(f"reset option plant_seed={options['plant_seed']!r} picks a randomised plant, but "
                                 "this env's plant is fixed (randomize False or fidelity ideal)")
        return options

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode on a new plant (or options['plant_seed']) at the reference's first state."""
        options = self.check_reset_options(options)  # refused before anything changes
        super().reset(seed=seed)
        if self.randomize:
            self.plant_seed = int(options["plant_seed"]) if "plant_seed" in options else self._draw_seed()
            self.plant.set_config(randomize(self.base_config, self.plant_seed, self.ranges))
        else:
            self.plant_seed = None
        traj_info = {}
        if self.distribution is not None:
            if self.trajectory_nominal:
                self.trajectory_seed = None
                self.reference, params, redraws = self.distribution.nominal()
            else:
                self.trajectory_seed = (int(options["trajectory_seed"]) if "trajectory_seed" in options
                                        else trajectory_seed(self.trajectory_seeds, self.np_random))
                self.reference, params, redraws = self.distribution.draw(self.trajectory_seed)
            self._trajectory_obs = self.distribution.scaled(params).astype(np.float32)
            self._tabulate_reference(*self._table_args)
            if self.base is not None:  # the base's context is the reference: the tuned gains on the new one
                self.base = make_controller(self.base_controller_name, self.control_context(), **self._base_gains)
            traj_info = {"trajectory_seed": self.trajectory_seed, "trajectory_parameters": params,
                         "trajectory_redraws": redraws}
        reset_plant_to_reference(self.plant, self.table, self.base_config.nominal_EA)
        self._k = 0
        self._prev_action = np.zeros(6)
        self._prev_applied = np.zeros(6)
        self._pending[:] = 0.0
        self._slack_run = np.zeros(6, np.int64)
        self._episode_over = None
        self._warnings_seen = self._mujoco_warnings()
        self._last_tension = self.plant.cable_tension
        if self.base is not None:
            self.base.reset()
        obs = self._observation()
        self._set_step_arguments()
        return obs, {"plant_seed": self.plant_seed, "base_controller": self.base_controller_name, **traj_info}

    _k = ClockSlot(0)  # the step's clock: steps since reset
    _warnings_seen = ClockSlot(1)  # MuJoCo's warnings since the plant's reset that a step has already counted

    def _set_np_random(self, value) -> None:
        """Gymnasium's setter of the env's generator, and the compiled step's hold of it (held)."""
        gym.Env.np_random.fset(self, value)
        if hasattr(self, "held"):  # the batched env draws a copy's noise from held's generator
            self.held = (*self.held[:4], self._np_random)

    np_random = property(gym.Env.np_random.fget, _set_np_random, doc=gym.Env.np_random.__doc__)

    def step(self, action):
        """Apply the residual action for one control step; observation, reward, termination, truncation, info."""
        if self._episode_over is not None:
            raise RuntimeError(f"step() called {self._episode_over}; call reset()")
        obs = np.empty(self.obs_dim, np.float32)
        reason = self.advance(self._check_action(action), obs, self._row)
        if self.render_mode == "human":
            self.render()
        row = self._row
        return (obs, float(row[R_REWARD]), reason is not None, bool(row[R_TRUNCATED]),
                self.step_info(row, reason))

    def advance(self, a: np.ndarray, obs: np.ndarray, row: np.ndarray, noise: np.ndarray | None = None) -> str | None:
        """The step itself, for step() and the batched env: a, the checked action (float64, 6);
        the observation into obs (float32, obs_dim) and the step's numbers into row (float64,
        ROW: the reward, its terms and the info's numbers, R_*); returns the termination reason
        (None: none). noise: this step's 18 standard normal draws of the observation noise, from
        this env's np_random (None: drawn here; the batched env's compiled call draws the same
        from each copy's generator, cspr_gym.envs.vector.advance_copies). The step
        is one compiled call without the GIL (advance_held on self.held, which advances the
        env's and its base's clocks); Python only logs MuJoCo's warnings and marks an episode's
        end (after_advance)."""
        if noise is None:
            noise = self.np_random.standard_normal(18)  # the stream of normal(0, 1), drawn in place by the batch
        h = self.held
        return self.after_advance(advance_held(a, obs, row, noise, h[0], h[1], h[2], h[3]), row)

    def after_advance(self, code: int, row: np.ndarray) -> str | None:
        """What Python does after the compiled step (advance, or the batched env's advance_copies
        when the step's row has warnings or ends the episode): log MuJoCo's new warnings and mark
        an episode's end; the termination reason (None: none)."""
        new_warnings = int(row[R_WARNINGS])
        if new_warnings:
            self._log_mujoco_warnings(new_warnings)
        if code:
            reason = REASONS[code]
            self._episode_over = f"after the episode terminated ({reason})"
            return reason
        if row[R_TRUNCATED]:
            self._episode_over = "after the episode ended (truncated at its last period)"
        return None

    def last_drive_steps(self) -> dict:
        """What the drives did in the last step, one row per drive step (copies): the cable
        tensions [N], the drive commands [N], which cables were slack, and the length set-point
        offset [m] and its rate [m/s] they were given on top of the baseline's (zero without a
        correction)."""
        out_t, out_f, out_u, _ = self.plant.drive_buffers(self.drive_steps)
        return {"tension_N": out_t.copy(), "command_N": out_u.copy(), "cable_slack": out_f[:, 3:] > 0,
                "length_offset_m": self._dl.copy(), "rate_offset_m_s": self._dr.copy()}

    def _set_step_arguments(self) -> None:
        """self.held: what advance_held takes of this env besides a step's own arrays: the clocks, the plant's
        (CablePlant.drive_arguments), the tables' and constants' (F_*, I_*) and the base
        controller's (TaskSpacePI.compiled_step). Set at reset (a reset may draw a new
        trajectory, and with it new tables and a new base); the arrays are then changed in place
        only."""
        sp = self.setpoints
        fc = np.zeros(11)
        fc[[F_RESIDUAL_SCALE, F_ACTION_SCALE, F_DT, F_KP, F_KD, F_FLOOR, F_POSITION_SCALE, F_ORIENTATION_SCALE,
            F_TENSION_MARGIN, F_DRIVE_DT, F_DIVERGENCE]] = [
            self.residual_scale, self.action_scale, self.dt, sp.kp, sp.kd, self.residual_floor, self.position_scale,
            self.orientation_scale, self.tension_margin, self.plant.control_dt, self.divergence_mm]
        ic = np.zeros(8, np.int64)
        ic[[I_DELAY, I_DRIVE_STEPS, I_N_STEPS, I_MAX_SLACK, I_PERIOD_STEPS, I_LAST_PERIOD, I_PREVIEW,
            I_TRAJECTORY]] = [self.action_delay, self.drive_steps, self.n_steps, self.max_slack_steps,
                              self._period_steps, self.observe_last_period, self._preview is not None,
                              self.distribution is not None]
        plant_arguments = self.plant.drive_arguments(self.drive_steps)
        step_arguments = (
            sp.ff, sp.length, sp.rate, fc, ic, self._noise_scale, self._weights, self.obs_bound, self._ramp, self._dl,
            self._dr, self._prev_applied, self._base_action, self._pending, self._prev_action, self._slack_run,
            self._warning_counts, self._last_tension, self._ref_p, self._ref_quat, self._ref_v, self._ref_omega,
            self._ref_phase, self._ref_blend, self._ref_ff, self._ref_len, self._history, _LAST_PERIOD_INDEX,
            _NO_TABLE if self._preview is None else self._preview,
            _NO_ROW if self.distribution is None else self._trajectory_obs)
        base = self.base
        # what the compiled step takes (advance_held), and the generator of the observation noise
        # (the batched env draws from it in its compiled call); a new tuple at each reset, which
        # tells the batched env to hold the new one
        self.held = (self._clock, self._no_base_clock if base is None else base._clock,
                     (*plant_arguments, *step_arguments), _NO_BASE if base is None else base.compiled_step(),
                     self.np_random)

    def step_info(self, row: np.ndarray, reason: str | None) -> dict:
        """The info of a step from its row (advance)."""
        values = row.tolist()  # the row's numbers as Python floats, at once
        info = {key: values[c] for key, c in INFO_COLUMNS.items()}
        info["tension_N"] = row[R_TENSION:R_TENSION + 6].copy()
        info["cable_slack_time_s"] = row[R_CABLE_SLACK:R_CABLE_SLACK + 6].copy()
        info["mujoco_warnings"] = int(values[R_WARNINGS])
        info.update(plant_seed=self.plant_seed, termination_reason=reason, t=values[R_T])
        return info

    def _check_action(self, action) -> np.ndarray:
        """The action as float64, refused unless six finite real numbers with |a_j| <= 1."""
        arr = np.asarray(action)
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"action must be real numbers (float or int); got {action!r} of dtype {arr.dtype}")
        if arr.shape != (6,):
            raise ValueError(f"action must have shape (6,); got {arr.shape}")
        a = arr.astype(np.float64)
        if not (np.abs(a) <= 1.0).all():  # also False for NaN
            if not np.isfinite(a).all():
                raise ValueError(f"action must be finite; got {a.tolist()}")
            raise ValueError(f"action must lie in the action space [-1, 1]^6; got {a.tolist()}")
        return a

    def _log_mujoco_warnings(self, new: int) -> None:
        """Log MuJoCo's new warnings of this step, and count them as seen."""
        gym.logger.warn(f"MuJoCo warned {new} time(s) in step {self._k} (t = {self._k * self.dt:.2f} s, plant seed "
                        f"{self.plant_seed}): {self._warning_names()}; the simulation may be unstable")
        self._warnings_seen += new

    def _mujoco_warnings(self) -> int:
        """MuJoCo's warning count since the plant's reset (mj_resetData clears it)."""
        return int(self._warning_counts.sum())

    def _warning_names(self) -> str:
        import mujoco

        names = {int(v): k for k, v in mujoco.mjtWarning.__members__.items() if k != "mjNWARNING"}
        return ", ".join(names.get(i, str(i)) for i in range(len(self.data.warning)) if self.data.warning[i].number)

    def _observation(self) -> np.ndarray:
        """The observation at reset (noisy), as advance() makes it at a step."""
        k, pl = self._k, self.plant
        noise = self.np_random.standard_normal(18) * self._noise_scale
        length, _ = pl.measured_cable_length()
        obs = np.empty(self.obs_dim, np.float32)
        _fill_observation(obs[:OBS_DIM], pl.position, pl.quaternion, pl.velocity, pl.angular_velocity,
                          self._ref_p[k], self._ref_quat[k], self._ref_v[k], self._ref_omega[k], self._ref_phase[k],
                          self._ref_blend[k], self._ref_ff[k], length, self._ref_len[k], self._prev_action, noise)
        self._extend_observation(obs)
        return obs

    def _extend_observation(self, obs: np.ndarray) -> None:
        """The entries after OBSERVATION_LAYOUT's, in place: the base's correction (the base acts
        on what the policy sees, noise included), the errors and action of one period earlier
        (zeros before), the reference preview, the drawn trajectory's parameters. In Python, for
        reset's observation; a step's are made inside _advance."""
        k, i = self._k, OBS_DIM
        if self.base is not None:
            self._base_action[:] = self.base(obs[:OBS_DIM])  # in place: the compiled step holds this array
            obs[i:i + 6] = self._base_action
            i += 6
        if self.observe_last_period:
            self._history[k] = obs[_LAST_PERIOD_INDEX]
            j, n = k - self._period_steps, len(_LAST_PERIOD_INDEX)
            obs[i:i + n] = self._history[j] if j >= 0 else 0.0
            i += n
        if self._preview is not None:
            n = self._preview.shape[1]
            obs[i:i + n] = self._preview[k]
            i += n
        if self.distribution is not None:
            obs[i:] = self._trajectory_obs

    # ------------------------------------------------------------------ rendering

    def _sync_reference_marker(self):
        import mujoco

        mid = self.model.body_mocapid[self.model.body("reference").id]
        self.data.mocap_pos[mid] = self._ref_p[self._k]
        self.data.mocap_quat[mid] = self.table.quat[self._k * self.drive_steps]
        mujoco.mj_kinematics(self.model, self.data)

    def render(self):
        """An RGB frame of the plant (render_mode 'rgb_array')."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        self._sync_reference_marker()
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                from cspr_gym.plant.rendering import PlantRenderer

                w, h, _ = self._render_args
                self._renderer = PlantRenderer(self.model, w, h)
                self._renderer.set_path(self.table.p)
            return self._renderer.render(self.data, camera=self._render_args[2], tension=self._last_tension)
        if self._viewer is None:
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
        self._viewer.sync()
        return None

    def close(self):
        """Free the renderer, if one was made."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def _with_source_flags(init):
    """__init__'s signature with `**source_flags` spelt out: one keyword per error source
    (ERROR_SOURCES), default True, so help(), inspect and the keyword table see each flag."""
    import inspect

    sig = inspect.signature(init)
    params = [p for p in sig.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    params += [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=True, annotation=bool)
               for name in SOURCE_NAMES]
    init.__signature__ = sig.replace(parameters=params)
    return init


_with_source_flags(CsprTrackingEnv.__init__)
