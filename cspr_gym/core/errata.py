"""Where the paper's printed formulas disagree with the exact inverse dynamics, measured.

`cspr errata` prints these figures; docs/errata.md explains each. Every check compares a
printed formula with the exact solve M k = gamma (eqs. 4-8) or with its own defining equation.
"""

from __future__ import annotations

import math

import numpy as np

from cspr_gym.core.families.combined import combined_eta_over_period, combined_figures
from cspr_gym.core.feasibility import conditions
from cspr_gym.core.feedforward import closed_form_stiffness, inverse_dynamics
from cspr_gym.core.orientation import tilt_torsion_rates
from cspr_gym.core.trajectories import Combined, Ellipse, NaturalCombined, TrajectorySample


def _rel(a, b):
    return float(np.max(np.abs(a - b) / np.abs(b)))


def h1_of_eq76(n: int = 2001) -> dict:
    """Eq. (76): printed h_1 = -2 sqrt(7) xi cos(phi + delta) against the corrected 2 xi cos(phi)."""
    traj = Combined()
    t = np.linspace(0, traj.period, n)
    k = inverse_dynamics(traj.robot, traj.sample(t)).k
    return {"printed_max_rel_error": _rel(closed_form_stiffness(traj, t, printed=True), k),
            "corrected_max_rel_error": _rel(closed_form_stiffness(traj, t), k),
            "symmetry_k1_k4_max_rel_diff": float(np.max(np.abs(k[:, :3] / k[:, 3:] - 1)))}


def factor_of_eq77() -> dict:
    """Eqs. (77)/(90): with the corrected h_j, |h_j| <= 2 |xi|, so k_j > 0 needs zeta r > 2 |eta|."""
    traj = Combined()
    fig = combined_figures(traj)
    eta = combined_eta_over_period(traj)
    return {"printed_bound_2sqrt7_max_eta_m2": fig["eta_bound_m2"],
            "tight_bound_2_max_eta_m2": 2 * eta["max_abs_eta_m2"],
            "zeta_r_min_m2": eta["min_zeta_r_m2"]}


def clockwise_eq56(n: int = 2001) -> dict:
    """Eq. (56): the printed clockwise phi = w t + pi/2 against the corrected phi = -w t - pi/2."""
    traj = NaturalCombined(direction="cw")
    t = np.linspace(0, traj.period, n)
    s = traj.sample(t)
    k_ok = inverse_dynamics(traj.robot, s).k
    w = traj.omega
    angles = np.stack([w * t + math.pi / 2, np.full_like(t, traj.theta0), 0 * t], 1)
    rates = np.stack([np.full_like(t, w), 0 * t, 0 * t], 1)
    Q, om, omd = tilt_torsion_rates(angles, rates, np.zeros_like(angles))
    printed = TrajectorySample(t, s.p, s.p_dot, s.p_ddot, Q, s.quat, om, omd)
    k_pr = inverse_dynamics(traj.robot, printed).k
    ks = closed_form_stiffness(traj, t)
    x, y = s.p[:, 0], s.p[:, 1]
    return {"printed_eq52_residual_max_m": float(np.max(np.abs(x * np.cos(angles[:, 0])
                                                            + y * np.sin(angles[:, 0])))),
            "printed_max_rel_dev_from_eq65": _rel(k_pr, ks),
            "printed_min_tension_N": float(np.min(k_pr * inverse_dynamics(traj.robot, printed).cable_length)),
            "corrected_max_rel_dev_from_eq65": _rel(k_ok, ks)}


ELLIPSE_COUNTEREXAMPLE = dict(alpha=math.pi / 2, z_s=-1.5, mu1=1.2, mu2=0.2, mu_zc=0.8)


def sufficiency_of_eq69(n: int = 4001) -> dict:
    """Eq. (69) is claimed sufficient for every alpha; a trajectory that satisfies it can still
    have a negative exact tension. The alpha-independent bound that holds is
    2 d max(|mu1|, |mu2|) + r |mu_zc| < -z_s r (triangle inequality on each per-cable term)."""
    traj = Ellipse(**ELLIPSE_COUNTEREXAMPLE)
    conds = {c.name: c for c in conditions(traj)}
    t = np.linspace(0, traj.period, n)
    ff = inverse_dynamics(traj.robot, traj.sample(t))
    d, r = traj.robot.d, traj.robot.r
    corrected = 2 * d * max(abs(traj.mu1), abs(traj.mu2)) + r * abs(traj.mu_zc)
    return {"parameters": ELLIPSE_COUNTEREXAMPLE,
            "eq69_lhs": conds["(69)"].value, "eq69_rhs": conds["(69)"].bound,
            "eq69_holds": conds["(69)"].holds,
            "per_cable_max_lhs": conds["(68)k'"].value,
            "min_exact_tension_N": float(ff.tension.min()),
            "corrected_lhs": corrected}


def report() -> dict:
    """Every erratum's measurement, as a dict."""
    return {"eq76_h1": h1_of_eq76(), "eq77_factor": factor_of_eq77(),
            "eq56_clockwise": clockwise_eq56(), "eq69_sufficiency": sufficiency_of_eq69()}
