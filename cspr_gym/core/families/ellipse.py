"""Extended elliptical translation (Section IV-C-1, eqs. 66-69)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from cspr_gym.core.errors import check_range
from cspr_gym.core.family import Condition, Trajectory, check_z_s, harmonic
from cspr_gym.core.robot import Robot


@dataclass(frozen=True)
class Ellipse(Trajectory):
    """Extended elliptical translation (eq. 67), constant orientation, omega_n = sqrt(-g/z_s).

    alpha: angle of the major axis from x; mu1, mu2: semi-axes; mu_zc: z amplitude.
    """

    name: ClassVar[str] = "ellipse"
    env_name: ClassVar[str] = "Ellipse"
    alpha: float = math.pi / 4
    z_s: float = -1.5
    mu1: float = 1.0
    mu2: float = 0.6
    mu_zc: float = 0.4
    robot: Robot = field(default_factory=Robot.prototype)

    def __post_init__(self):
        check_z_s(self.z_s)
        for k in ("alpha", "mu1", "mu2", "mu_zc"):
            check_range(k, getattr(self, k))

    @property
    def omega(self) -> float:
        """Angular frequency of the motion [rad/s]."""
        return math.sqrt(-self.robot.g / self.z_s)


    def _position(self, t):
        ca, sa = math.cos(self.alpha), math.sin(self.alpha)
        c = [self.mu1 * ca, self.mu1 * sa, self.mu_zc]
        s = [-self.mu2 * sa, self.mu2 * ca, 0.0]
        return harmonic(t, self.omega, self.center, c, s)

    def conditions(self) -> list[Condition]:
        """(68): the denominator and the three per-cable numerators; (69): their sufficient bound."""
        d, r = self.robot.d, self.robot.r
        mu1, mu2, mzc, zs, al = self.mu1, self.mu2, self.mu_zc, self.z_s, self.alpha
        lhs69 = math.sqrt(4 * d**2 * (mu1**2 + mu2**2) + r**2 * mzc**2)
        per_cable = max(
            math.hypot(sgn * 2 * d * mu1 * math.sin(a) + r * mzc, 2 * d * mu2 * math.cos(a))
            for sgn, a in ((1, al), (-1, al - math.pi / 3), (-1, al + math.pi / 3)))
        return [
            Condition("(68)", zs + d + abs(mzc), 0.0, "<", "z_s + d < -|mu_zc|: denominator of (68) < 0"),
            Condition("(68)k'", per_cable, -zs * r, "<", "max_j of the three per-cable inequalities < -z_s r"),
            Condition("(69)", lhs69, -zs * r, "<", "sqrt(4 d^2 (mu1^2 + mu2^2) + r^2 mu_zc^2) < -z_s r"),
        ]

    def closed_form_stiffness(self, t, printed: bool = False) -> np.ndarray:
        """Eq. (66) on the ellipse (equal to the printed eq. 68)."""
        return ellipse_stiffness_66(self.robot, self.omega, self.sample(t).p)


def ellipse_stiffness_66(robot: Robot, omega_n: float, p) -> np.ndarray:
    """Eq. (66): k_j = m w_n^2 k'_j / (6 r (z + d)), k_j = k_{j+3}, for pure translation."""
    x, y, z = np.moveaxis(np.asarray(p, float), -1, 0)
    d, r = robot.d, robot.r
    s3 = math.sqrt(3.0)
    k1 = 2 * d * y + r * z
    k2 = d * (s3 * x - y) + r * z
    k3 = -d * (s3 * x + y) + r * z
    scale = robot.mass * omega_n**2 / (6 * r * (z + d))
    kp = np.stack([k1, k2, k3, k1, k2, k3], axis=-1)
    return scale[..., None] * kp


def ellipse_stiffness_68(traj: Ellipse, t) -> np.ndarray:
    """Eq. (68): eq. (66) with the ellipse (67) substituted, as printed."""
    t = np.atleast_1d(np.asarray(t, float))
    rob = traj.robot
    d, r, w = rob.d, rob.r, traj.omega
    mu1, mu2, mzc, zs, al = traj.mu1, traj.mu2, traj.mu_zc, traj.z_s, traj.alpha
    cw, sw = np.cos(w * t), np.sin(w * t)
    a2, a3 = al - math.pi / 3, al + math.pi / 3
    k1 = (2 * d * mu1 * math.sin(al) + r * mzc) * cw + 2 * d * mu2 * math.cos(al) * sw + r * zs
    k2 = (-2 * d * mu1 * math.sin(a2) + r * mzc) * cw - 2 * d * mu2 * math.cos(a2) * sw + r * zs
    k3 = (-2 * d * mu1 * math.sin(a3) + r * mzc) * cw - 2 * d * mu2 * math.cos(a3) * sw + r * zs
    scale = rob.mass * w**2 / (6 * r * (zs + d + mzc * cw))
    return scale[:, None] * np.stack([k1, k2, k3, k1, k2, k3], axis=-1)
