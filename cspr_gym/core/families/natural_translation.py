"""Natural pure translation (Section IV-B-1, eqs. 25-29)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from cspr_gym.core.errors import check_range
from cspr_gym.core.family import Condition, Trajectory, check_z_s, harmonic
from cspr_gym.core.robot import Robot


@dataclass(frozen=True)
class NaturalTranslation(Trajectory):
    """Natural pure translation (eqs. 25-27): p = p_s + c cos(w_n t) + s sin(w_n t), Q = 1.

    Constant stiffnesses k_sj = -m g / (6 z_s) need d = 0 (Section IV-B-1), so the default
    robot is the prototype with its attachment points moved to the centre of mass.
    """

    name: ClassVar[str] = "natural-translation"
    env_name: ClassVar[str] = "NaturalTranslation"
    z_s: float = -1.5
    mu_xc: float = 0.5
    mu_yc: float = 0.0
    mu_zc: float = 0.2
    mu_xs: float = 0.0
    mu_ys: float = 0.25
    mu_zs: float = 0.0
    robot: Robot = field(default_factory=lambda: Robot.prototype(d=0.0))

    def __post_init__(self):
        check_z_s(self.z_s)
        for k in ("mu_xc", "mu_yc", "mu_zc", "mu_xs", "mu_ys", "mu_zs"):
            check_range(k, getattr(self, k))

    @property
    def omega(self) -> float:
        """Natural frequency sqrt(-g / z_s), eq. (20) [rad/s]."""
        return math.sqrt(-self.robot.g / self.z_s)  # eq. (20)


    @property
    def c(self):
        """Amplitudes mu_c of the cosine terms (x, y, z)."""
        return np.array([self.mu_xc, self.mu_yc, self.mu_zc])

    @property
    def s(self):
        """Amplitudes mu_s of the sine terms (x, y, z)."""
        return np.array([self.mu_xs, self.mu_ys, self.mu_zs])

    def _position(self, t):
        return harmonic(t, self.omega, self.center, self.c, self.s)

    def conditions(self) -> list[Condition]:
        """(29): d = 0; and the whole motion below the cable exits."""
        z_top = self.z_s + math.hypot(self.mu_zc, self.mu_zs)
        return [
            Condition("(29)", self.robot.d, 0.0, "==", "d = 0: sum k_sj a_j = 0 with k_j = k_{j+3}"),
            Condition("z<0", z_top, 0.0, "<", "highest z = z_s + |(mu_zc, mu_zs)| below the exits"),
        ]

    def closed_form_stiffness(self, t, printed: bool = False) -> np.ndarray:
        """k_sj = -m g / (6 z_s), constant (Section IV-B-1)."""
        t = np.atleast_1d(np.asarray(t, float))
        return np.full((len(t), 6), -self.robot.mass * self.robot.g / (6 * self.z_s))
