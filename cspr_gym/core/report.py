"""A planned trajectory's report (feasibility, tensions, closed-form error, static workspace) and
its export as the set-points a real controller would stream."""

from __future__ import annotations

import math

import numpy as np

from cspr_gym.core.atomic import atomic_write
from cspr_gym.core.errors import check_range
from cspr_gym.core.feasibility import assert_feasible
from cspr_gym.core.feedforward import inverse_dynamics
from cspr_gym.core.trajectories import TransitionFromRest
from cspr_gym.core.workspace import static_workspace_report


def trajectory_report(reference: TransitionFromRest, allow_infeasible: bool = False,
                      n_per_period: int = 2000) -> dict:
    """A trajectory's feasibility conditions, tension range and static workspace, as a dict."""
    traj = reference.trajectory
    conds = assert_feasible(reference, allow_infeasible=allow_infeasible)
    t_per = np.linspace(0, traj.period, n_per_period, endpoint=False)
    ff_per = inverse_dynamics(traj.robot, traj.sample(t_per))
    t_all = np.linspace(0, reference.duration + traj.period, (reference.n_periods + 1) * n_per_period + 1)
    ff_all = inverse_dynamics(traj.robot, reference.sample(t_all))
    k_cf = traj.closed_form_stiffness(t_per)  # None where the family has none
    out = {
        "trajectory": traj.name,
        "parameters": traj.parameters(),
        "robot": traj.robot.as_dict(),
        "period_s": traj.period,
        "omega_rad_s": traj.omega,
        "transition_periods": reference.n_periods,
        "transition_s": reference.duration,
        "conditions": {c.name: c.as_dict() for c in conds},
        "all_conditions_hold": all(c.holds for c in conds) if conds else None,  # None: the family has none
        "tension_min_N": float(np.min(ff_all.tension)),
        "tension_max_N": float(np.max(ff_all.tension)),
        "periodic_tension_min_N": float(np.min(ff_per.tension)),
        "periodic_tension_max_N": float(np.max(ff_per.tension)),
        "transition_tension_min_N": float(np.min(ff_all.tension[t_all < reference.duration]))
        if reference.duration > 0 else None,
        "closed_form_max_rel_error": None if k_cf is None else float(np.max(np.abs(k_cf - ff_per.k)
                                                                          / np.abs(ff_per.k))),
        "static_workspace": static_workspace_report(traj).as_dict(),
    }
    out.update(traj.report_figures())
    return _plain(out)


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


MAX_SAMPLES = 5_000_000


def setpoints(reference: TransitionFromRest, rate_hz: float, periods: int):
    """t, pose, cable lengths and exact tensions from rest through the transition and N periods."""
    check_range("rate", rate_hz, low=0.0, low_open=True)
    T = reference.episode_duration(periods)
    n = math.floor(T * rate_hz + 1e-9) + 1
    if n > MAX_SAMPLES:  # refuse before allocating: each sample holds ~60 float64s, its solve more
        raise ValueError(f"rate {rate_hz:g} Hz x {T:.4g} s is {n:,} samples, over {n * 480 / 2**30:,.1f} GiB for "
                         f"the samples alone; at most {MAX_SAMPLES:,} are allowed: lower --rate or --periods")
    t = np.arange(n) / rate_hz
    s = reference.sample(t)
    ff = inverse_dynamics(reference.robot, s)
    return s, ff


CSV_HEADER = ",".join(["t", "x", "y", "z", "qw", "qx", "qy", "qz"] + [f"l{j}" for j in range(1, 7)]
                      + [f"f{j}" for j in range(1, 7)])  # the first line of `cspr export`'s CSV


def export_csv(path: str, reference: TransitionFromRest, rate_hz: float, periods: int) -> int:
    """Write t,x,y,z,qw,qx,qy,qz,l1..l6,f1..f6 (12 significant digits) atomically; return rows."""
    s, ff = setpoints(reference, rate_hz, periods)
    data = np.column_stack([s.t, s.p, s.quat, ff.cable_length, ff.tension])
    atomic_write(path, lambda f: np.savetxt(f, data, delimiter=",", fmt="%.12g", header=CSV_HEADER, comments=""))
    return len(data)

