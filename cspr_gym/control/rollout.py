"""Run the baseline (or any set-point stream) on a plant along a reference, and measure it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cspr_gym.control.baseline import ReferenceTable, Setpoints
from cspr_gym.core.orientation import quaternion_to_matrix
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
        """The episode's summary figures (RMS and largest errors, tension range, slack time)."""
        e = self.position_error_m
        return {
            "rms_position_mm": float(1000 * np.sqrt(np.mean(e**2))),
            "max_position_mm": float(1000 * np.max(e)),
            "rms_orientation_deg": float(np.degrees(np.sqrt(np.mean(self.orientation_error_rad**2)))),
            "tension_min_N": float(np.min(self.tension)),
            "tension_max_N": float(np.max(self.tension)),
            "slack_time_s": float(np.sum(self.slack) * dt),
            "saturated_time_s": float(np.sum(self.saturated) * dt),
            "control_effort_N": float(np.sqrt(np.mean(self.command**2))),
            "diverged": self.diverged,
        }


def orientation_error(R: np.ndarray, Q_ref: np.ndarray) -> np.ndarray:
    """Angle [rad] of the rotation between R and Q_ref, (..., 3, 3) -> (...)."""
    c = (np.einsum("...ij,...ij->...", R, Q_ref) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def reset_plant_to_reference(plant: CablePlant, table: ReferenceTable, nominal_EA: float) -> None:
    """Put the plant at the reference's first state, cables at its feedforward tensions."""
    plant.reset(table.p[0], table.quat[0], table.v[0], table.omega[0], tension=table.tension_at_t[0],
                nominal_EA=nominal_EA)


def run(plant: CablePlant, table: ReferenceTable, sp: Setpoints, divergence_m: float = 1.0) -> Rollout:
    """Stream the set-points from the plant's current state; errors against the reference."""
    res = plant.servo(sp.ff, sp.length, sp.rate, sp.kp, sp.kd)
    n = len(sp.ff)
    pos_err = np.linalg.norm(res.pose[:, :3] - table.p[1:n + 1], axis=1)
    ori_err = orientation_error(quaternion_to_matrix(res.pose[:, 3:]), table.Q[1:n + 1])
    bad = ~np.isfinite(pos_err) | (pos_err > divergence_m)
    m = int(np.argmax(bad)) + 1 if bad.any() else n
    return Rollout(t=table.t[1:m + 1], position_error_m=np.nan_to_num(pos_err[:m], nan=np.inf),
                   orientation_error_rad=ori_err[:m], tension=res.tension[:m], command=res.command[:m],
                   slack=res.slack[:m], saturated=res.saturated[:m], diverged=bool(bad.any()))
