"""Extended combined motion (Section IV-C-2, eqs. 70-91)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from cspr_gym.core.errors import check_range
from cspr_gym.core.family import (
    Condition,
    Trajectory,
    check_omega,
    check_theta0,
    check_z_s,
    chosen_or_pendulum_omega,
    harmonic,
    spin_angles,
)
from cspr_gym.core.robot import Robot


@dataclass(frozen=True)
class Combined(Trajectory):
    """Extended combined motion (eqs. 86-87): circle of radius mu, z oscillation mu_zs, tilt theta0.

    omega: None means the paper's choice sqrt(-g / z_s).
    """

    name: ClassVar[str] = "combined"
    env_name: ClassVar[str] = "Combined"
    summary_figures: ClassVar[tuple[str, ...]] = ("NK_max_N", "DK_max_m", "zeta_r_min_m2", "eta_bound_m2",
                                                  "NKn_min")
    z_s: float = -1.5
    mu: float = 1.2
    theta0: float = math.pi / 4
    mu_zs: float = 0.72
    omega_rad_s: float | None = None
    robot: Robot = field(default_factory=Robot.prototype)

    def __post_init__(self):
        check_z_s(self.z_s)
        check_theta0(self.theta0)
        check_range("mu", self.mu)
        check_range("mu_zs", self.mu_zs)
        check_omega(self.omega_rad_s)

    @property
    def omega(self) -> float:
        """Angular frequency of the motion [rad/s]."""
        return chosen_or_pendulum_omega(self.omega_rad_s, self.z_s, self.robot)


    def _position(self, t):
        return harmonic(t, self.omega, self.center, [self.mu, 0, 0], [0, self.mu, self.mu_zs])

    def _angles(self, t):
        return spin_angles(t, self.omega, -math.pi / 2, self.theta0)

    def conditions(self) -> list[Condition]:
        """(84), (88)-(91), evaluated (combined_figures)."""
        return list(combined_figures(self)["conditions"])

    def closed_form_stiffness(self, t, printed: bool = False) -> np.ndarray:
        """Eq. (76), with the corrected h_1 unless printed=True (docs/errata.md)."""
        return combined_stiffness_76(self, t, printed=printed)

    def report_figures(self) -> dict:
        """Eqs. (84)-(91), the tight eta bound and how far k_j = k_{j+3} is from the exact solve."""
        from cspr_gym.core.feedforward import inverse_dynamics

        fig = combined_figures(self)
        eta = combined_eta_over_period(self)
        t = np.linspace(0, self.period, 2000, endpoint=False)
        k = inverse_dynamics(self.robot, self.sample(t)).k
        return dict(NK_max_N=fig["NK_max_N"], DK_max_m=fig["DK_max_m"], zeta_r_min_m2=fig["zeta_r_min_m2"],
                    eta_bound_m2=fig["eta_bound_m2"], NKn_min=fig["NKn_min"], NK1_N=fig["NK1_N"],
                    eta_bound_tight_m2=2 * eta["max_abs_eta_m2"],
                    symmetric_stiffness_max_rel_error=float(np.max(np.abs(k[:, :3] / k[:, 3:] - 1))))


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


def combined_terms(traj: Combined, t) -> dict:
    """K (eq. 83), c_w1 (eq. 71), zeta (eq. 73), eta = c_w1 / K, phi, z along the trajectory."""
    t = np.atleast_1d(np.asarray(t, float))
    rob = traj.robot
    m, g, d = rob.mass, rob.g, rob.d
    w, mu, th = traj.omega, traj.mu, traj.theta0
    c0, s0 = math.cos(th), math.sin(th)
    cI = rob.inertia_coefficient(th)
    z = traj.z_s + traj.mu_zs * np.sin(w * t)
    z_ddot = -traj.mu_zs * w**2 * np.sin(w * t)
    phi = w * t - math.pi / 2
    N_K = -m * (g + z_ddot) * c0 - m * mu * w**2 * s0
    D_K = z * c0 - mu * s0 + d
    K = N_K / D_K
    c_w1 = w**2 * cI * s0 - d * K * (z * s0 + mu * c0)
    zeta = mu * s0 - z * c0
    return dict(K=K, N_K=N_K, D_K=D_K, c_w1=c_w1, zeta=zeta, eta=c_w1 / K, phi=phi, z=z)


def combined_eta_over_period(traj: Combined, n: int = 4001) -> dict:
    """max |eta| sampled over a period: how conservative (90) is, and the tight bound 2 max|eta|."""
    t = np.linspace(0, traj.period, n)
    c = combined_terms(traj, t)
    return dict(max_abs_eta_m2=float(np.abs(c["eta"]).max()),
                min_zeta_r_m2=float((c["zeta"] * traj.robot.r).min()))


def combined_stiffness_76(traj: Combined, t, printed: bool = False) -> np.ndarray:
    """Eq. (76): k_j = (K + h_j) / 6, k_{j+3} = k_j, with xi = c_w1 / (zeta r).

    Correct h_1 = 2 xi cos(phi), from eqs. (72) and (75); the printed
    h_1 = -2 sqrt(7) xi cos(phi + delta_phi1) (printed=True) does not satisfy sum h_j = 0.
    """
    c = combined_terms(traj, t)
    xi = c["c_w1"] / (c["zeta"] * traj.robot.r)
    phi = c["phi"]
    if printed:
        delta = math.atan2(math.sqrt(3) / math.sqrt(7), 2 / math.sqrt(7))
        h1 = -2 * math.sqrt(7) * xi * np.cos(phi + delta)
    else:
        h1 = 2 * xi * np.cos(phi)
    h2 = -2 * xi * np.cos(phi - math.pi / 3)
    h3 = -2 * xi * np.cos(phi + math.pi / 3)
    k = (c["K"][:, None] + np.stack([h1, h2, h3], axis=-1)) / 6
    return np.concatenate([k, k], axis=-1)
