"""Natural combined motion (Section IV-B-2, eqs. 53-65)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from cspr_gym.core.family import Condition, Trajectory, check_theta0, check_z_s, harmonic, spin_angles
from cspr_gym.core.robot import Robot


@dataclass(frozen=True)
class NaturalCombined(Trajectory):
    """Natural combined motion (eqs. 53-61, 65): a horizontal circle at z_s with constant tilt.

    The radius mu (eq. 54) and frequency omega (eqs. 58, 81: omega^2 = K_n / m, with K_n
    depending on omega) follow from z_s, theta0 and the robot; omega is the root of that
    fixed point nearest omega_n = sqrt(K_s / m).
    direction: "ccw" (eq. 55) or "cw" (eq. 56).
    """

    name: ClassVar[str] = "natural-combined"
    env_name: ClassVar[str] = "NaturalCombined"
    summary_figures: ClassVar[tuple[str, ...]] = ("mu_m",)
    z_s: float = -1.5
    theta0: float = math.pi / 6
    direction: str = "ccw"
    robot: Robot = field(default_factory=Robot.prototype)

    def __post_init__(self):
        check_z_s(self.z_s)
        check_theta0(self.theta0)
        if self.direction not in ("ccw", "cw"):
            raise ValueError(f"direction must be 'ccw' or 'cw'; got {self.direction!r}")
        if self.z_s + self.robot.d * math.cos(self.theta0) >= 0:
            raise ValueError(
                f"z_s + d cos(theta0) must be < 0 (eq. 60); got {self.z_s + self.robot.d * math.cos(self.theta0):g}")

    @property
    def K_s(self) -> float:
        """Total constant stiffness 6 k_s, eq. (65)."""
        return -self.robot.mass * self.robot.g / (self.z_s + self.robot.d * math.cos(self.theta0))

    @property
    def omega_n(self) -> float:
        """Natural frequency sqrt(K_s / m), eq. (61) [rad/s]."""
        return math.sqrt(self.K_s / self.robot.mass)  # eq. (61)

    @property
    def omega(self) -> float:
        """Angular frequency of the motion [rad/s]."""
        m, d, K = self.robot.mass, self.robot.d, self.K_s
        cI = self.robot.inertia_coefficient(self.theta0)
        c0, z = math.cos(self.theta0), self.z_s
        if d == 0.0 or cI == 0.0:
            return self.omega_n
        # m W (d z K - cI W) = K (d z K - cI W) + d^2 K^2 c0, with W = omega^2 (eq. 58, 81)
        A, B, C = -m * cI, m * d * z * K + K * cI, -(d * z * K**2 + d**2 * K**2 * c0)
        roots = np.roots([A, B, C])
        real = roots[np.isreal(roots)].real
        real = real[real > 0]
        if real.size == 0:
            raise ValueError(f"no real frequency solves eq. (58) for z_s={z}, theta0={self.theta0}")
        W = real[np.argmin(np.abs(real - K / m))]
        return math.sqrt(W)

    @property
    def mu(self) -> float:
        """Circle radius, eq. (54) at z = z_s."""
        cI = self.robot.inertia_coefficient(self.theta0)
        if self.robot.d == 0.0:
            return -self.z_s * math.tan(self.theta0)
        return (self.omega**2 * cI / (self.robot.d * self.K_s) - self.z_s) * math.tan(self.theta0)


    def _position(self, t):
        sign = 1.0 if self.direction == "ccw" else -1.0
        return harmonic(t, self.omega, self.center, [self.mu, 0, 0], [0, sign * self.mu, 0])

    def _angles(self, t):
        # ccw: phi = wt - pi/2 (eq. 55). cw: phi = -wt - pi/2; the printed (56), phi = wt + pi/2,
        # violates x cos(phi) + y sin(phi) = 0 (eq. 52), see docs/errata.md.
        sign = 1.0 if self.direction == "ccw" else -1.0
        return spin_angles(t, sign * self.omega, -math.pi / 2, self.theta0)

    def conditions(self) -> list[Condition]:
        """(59): K_n > 0; (60): z_s + d cos(theta0) < 0."""
        d = self.robot.d
        cI = self.robot.inertia_coefficient(self.theta0)
        c0 = math.cos(self.theta0)
        bound = cI * self.omega**2 / (d * self.K_s) - d * c0 if d != 0 else math.inf
        return [
            Condition("(59)", self.z_s, bound, "<", "z_s < c_I w^2 / (d K_s) - d cos(theta0): K_n > 0"),
            Condition("(60)", self.z_s + d * c0, 0.0, "<", "z_s + d cos(theta0) < 0"),
        ]

    def closed_form_stiffness(self, t, printed: bool = False) -> np.ndarray:
        """Eq. (65): k_sj = -m g / (6 (z_s + d cos(theta0))), constant."""
        t = np.atleast_1d(np.asarray(t, float))
        rob = self.robot
        return np.full((len(t), 6), -rob.mass * rob.g / (6 * (self.z_s + rob.d * math.cos(self.theta0))))

    def report_figures(self) -> dict:
        """The radius mu of eq. (54)."""
        return {"mu_m": self.mu}
