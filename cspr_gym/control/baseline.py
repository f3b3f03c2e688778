"""The analytic baseline controller: exact feedforward tensions plus a PD loop on cable length.

At control step k (time t_k = k dt) the command held over [t_k, t_k + dt) is

    u_k = tau_ff(t_k + dt/2) - m_drum l_ref_ddot(t_k + dt/2) + kp (l_meas - l_ref) + kd (l_meas_dot - l_ref_dot),

tau_ff from the exact inverse dynamics of the reference (or the paper's closed form on the
periodic phase), sampled mid-interval so the zero-order hold is centred; m_drum the nominal
drum's reflected mass (0 on the ideal plant). l_ref is the point-eyelet cable length of the
reference, stretch-compensated by the nominal EA: l_ref = rho EA / (EA + tau_ff), the
unstretched length that stretches to rho under tau_ff.
Everything depends on the reference alone, so it is computed once, for the whole episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cspr_gym.core.errors import check_range
from cspr_gym.core.feedforward import closed_form_stiffness, inverse_dynamics
from cspr_gym.core.trajectories import TransitionFromRest

DRIVE_KP = 150.0  # the drives' PD stiffness [N/m] (1 mm of length is 0.15 N of command)
DRIVE_KD = 12.0  # and damping [N s/m]


@dataclass(frozen=True)
class ReferenceTable:
    """The reference and its feedforward on the control grid, for one episode."""

    t: np.ndarray  # (N+1,) step start times, t_k = k dt
    p: np.ndarray  # (N+1, 3)
    quat: np.ndarray  # (N+1, 4)
    Q: np.ndarray  # (N+1, 3, 3)
    v: np.ndarray  # (N+1, 3)
    omega: np.ndarray  # (N+1, 3) platform frame
    cable_length: np.ndarray  # (N+1, 6) point-eyelet rho_j
    tension_ff: np.ndarray  # (N, 6) feedforward held over step k (sampled at t_k + dt/2)
    tension_at_t: np.ndarray  # (N+1, 6) exact tensions at t_k
    phase: np.ndarray  # (N+1,) phase of the periodic motion in [0, 2 pi)
    dt: float


def reference_table(reference: TransitionFromRest, dt: float, n_steps: int,
                    closed_form: bool = False) -> ReferenceTable:
    """The reference sampled on the control grid: pose, velocities, feedforward tensions and drive set-points."""
    check_range("dt", dt, low=0.0, low_open=True)
    if int(n_steps) != n_steps or n_steps < 1:
        raise ValueError(f"n_steps must be a whole number >= 1; got {n_steps!r}")
    traj, robot = reference.trajectory, reference.robot
    t = np.arange(n_steps + 1) * dt
    s = reference.sample(t)
    ff_t = inverse_dynamics(robot, s)
    t_mid = t[:-1] + dt / 2
    s_mid = reference.sample(t_mid)
    ff_mid = inverse_dynamics(robot, s_mid).tension
    if closed_form:
        periodic = t_mid >= reference.duration
        if periodic.any():
            k_cf = closed_form_stiffness(traj, t_mid[periodic])
            ff_mid[periodic] = k_cf * robot.cable_lengths(s_mid.p[periodic], s_mid.Q[periodic])
    phase = np.mod(traj.omega * t, 2 * math.pi)
    return ReferenceTable(t=t, p=s.p, quat=s.quat, Q=s.Q, v=s.p_dot, omega=s.omega,
                          cable_length=ff_t.cable_length, tension_ff=ff_mid, tension_at_t=ff_t.tension,
                          phase=phase, dt=dt)


@dataclass(frozen=True)
class Setpoints:
    """What the baseline streams to the drives for each control step k: feedforward [N], cable
    length reference [m] and its rate [m/s], with the drives' PD gains."""

    ff: np.ndarray  # (N, 6)
    length: np.ndarray  # (N, 6)
    rate: np.ndarray  # (N, 6)
    kp: float
    kd: float


def baseline_setpoints(table: ReferenceTable, nominal_EA: float = math.inf, drum_mass: float = 0.0,
                       kp: float = DRIVE_KP, kd: float = DRIVE_KD) -> Setpoints:
    """The analytic baseline: exact feedforward (plus the nominal drum's inertia) and the
    stretch-compensated point-eyelet cable lengths, for a PD of kp [N/m], kd [N s/m]."""
    check_range("kp", kp, low=0.0)
    check_range("kd", kd, low=0.0)
    check_range("drum_mass", drum_mass, low=0.0)
    if not (math.isinf(nominal_EA) or nominal_EA > 0):
        raise ValueError(f"nominal_EA must be > 0 N or inf; got {nominal_EA!r}")
    rho, tau = table.cable_length, table.tension_at_t
    length = rho if math.isinf(nominal_EA) else rho * nominal_EA / (nominal_EA + tau)
    rate = np.gradient(length, table.dt, axis=0)
    accel_mid = np.diff(rate, axis=0) / table.dt
    ff = table.tension_ff - drum_mass * accel_mid  # the drum obeys m s_ddot = T - u
    return Setpoints(ff=ff, length=np.ascontiguousarray(length[:-1]), rate=np.ascontiguousarray(rate[:-1]),
                     kp=float(kp), kd=float(kd))
