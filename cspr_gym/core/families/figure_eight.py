"""A horizontal figure-eight through the static equilibrium: the fifth family, not from the paper.

It shows a family the paper gives no closed form for: its motion has two harmonics (w along the
eight's axis, 2 w across it), so neither eq. (66) nor a sufficient condition of Section IV
applies. `conditions()` and `closed_form_stiffness()` say so (an empty list, None), and the
exact tension check of `core.feasibility` alone decides whether a design is feasible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from cspr_gym.core.errors import check_range
from cspr_gym.core.family import Trajectory, check_omega, check_z_s, chosen_or_pendulum_omega
from cspr_gym.core.robot import Robot


@dataclass(frozen=True)
class FigureEight(Trajectory):
    """A lemniscate of Gerono at height z_s, constant (level) orientation:

        p = p_s + mu1 sin(w t) u + mu2 sin(2 w t) v,   u = (cos alpha, sin alpha, 0), v = (-sin alpha, cos alpha, 0)

    alpha: angle of the eight's long axis from x; mu1: half its length [m]; mu2: half its width
    [m]; omega_rad_s: w [rad/s], None for the pendulum frequency sqrt(-g / z_s).

    The defaults (w = 2.2 rad/s, below the pendulum's 2.557) keep every exact tension above
    0.15 N while 61% of the period lies outside the static workspace (`cspr trajectory
    figure-eight`); at the pendulum frequency the 2 w harmonic slackens cable 5 (-0.06 N).
    """

    name: ClassVar[str] = "figure-eight"
    env_name: ClassVar[str] = "FigureEight"
    alpha: float = 0.0
    z_s: float = -1.5
    mu1: float = 0.6
    mu2: float = 0.1
    omega_rad_s: float | None = 2.2
    robot: Robot = field(default_factory=Robot.prototype)

    def __post_init__(self):
        check_z_s(self.z_s)
        for k in ("alpha", "mu1", "mu2"):
            check_range(k, getattr(self, k))
        check_omega(self.omega_rad_s)

    @property
    def omega(self) -> float:
        """Angular frequency w of the eight (its crossing harmonic runs at 2 w) [rad/s]."""
        return chosen_or_pendulum_omega(self.omega_rad_s, self.z_s, self.robot)


    def _position(self, t):
        w = self.omega
        u = np.array([math.cos(self.alpha), math.sin(self.alpha), 0.0])
        v = np.array([-math.sin(self.alpha), math.cos(self.alpha), 0.0])
        s1, c1 = np.sin(w * t)[:, None], np.cos(w * t)[:, None]
        s2, c2 = np.sin(2 * w * t)[:, None], np.cos(2 * w * t)[:, None]
        p = self.center + self.mu1 * s1 * u + self.mu2 * s2 * v
        pd = self.mu1 * w * c1 * u + 2 * self.mu2 * w * c2 * v
        pdd = -self.mu1 * w**2 * s1 * u - 4 * self.mu2 * w**2 * s2 * v
        return p, pd, pdd
