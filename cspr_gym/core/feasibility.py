"""The paper's sufficient positive-tension conditions, each with its value, and the exact check.

A planned trajectory is refused (InfeasibleTrajectoryError) when a condition fails or the
exact solve gives a non-positive tension anywhere on the transition or the period, unless
allow_infeasible=True: research use may go on, the exact solve then being the judge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cspr_gym.core.errors import InfeasibleTrajectoryError
from cspr_gym.core.feedforward import combined_terms, inverse_dynamics
from cspr_gym.core.trajectories import (
    Combined,
    Ellipse,
    NaturalCombined,
    NaturalTranslation,
    Trajectory,
    TransitionFromRest,
)


@dataclass(frozen=True)
class Condition:
    """One of the paper's sufficient conditions: its value, bound and relation."""
    name: str
    value: float
    bound: float
    relation: str  # "<", ">", "=="
    description: str

    @property
    def holds(self) -> bool:
        """Whether the value satisfies the relation to the bound."""
        if self.relation == "<":
            return self.value < self.bound
        if self.relation == ">":
            return self.value > self.bound
        return abs(self.value - self.bound) <= 1e-12

    def as_dict(self) -> dict:
        """The condition as plain values (JSON)."""
        return {"value": self.value, "bound": self.bound, "relation": self.relation,
                "holds": bool(self.holds), "description": self.description}

    def __str__(self) -> str:
        return (f"condition {self.name} ({self.description}): {self.value:.6g} {self.relation} "
                f"{self.bound:.6g} {'holds' if self.holds else 'VIOLATED'}")


def conditions(traj: Trajectory) -> list[Condition]:
    """The sufficient conditions of the paper for this family, evaluated."""
    rob = traj.robot
    d, r = rob.d, rob.r
    if isinstance(traj, NaturalTranslation):
        z_top = traj.z_s + math.hypot(traj.mu_zc, traj.mu_zs)
        return [
            Condition("(29)", d, 0.0, "==", "d = 0: sum k_sj a_j = 0 with k_j = k_{j+3}"),
            Condition("z<0", z_top, 0.0, "<", "highest z = z_s + |(mu_zc, mu_zs)| below the exits"),
        ]
    if isinstance(traj, NaturalCombined):
        cI = rob.inertia_coefficient(traj.theta0)
        c0 = math.cos(traj.theta0)
        bound = cI * traj.omega**2 / (d * traj.K_s) - d * c0 if d != 0 else math.inf
        return [
            Condition("(59)", traj.z_s, bound, "<", "z_s < c_I w^2 / (d K_s) - d cos(theta0): K_n > 0"),
            Condition("(60)", traj.z_s + d * c0, 0.0, "<", "z_s + d cos(theta0) < 0"),
        ]
    if isinstance(traj, Ellipse):
        mu1, mu2, mzc, zs, al = traj.mu1, traj.mu2, traj.mu_zc, traj.z_s, traj.alpha
        lhs69 = math.sqrt(4 * d**2 * (mu1**2 + mu2**2) + r**2 * mzc**2)
        per_cable = max(
            math.hypot(sgn * 2 * d * mu1 * math.sin(a) + r * mzc, 2 * d * mu2 * math.cos(a))
            for sgn, a in ((1, al), (-1, al - math.pi / 3), (-1, al + math.pi / 3)))
        return [
            Condition("(68)", zs + d + abs(mzc), 0.0, "<", "z_s + d < -|mu_zc|: denominator of (68) < 0"),
            Condition("(68)k'", per_cable, -zs * r, "<", "max_j of the three per-cable inequalities < -z_s r"),
            Condition("(69)", lhs69, -zs * r, "<", "sqrt(4 d^2 (mu1^2 + mu2^2) + r^2 mu_zc^2) < -z_s r"),
        ]
    if isinstance(traj, Combined):
        return list(combined_figures(traj)["conditions"])
    raise TypeError(f"no conditions for {type(traj).__name__}")


def combined_figures(traj: Combined) -> dict:
    """The figures of Section IV-C-2 for the extended combined motion (eqs. 84-91)."""
    rob = traj.robot
    m, g, d, r = rob.mass, rob.g, rob.d, rob.r
    w, mu, th, zs, mzs = traj.omega, traj.mu, traj.theta0, traj.z_s, traj.mu_zs
    c0, s0 = math.cos(th), math.sin(th)
    cI = rob.inertia_coefficient(th)
    NK_max = -m * (g * c0 + mu * w**2 * s0 - abs(mzs) * w**2 * c0)
    DK_max = (zs + abs(mzs)) * c0 - mu * s0 + d
    NK1 = m * (g + zs * w**2) * c0 + m * w**2 * d
    K1_max = NK1 / (mu * s0 - (zs + abs(mzs)) * c0 - d)
    K1_min = NK1 / (mu * s0 - (zs - abs(mzs)) * c0 - d)
    if NK1 < 0:
        K1_max, K1_min = K1_min, K1_max
    K_max, K_min = m * w**2 + K1_max, m * w**2 + K1_min
    zeta_r_min = (mu * s0 - (zs + abs(mzs)) * c0) * r
    eta1 = (1 / K_max) * s0 * cI * w**2 - d * (zs - abs(mzs)) * s0 - d * mu * c0
    eta2 = (1 / K_min) * s0 * cI * w**2 - d * (zs + abs(mzs)) * s0 - d * mu * c0
    eta_bound = 2 * math.sqrt(7) * max(abs(eta1), abs(eta2))
    NKn_min = mu * (mu * s0 - (zs + abs(mzs)) * c0 - d) + w**2 * s0 * c0 * cI / K_max
    conds = [
        Condition("(88)z_s+d", zs + d, 0.0, "<", "z_s + d < 0"),
        Condition("(88)z_s+mu_zs", zs + abs(mzs), 0.0, "<", "z_s + |mu_zs| < 0"),
        Condition("(89)N_K", NK_max, 0.0, "<", "{N_K}max < 0"),
        Condition("(89)D_K", DK_max, 0.0, "<", "{D_K}max < 0"),
        Condition("(84)K_min", K_min, 0.0, ">", "K_min = m w^2 + K_1min > 0"),
        Condition("(90)", zeta_r_min, eta_bound, ">", "(zeta r)min > 2 sqrt(7) max(|eta_1|, |eta_2|): (77)"),
        Condition("(91)", NKn_min, 0.0, ">", "{N_Kn}min > 0: K_n > 0 (80)"),
    ]
    return dict(NK_max_N=NK_max, DK_max_m=DK_max, NK1_N=NK1, K_max=K_max, K_min=K_min,
                zeta_r_min_m2=zeta_r_min, eta_bound_m2=eta_bound, NKn_min=NKn_min,
                conditions=conds)


def combined_eta_over_period(traj: Combined, n: int = 4001) -> dict:
    """max |eta| sampled over a period: how conservative (90) is, and the tight bound 2 max|eta|."""
    t = np.linspace(0, traj.period, n)
    c = combined_terms(traj, t)
    return dict(max_abs_eta_m2=float(np.abs(c["eta"]).max()),
                min_zeta_r_m2=float((c["zeta"] * traj.robot.r).min()))


def exact_tension_check(reference: TransitionFromRest, n_per_period: int = 2000):
    """Exact tensions over the transition and one period: (t, tension (N, 6))."""
    traj = reference.trajectory
    n_periods = reference.n_periods + 1
    t = np.linspace(0.0, n_periods * traj.period, n_periods * n_per_period + 1)
    ff = inverse_dynamics(traj.robot, reference.sample(t))
    return t, ff.tension


def assert_feasible(reference: TransitionFromRest, allow_infeasible: bool = False) -> list[Condition]:
    """Evaluate the conditions and the exact tensions; raise on the first failure unless allowed."""
    conds = conditions(reference.trajectory)
    failures = [str(c) for c in conds if not c.holds]
    t, tension = exact_tension_check(reference)
    if not np.all(np.isfinite(tension)):
        i = int(np.argmax(~np.isfinite(tension).all(axis=1)))
        failures.append(f"exact solve singular (M not invertible) at t={t[i]:.4f} s")
    else:
        i, j = np.unravel_index(np.argmin(tension), tension.shape)
        if tension[i, j] <= 0:
            failures.append(f"exact tension of cable {j + 1} is {tension[i, j]:.6g} N at t={t[i]:.4f} s "
                            f"(must be > 0; transition ends at {reference.duration:.4f} s)")
    if failures and not allow_infeasible:
        raise InfeasibleTrajectoryError(
            f"trajectory {reference.trajectory.name!r} refused: " + "; ".join(failures)
            + ". Pass allow_infeasible=True (CLI: --allow-infeasible) to go on anyway.")
    return conds
