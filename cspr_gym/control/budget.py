"""The error budget: the baseline on the ideal plant, on each error source alone, on all."""

from __future__ import annotations

import math

import numpy as np

from cspr_gym.control.baseline import DRIVE_KD, DRIVE_KP, baseline_setpoints, reference_table
from cspr_gym.control.rollout import reset_plant_to_reference, run
from cspr_gym.core.feedforward import inverse_dynamics
from cspr_gym.core.trajectories import TransitionFromRest
from cspr_gym.plant.config import CONDITIONS, PlantConfig, randomize
from cspr_gym.plant.plant import CablePlant

BUDGET_KEYS = ("rms_position_mm", "max_position_mm", "rms_orientation_deg", "tension_min_N",
               "tension_max_N", "slack_time_s")


def plant_config(condition: str, seed: int | None) -> PlantConfig:
    """The condition's plant: its sources at the defaults, or drawn from the ranges by seed."""
    cfg = PlantConfig.condition(condition)
    return cfg if seed is None or cfg.fidelity == "ideal" else randomize(cfg, seed)


def baseline_run(reference: TransitionFromRest, config: PlantConfig, periods: int,
                 kp: float = DRIVE_KP, kd: float = DRIVE_KD, closed_form: bool = False) -> dict:
    """One episode of the baseline on one plant: its tracking errors, tensions and slack."""
    plant = CablePlant(reference.robot, config)
    n = reference.episode_steps(periods, plant.control_dt)
    table = reference_table(reference, plant.control_dt, n, closed_form=closed_form)
    sp = baseline_setpoints(table, config.nominal_EA, config.nominal_drum_mass, kp=kp, kd=kd)
    reset_plant_to_reference(plant, table, config.nominal_EA)
    return run(plant, table, sp).metrics(plant.control_dt)


def ideal_open_loop_rms_mm(reference: TransitionFromRest) -> float:
    """Ideal plant, exact feedforward alone, from the exact state on the periodic trajectory at
    t = 0, over its first period (FF sampled mid-interval, held for each control period)."""
    traj = reference.trajectory
    plant = CablePlant(reference.robot, PlantConfig.condition("ideal"))
    dt = plant.control_dt
    n = int(round(traj.period / dt))
    t = np.arange(n + 1) * dt
    s = traj.sample(t)
    ff_mid = inverse_dynamics(traj.robot, traj.sample(t[:-1] + dt / 2)).tension
    plant.reset(s.p[0], s.quat[0], s.p_dot[0], s.omega[0])
    zeros = np.zeros_like(ff_mid)
    res = plant.servo(ff_mid, zeros, zeros, 0.0, 0.0)
    err = np.linalg.norm(res.pose[:, :3] - s.p[1:], axis=1)
    return float(1000 * math.sqrt(np.mean(err**2)))


def error_budget(reference: TransitionFromRest, periods: int = 3, seed: int | None = 0,
                 conditions=CONDITIONS, closed_form: bool = False) -> dict:
    """The baseline's errors with each error source alone and all together, per plant condition."""
    reference.episode_duration(periods)  # refuses a bad `periods` before any run
    out = {"trajectory": reference.trajectory.name, "periods": periods, "seed": seed,
           "transition_s": reference.duration, "closed_form": closed_form, "conditions": {}}
    for cond in conditions:
        out["conditions"][cond] = baseline_run(reference, plant_config(cond, seed), periods,
                                               closed_form=closed_form)
    out["ideal_open_loop_rms_mm"] = ideal_open_loop_rms_mm(reference)
    return out
