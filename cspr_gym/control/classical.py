"""Classical controllers that act through exactly the interface a policy has.

Each one is called once per env step with the env's observation (noise included) and returns
an action in [-1, 1]^6: a correction of the cable-length set-points by action x action_scale.
Besides the observation it knows only what a controller on the real robot would: the
reference (pose and phase on the policy's grid), the robot's geometry and the clock. It never
reads the plant's hidden state or its randomised parameters.

Pose errors become cable-length errors through the inverse-kinematics Jacobian of the
reference pose: with rho_j = p + Q a_j - b_j and e_j = rho_j / |rho_j|,

    d|rho_j| = e_j . dp + (Q a_j x e_j) . dtheta          (dtheta a small rotation, fixed frame)

and the observation's orientation error is a platform-frame rotation vector, so
dtheta = Q_ref theta_obs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from cspr_gym.control.observation import observation_slice
from cspr_gym.core.errors import check_range
from cspr_gym.core.robot import Robot
from cspr_gym.kernel_cache import PackageLocator  # noqa: F401  (numba's cache of the kernels checked against the whole package)


@dataclass(frozen=True)
class ControlContext:
    """What a classical controller knows besides the observation, on the policy's grid k = 0..N."""

    robot: Robot
    p_ref: np.ndarray  # (N+1, 3) reference centre-of-mass position [m]
    Q_ref: np.ndarray  # (N+1, 3, 3) reference orientation
    phase: np.ndarray  # (N+1,) phase of the periodic motion in [0, 2 pi)
    periodic: np.ndarray  # (N+1,) bool: the blend from rest is over
    dt: float  # policy period [s]
    period_s: float  # period of the periodic motion [s]
    action_scale_m: float  # cable-length correction per unit action [m]
    drive_kp: float  # the drives' PD stiffness [N/m]: 1 m of length correction is drive_kp newtons of command
    # the env setting a learned controller's table belongs to (cspr_gym.control.ilc.SETTING_KEYS)
    setting: dict | None = None


def pose_jacobian(robot: Robot, p: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """d(cable lengths) / d(position [m], platform-frame rotation vector [rad]): (..., 6, 6).

    Row j is [e_j, Q^T (Q a_j x e_j)]: the inverse-kinematics Jacobian [e_j, Q a_j x e_j] of a
    fixed-frame rotation, times Q for the platform-frame rotation vector of the observation."""
    e = robot.cable_directions(p, Q)
    Qa = np.einsum("...ik,jk->...ji", Q, robot.a)
    rot_fixed = np.cross(Qa, e)
    rot_body = np.einsum("...ik,...ji->...jk", Q, rot_fixed)  # (Q^T r)_k = sum_i Q_ik r_i
    return np.concatenate([e, rot_body], axis=-1)


# observation entries the controllers read (cspr_gym.control.observation.OBSERVATION_LAYOUT) and
# their units to SI: position mm, orientation deg, velocity m/s, angular velocity rad/s
_POSE_SCALE = np.r_[np.full(3, 1e-3), np.full(3, math.pi / 180.0)]
# pose error and its rate as one slice each: position then orientation, velocity then angular velocity
_POSE = slice(observation_slice("position_error").start, observation_slice("orientation_error").stop)
_RATE = slice(observation_slice("velocity_error").start, observation_slice("angular_velocity_error").stop)
assert _POSE.stop - _POSE.start == 6 and _RATE.stop - _RATE.start == 6, "the layout must keep them adjacent"
_FEEDFORWARD = observation_slice("feedforward_tension")
_P0, _R0, _F0 = _POSE.start, _RATE.start, _FEEDFORWARD.start  # numba compiles module constants in
_NO_MEMORY = np.zeros((1, 6))  # the memory argument of a controller that keeps none
_NO_INDEX = np.zeros(1, np.int64)
_NO_PERIODIC = np.zeros(1, np.bool_)
# what a base is to the env's compiled step (CsprTrackingEnv.advance): its kind, and the layout
# of the float constants it gets (TaskSpacePI.compiled_step)
BASE_NONE, BASE_PI, BASE_REPETITIVE, BASE_ILC = range(4)
(C_RATE_FILTER, C_DT, C_KP, C_KI, C_KD, C_BOUND, C_USE_FLOOR, C_FLOOR, C_DRIVE_KP, C_FORGET, C_GAIN, C_SMOOTH,
 C_LEAD) = range(13)


@numba.njit(cache=True)  # keeps the GIL: microseconds, where a release costs the batched env a hand-over
def _cable_errors(obs, J, pose_scale, a, filtered, dl):
    """filtered <- a filtered + (1 - a) J rate_error, then dl = J pose_error [m]: each sum over
    the six entries in order (one code path for the single env and the batched env)."""
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += J[i, j] * float(obs[_R0 + j])
        filtered[i] = a * filtered[i] + (1.0 - a) * s
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += J[i, j] * (float(obs[_P0 + j]) * pose_scale[j])
        dl[i] = s


@numba.njit(cache=True)  # keeps the GIL: microseconds, where a release costs the batched env a hand-over
def _controller_step(obs, J, pose_scale, a, filtered, dl, integral, dt, kp, ki, kd, bound, use_floor, floor,
                     drive_kp, update_bin, memory, forget_w, gain_w, q_offsets, q_weights, forget, gain, smooth,
                     extra_bin, extra, out):
    """One step of the task-space PI family, compiled: the cable errors; for a repetitive
    controller the update of bin `update_bin` of its memory (-1: none) and the memory's row
    `extra_bin` as the extra correction (-1: `extra` itself); the PI correction with its
    anti-windup; out = the action in [-1, 1]. The same arithmetic, in the same order, as
    cable_errors, the memory update and pi_correction below."""
    _cable_errors(obs, J, pose_scale, a, filtered, dl)
    if update_bin >= 0:
        bins = memory.shape[0]
        i = update_bin
        if smooth:
            row = np.zeros(6)
            for c in range(6):
                s = 0.0
                for m in range(len(q_offsets)):
                    s += q_weights[m] * memory[(i + q_offsets[m]) % bins, c]
                row[c] = s
            for c in range(6):
                memory[i, c] = forget * row[c] - gain * dl[c]
        else:
            for n in range(3):
                r = (i + n - 1) % bins
                for c in range(6):
                    memory[r, c] = memory[r, c] * forget_w[n] - gain_w[n] * dl[c]
        for r in range(bins):
            for c in range(6):
                memory[r, c] = min(max(memory[r, c], -bound), bound)
    lo = -bound / ki if ki > 0 else 0.0
    hi = bound / ki if ki > 0 else 0.0
    for j in range(6):
        e = memory[extra_bin, j] if extra_bin >= 0 else extra[j]
        upper = bound
        if use_floor:
            upper = min(max((float(obs[_F0 + j]) - floor) / drive_kp, 0.0), bound)
        trial = integral[j] + dl[j] * dt
        if ki > 0:
            trial = min(max(trial, lo), hi)
        u = -(kp * dl[j] + ki * trial + kd * filtered[j]) + e
        if not ((u > upper and trial < integral[j]) or (u < -bound and trial > integral[j])):
            integral[j] = trial
        u = min(-(kp * dl[j] + ki * integral[j] + kd * filtered[j]) + e, upper)
        out[j] = min(max(u / bound, -1.0), 1.0)


class ClockSlot:
    """An int attribute kept in slot `index` of the owner's int64 array `_clock`, so that a
    compiled step, given that array, advances it in place (the env's and its base's clocks:
    tracking.advance_held)."""

    def __init__(self, index: int):
        self.index = index

    def __get__(self, owner, cls=None):
        return self if owner is None else int(owner._clock[self.index])

    def __set__(self, owner, value: int) -> None:
        owner._clock[self.index] = value


class TaskSpacePI:
    """Task-space PI(D): u = -(kp dl + ki int dl dt + kd dl_dot), dl = J(reference pose) [e_p, e_o].

    kp [-], ki [1/s], kd [s] act on the cable-length error dl [m] that the observed pose error
    implies; the derivative acts on the observed velocity errors through the same Jacobian,
    low-passed by rate_filter (0: none; a: x <- a x + (1 - a) x_new each step). Anti-windup: the
    integral term ki int dl is kept within the action bound, and it does not integrate further
    on a cable whose output is saturated in the same direction. tension_floor_N (None: off)
    limits each cable's pay-out to what its analytic feedforward tension allows above it."""

    name = "task_pi"
    color = "tab:orange"  # in every plot
    gain_names = ("kp", "ki", "kd", "tension_floor_N", "rate_filter")  # make_controller's keywords
    tuning_grid = {"kp": [0.1, 0.2, 0.3], "ki": [4.0, 5.0, 6.0], "tension_floor_N": [None, 0.05]}  # cspr tune

    def __init__(self, context: ControlContext, kp: float = 0.3, ki: float = 4.0, kd: float = 0.0,
                 tension_floor_N: float | None = None, rate_filter: float = 0.0):
        self.kp = check_range("kp", kp, low=0.0)
        self.rate_filter = check_range("rate_filter", rate_filter, low=0.0, high=1.0, high_open=True)
        self.filtered_rate = np.zeros(6)
        self.ki = check_range("ki", ki, low=0.0)
        self.kd = check_range("kd", kd, low=0.0)
        self.tension_floor = None if tension_floor_N is None else check_range("tension_floor_N", tension_floor_N)
        self.context = context
        self.jacobian = pose_jacobian(context.robot, context.p_ref, context.Q_ref)
        self.bound = context.action_scale_m
        self.integral = np.zeros(6)  # int dl dt [m s]
        self._dl = np.zeros(6)  # the last step's cable-length error [m]
        self._clock = np.zeros(1, np.int64)  # the step k (the env's compiled step advances it in place)
        self.k = 0

    k = ClockSlot(0)  # the step's clock: how many steps since reset

    def reset(self) -> None:
        """A new episode: clear the state and restart the clock at k = 0."""
        self.integral[:] = 0.0
        self.filtered_rate[:] = 0.0
        self.k = 0

    def cable_errors(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cable-length error [m] and its rate [m/s] implied by the observed pose error at step k."""
        J = self.jacobian[min(self.k, len(self.jacobian) - 1)]
        dl = np.empty(6)
        _cable_errors(np.asarray(obs, dtype=float), J, _POSE_SCALE, self.rate_filter, self.filtered_rate, dl)
        return dl, self.filtered_rate

    def pi_correction(self, dl: np.ndarray, dl_rate: np.ndarray, upper: np.ndarray,
                      extra: np.ndarray | float = 0.0) -> np.ndarray:
        """The PI(D) correction [m] on top of `extra`, limited to [-bound, upper], with anti-windup
        at those limits; integrates dl."""
        b, ki = self.bound, self.ki
        trial = self.integral + dl * self.context.dt
        if ki > 0:
            np.clip(trial, -b / ki, b / ki, out=trial)
        u = -(self.kp * dl + ki * trial + self.kd * dl_rate) + extra
        # conditional integration: no winding up on a cable saturated the way the integral pushes
        wind = ((u > upper) & (trial < self.integral)) | ((u < -b) & (trial > self.integral))
        self.integral[:] = np.where(wind, self.integral, trial)
        u = -(self.kp * dl + ki * self.integral + self.kd * dl_rate) + extra
        return np.minimum(u, upper)

    def upper_bound(self, obs: np.ndarray) -> np.ndarray:
        """The largest pay-out per cable [m]: the action bound, and with a tension floor F no more
        than (analytic feedforward tension - F) / drive_kp (the plant's true tension may differ)."""
        if self.tension_floor is None:
            return np.full(6, self.bound)
        ff = np.asarray(obs[_FEEDFORWARD], dtype=float)
        return np.clip((ff - self.tension_floor) / self.context.drive_kp, 0.0, self.bound)

    def _step(self, obs, update_bin: int = -1, extra_bin: int = -1, extra: np.ndarray | None = None) -> np.ndarray:
        """The compiled step (_controller_step) at this step's Jacobian; advances the clock."""
        o = obs if isinstance(obs, np.ndarray) and obs.ndim == 1 else np.asarray(obs, dtype=float)
        out = np.empty(6)
        floor = self.tension_floor
        _controller_step(o, self.jacobian[min(self.k, len(self.jacobian) - 1)], _POSE_SCALE, self.rate_filter,
                         self.filtered_rate, self._dl, self.integral, self.context.dt, self.kp, self.ki, self.kd,
                         self.bound, floor is not None, 0.0 if floor is None else floor, self.context.drive_kp,
                         update_bin, self._memory_array(), self._forget_w, self._gain_w, self._q_index,
                         self._q_w, self._forget, self._gain, self._smooth, extra_bin,
                         self._no_extra if extra is None else extra, out)
        self.k += 1
        return out

    # what a controller without a period memory passes the compiled step
    _forget_w = _gain_w = _q_w = np.zeros(3)
    _q_index = _NO_INDEX
    _forget = _gain = 0.0
    _smooth = False
    _no_extra = np.zeros(6)

    def _memory_array(self) -> np.ndarray:
        return _NO_MEMORY

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self._step(obs)

    kind = BASE_PI  # what the env's compiled step does around _controller_step (base_step)

    def compiled_step(self) -> tuple:
        """This controller's step as the env's compiled step takes it (base_step, less the clock
        k, which the env passes at each step): its kind, its tables and state arrays (updated in
        place), and its constants (C_*), read when called (the env calls it at reset)."""
        floor = self.tension_floor
        consts = np.array([self.rate_filter, self.context.dt, self.kp, self.ki, self.kd, self.bound,
                           floor is not None, 0.0 if floor is None else floor, self.context.drive_kp,
                           self._forget, self._gain, self._smooth, getattr(self, "lead_steps", 0)], float)
        return (self.kind, self.jacobian, _POSE_SCALE, consts, self.filtered_rate, self._dl, self.integral,
                self._memory_array(), self._forget_w, self._gain_w, self._q_index, self._q_w, *self._schedule())

    def _schedule(self) -> tuple:
        """The phase tables of a repetitive controller (periodic, bin), the ILC's table and its
        errors; dummies here."""
        return _NO_PERIODIC, _NO_INDEX, _NO_MEMORY, _NO_MEMORY


# TaskSpacePI.compiled_step of no base at all (the feedforward baseline): nothing is written
NO_BASE_STEP = (BASE_NONE, np.zeros((1, 6, 6)), _POSE_SCALE, np.zeros(13), np.zeros(6), np.zeros(6), np.zeros(6),
                _NO_MEMORY, np.zeros(3), np.zeros(3), _NO_INDEX, np.zeros(3), _NO_PERIODIC, _NO_INDEX, _NO_MEMORY,
                _NO_MEMORY)


@numba.njit(nogil=True, cache=True)
def base_step(obs, kind, k, jacobian, pose_scale, c, filtered, dl, integral, memory, forget_w, gain_w, q_offsets,
              q_weights, periodic, bins, correction, errors, out):
    """A base controller's step (TaskSpacePI.compiled_step's arguments) inside the env's
    compiled step: what RepetitiveControl.__call__ and IterativeLearningControl.__call__ do in
    Python around _controller_step, at clock k (the caller advances it)."""
    update = extra_bin = -1
    extra = correction[0]  # zeros but for the ILC
    kr = 0
    if kind == BASE_REPETITIVE:
        kr = min(k, bins.shape[0] - 1)
        if periodic[kr]:
            lead = int(c[C_LEAD])
            if kr >= lead and periodic[kr - lead]:
                update = bins[kr - lead]
            extra_bin = bins[kr]
    elif kind == BASE_ILC:
        kr = min(k, correction.shape[0] - 1)
        extra = correction[kr]
    _controller_step(obs, jacobian[min(k, jacobian.shape[0] - 1)], pose_scale, c[C_RATE_FILTER], filtered, dl,
                     integral, c[C_DT], c[C_KP], c[C_KI], c[C_KD], c[C_BOUND], c[C_USE_FLOOR] != 0.0, c[C_FLOOR],
                     c[C_DRIVE_KP], update, memory, forget_w, gain_w, q_offsets, q_weights, c[C_FORGET], c[C_GAIN],
                     c[C_SMOOTH] != 0.0, extra_bin, extra, out)
    if kind == BASE_ILC:
        for j in range(6):
            errors[kr, j] = dl[j]


class RepetitiveControl(TaskSpacePI):
    """Task-space PI plus a repetitive correction for the periodic phase.

    A memory of `bins` corrections (one per policy step of a period) is indexed by the phase of
    the motion. On the periodic phase, the cable-length error observed at step k updates the bin
    `lead_steps` earlier (the drives and the platform answer a set-point change with a lag):
    m <- forget m - gain dl, spread over three neighbouring bins (weights 1/4, 1/2, 1/4, a
    low-pass along the period). With `smoothing` S > 0 bins instead (a prototype repetitive
    controller's Q filter), the updated bin becomes forget x (a Gaussian of S bins over its
    neighbours, along the period) - gain dl: each bin is low-passed once a period, as the ILC's
    Q filter low-passes its table once a trial. Its output is the memory at the current phase,
    added to the PI correction. During the blend from rest it neither learns nor acts: the PI
    alone."""

    name = "repetitive"
    color = "tab:green"
    gain_names = TaskSpacePI.gain_names + ("gain", "forget", "lead_steps", "smoothing")
    tuned_on = "task_pi"  # cspr tune searches its gains on top of the task-space PI's tuned ones
    tuning_grid = {"gain": [0.1, 0.2], "lead_steps": [3, 5], "forget": [0.95, 1.0]}  # on the tuned PI's gains

    def __init__(self, context: ControlContext, kp: float = 0.3, ki: float = 4.0, kd: float = 0.0,
                 tension_floor_N: float | None = None, rate_filter: float = 0.0, gain: float = 0.5,
                 forget: float = 0.98, lead_steps: int = 3, smoothing: float = 0.0):
        super().__init__(context, kp=kp, ki=ki, kd=kd, tension_floor_N=tension_floor_N, rate_filter=rate_filter)
        self.gain = check_range("gain", gain, low=0.0, high=2.0)
        self.forget = check_range("forget", forget, low=0.0, high=1.0)
        if isinstance(lead_steps, bool) or not isinstance(lead_steps, (int, np.integer)) or lead_steps < 0:
            raise ValueError(f"lead_steps must be a whole number of policy steps >= 0; got {lead_steps!r}")
        self.lead_steps = int(lead_steps)
        self.bins = max(3, int(round(context.period_s / context.dt)))
        self.bin = np.floor(context.phase / (2 * math.pi) * self.bins).astype(np.int64) % self.bins
        self.memory = np.zeros((self.bins, 6))
        self.smoothing = check_range("smoothing", smoothing, low=0.0, high=self.bins / 6)
        half = int(math.ceil(3 * self.smoothing))
        offsets = np.arange(-half, half + 1)
        w = np.exp(-0.5 * (offsets / self.smoothing) ** 2) if self.smoothing > 0 else np.ones(1)
        self._q_offsets, self._q_weights = offsets, w / w.sum()
        # the compiled step's arguments: the three-bin update's factors, or the Q filter's
        self._forget_w = np.array([self.forget ** 0.25, self.forget ** 0.5, self.forget ** 0.25])
        self._gain_w = np.array([0.25 * self.gain, 0.5 * self.gain, 0.25 * self.gain])
        self._q_index, self._q_w = offsets.astype(np.int64), self._q_weights
        self._forget, self._gain, self._smooth = float(self.forget), float(self.gain), self.smoothing > 0

    def _memory_array(self) -> np.ndarray:
        return self.memory

    kind = BASE_REPETITIVE

    def _schedule(self) -> tuple:
        return self.context.periodic, self.bin, _NO_MEMORY, _NO_MEMORY

    def reset(self) -> None:
        """Forget the integral and the learned period memory (a new episode)."""
        super().reset()
        self.memory[:] = 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        ctx, k = self.context, min(self.k, len(self.bin) - 1)
        update = extra = -1
        if ctx.periodic[k]:
            if k >= self.lead_steps and ctx.periodic[k - self.lead_steps]:
                update = int(self.bin[k - self.lead_steps])
            extra = int(self.bin[k])
        return self._step(obs, update_bin=update, extra_bin=extra)

    def update_memory(self, i: int, dl: np.ndarray) -> None:
        """The memory update at bin i from the cable-length error dl, in numpy: what the compiled
        step does (tests/test_classical.py checks the one against the other)."""
        if self.smoothing > 0:
            smoothed = np.zeros(6)
            for w, offset in zip(self._q_weights, self._q_offsets):  # the neighbours in order, as compiled
                smoothed = smoothed + w * self.memory[(i + offset) % self.bins]
            self.memory[i] = self.forget * smoothed - self.gain * dl
        else:
            for di, w in ((-1, 0.25), (0, 0.5), (1, 0.25)):
                m = self.memory[(i + di) % self.bins]
                m *= self.forget ** w
                m -= w * self.gain * dl
        np.clip(self.memory, -self.bound, self.bound, out=self.memory)
