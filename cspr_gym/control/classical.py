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

import numpy as np

from cspr_gym.control.observation import observation_slice
from cspr_gym.core.errors import check_range
from cspr_gym.core.robot import Robot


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
        self.k = 0

    def reset(self) -> None:
        """A new episode: clear the state and restart the clock at k = 0."""
        self.integral[:] = 0.0
        self.filtered_rate[:] = 0.0
        self.k = 0

    def cable_errors(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cable-length error [m] and its rate [m/s] implied by the observed pose error at step k."""
        J = self.jacobian[min(self.k, len(self.jacobian) - 1)]
        o = np.asarray(obs, dtype=float)
        a = self.rate_filter
        self.filtered_rate = a * self.filtered_rate + (1.0 - a) * (J @ o[_RATE])
        return J @ (o[_POSE] * _POSE_SCALE), self.filtered_rate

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
        self.integral = np.where(wind, self.integral, trial)
        u = -(self.kp * dl + ki * self.integral + self.kd * dl_rate) + extra
        return np.minimum(u, upper)

    def upper_bound(self, obs: np.ndarray) -> np.ndarray:
        """The largest pay-out per cable [m]: the action bound, and with a tension floor F no more
        than (analytic feedforward tension - F) / drive_kp (the plant's true tension may differ)."""
        if self.tension_floor is None:
            return np.full(6, self.bound)
        ff = np.asarray(obs[_FEEDFORWARD], dtype=float)
        return np.clip((ff - self.tension_floor) / self.context.drive_kp, 0.0, self.bound)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        dl, dl_rate = self.cable_errors(obs)
        u = self.pi_correction(dl, dl_rate, upper=self.upper_bound(obs))
        self.k += 1
        return np.clip(u / self.bound, -1.0, 1.0)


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

    def reset(self) -> None:
        """Forget the integral and the learned period memory (a new episode)."""
        super().reset()
        self.memory[:] = 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        ctx, k = self.context, min(self.k, len(self.bin) - 1)
        dl, dl_rate = self.cable_errors(obs)
        rc = np.zeros(6)
        if ctx.periodic[k]:
            if k >= self.lead_steps and ctx.periodic[k - self.lead_steps]:
                i = self.bin[k - self.lead_steps]
                if self.smoothing > 0:
                    near = self.memory[(i + self._q_offsets) % self.bins]
                    self.memory[i] = self.forget * (self._q_weights @ near) - self.gain * dl
                else:
                    for di, w in ((-1, 0.25), (0, 0.5), (1, 0.25)):
                        m = self.memory[(i + di) % self.bins]
                        m *= self.forget ** w
                        m -= w * self.gain * dl
                np.clip(self.memory, -self.bound, self.bound, out=self.memory)
            rc = self.memory[self.bin[k]]
        u = self.pi_correction(dl, dl_rate, upper=self.upper_bound(obs), extra=rc)
        self.k += 1
        return np.clip(u / self.bound, -1.0, 1.0)
