"""Run the baseline (or any set-point stream) on a plant along a reference, and measure it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cspr_gym.control.baseline import ReferenceTable, Setpoints
from cspr_gym.core.orientation import rotation_angle_between
from cspr_gym.plant.plant import CablePlant


@dataclass(frozen=True)
class Rollout:
    """What one episode left: tracking errors, tensions, slack and commands per control step."""
    t: np.ndarray  # (N,) times at the end of each control step
    position_error_m: np.ndarray  # (N,)
    orientation_error_rad: np.ndarray  # (N,)
    tension: np.ndarray  # (N, 6) actual cable tensions after each step
    command: np.ndarray  # (N, 6) drive outputs
    slack: np.ndarray  # (N,) any cable slack
    saturated: np.ndarray  # (N,) any drum torque limited
    diverged: bool

    def metrics(self, dt: float) -> dict:
        """The episode's summary figures (tracking_metrics over its drive steps, and whether it diverged)."""
        return {**tracking_metrics(position_error_mm=1000 * self.position_error_m,
                                   orientation_error_deg=np.degrees(self.orientation_error_rad),
                                   tension_min_N=self.tension.min(axis=1), tension_max_N=self.tension.max(axis=1),
                                   slack_time_s=self.slack * dt, saturated_time_s=self.saturated * dt,
                                   control_effort_N=np.sqrt(np.mean(self.command**2, axis=1))),
                "diverged": self.diverged}


def tracking_metrics(position_error_mm, orientation_error_deg, tension_min_N, tension_max_N, slack_time_s,
                     saturated_time_s, control_effort_N) -> dict:
    """The summary figures of samples (drive or control steps, one episode or several pooled):
    RMS and largest position error, RMS orientation error, the tension range, slack and
    saturated time summed, and the RMS drive command."""
    def rms(x):
        return float(np.sqrt(np.mean(np.square(x))))

    return {
        "rms_position_mm": rms(position_error_mm),
        "max_position_mm": float(np.max(position_error_mm)),
        "rms_orientation_deg": rms(orientation_error_deg),
        "tension_min_N": float(np.min(tension_min_N)),
        "tension_max_N": float(np.max(tension_max_N)),
        "slack_time_s": float(np.sum(slack_time_s)),
        "saturated_time_s": float(np.sum(saturated_time_s)),
        "control_effort_N": rms(control_effort_N),
    }


def reset_plant_to_reference(plant: CablePlant, table: ReferenceTable, nominal_EA: float) -> None:
    """Put the plant at the reference's first state, cables at its feedforward tensions."""
    plant.reset(table.p[0], table.quat[0], table.v[0], table.omega[0], tension=table.tension_at_t[0],
                nominal_EA=nominal_EA)


def run(plant: CablePlant, table: ReferenceTable, sp: Setpoints, divergence_m: float = 1.0) -> Rollout:
    """Stream the set-points from the plant's current state; errors against the reference."""
    res = plant.servo(sp.ff, sp.length, sp.rate, sp.kp, sp.kd)
    n = len(sp.ff)
    pos_err = np.linalg.norm(res.pose[:, :3] - table.p[1:n + 1], axis=1)
    ori_err = rotation_angle_between(table.quat[1:n + 1], res.pose[:, 3:])
    bad = ~np.isfinite(pos_err) | (pos_err > divergence_m)
    m = int(np.argmax(bad)) + 1 if bad.any() else n
    return Rollout(t=table.t[1:m + 1], position_error_m=np.nan_to_num(pos_err[:m], nan=np.inf),
                   orientation_error_rad=ori_err[:m], tension=res.tension[:m], command=res.command[:m],
                   slack=res.slack[:m], saturated=res.saturated[:m], diverged=bool(bad.any()))
