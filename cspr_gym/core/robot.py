"""The 6-cable CSPR as data: attachment points, mass properties, inverse kinematics.

Notation follows Jiang, Barnett & Gosselin (T-RO 2018), Section II-B and IV-A.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cspr_gym.core.errors import check_finite, check_range

GRAVITY = 9.81  # m/s^2; the paper's omega = 2.5573 rad/s for z_s = -1.5 m needs exactly this


@dataclass(frozen=True)
class Robot:
    """A 6-cable suspended robot.

    b: (6, 3) cable exit points B_j in the fixed frame [m] (eq. 62).
    a: (6, 3) platform attachment points A_j relative to the centre of mass, platform frame [m]
       (eq. 63, a_j = a'_j + d).
    mass [kg], inertia (3,) principal moments about the centre of mass [kg m^2],
    d: height of the attachment centre C_G above the centre of mass [m] (d = [0, 0, d]).
    """

    b: np.ndarray
    a: np.ndarray
    mass: float
    inertia: np.ndarray
    d: float
    g: float = GRAVITY
    R: float = field(default=float("nan"))
    r: float = field(default=float("nan"))

    def __post_init__(self):
        b = np.asarray(self.b, dtype=float)
        a = np.asarray(self.a, dtype=float)
        inertia = np.asarray(self.inertia, dtype=float)
        if b.shape != (6, 3):
            raise ValueError(f"b must have shape (6, 3); got {b.shape}")
        if a.shape != (6, 3):
            raise ValueError(f"a must have shape (6, 3); got {a.shape}")
        if inertia.shape != (3,):
            raise ValueError(f"inertia must be 3 principal moments; got shape {inertia.shape}")
        check_finite("b", b)
        check_finite("a", a)
        check_range("mass", self.mass, low=0.0, low_open=True)
        check_finite("d", self.d)
        check_range("g", self.g, low=0.0, low_open=True)
        for name, v in zip(("Ixx", "Iyy", "Izz"), inertia):
            check_range(name, v, low=0.0, low_open=True)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "inertia", inertia)

    @classmethod
    def prototype(
        cls,
        R: float = 0.68,
        r: float = 0.1,
        d: float = 0.035,
        mass: float = 0.316,
        Ixx: float = 1.1e-3,
        Izz: float = 1.6e-3,
        g: float = GRAVITY,
    ) -> Robot:
        """The paper's prototype (Tables I-II, eqs. 62-63).

        The paper omits the inertia; Ixx = Iyy = 1.1e-3, Izz = 1.6e-3 kg m^2 reproduce its
        reported combined-motion figures (2 sqrt(7) max|eta| = 0.119 m^2, N_Kn min = 1.636).
        Cables j and j+3 share an attachment point on the platform.
        """
        check_range("R", R, low=0.0, low_open=True)
        check_range("r", r, low=0.0, low_open=True)
        j = np.arange(6)
        beta_b = j * math.pi / 3 + math.pi / 6
        beta_a = -2 * j * math.pi / 3 + math.pi / 2
        b = R * np.stack([np.cos(beta_b), np.sin(beta_b), np.zeros(6)], axis=1)
        a = np.stack([r * np.cos(beta_a), r * np.sin(beta_a), np.full(6, float(d))], axis=1)
        return cls(b=b, a=a, mass=mass, inertia=np.array([Ixx, Ixx, Izz]), d=float(d), g=g,
                   R=float(R), r=float(r))

    def with_changes(self, **changes) -> Robot:
        """A prototype with some of R, r, d, mass, Ixx, Izz, g changed."""
        allowed = {"R", "r", "d", "mass", "Ixx", "Izz", "g"}
        unknown = set(changes) - allowed
        if unknown:
            raise ValueError(f"unknown robot parameter(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
        if not (math.isfinite(self.R) and math.isfinite(self.r)):
            raise ValueError("with_changes needs a robot built by Robot.prototype")
        base = dict(R=self.R, r=self.r, d=self.d, mass=self.mass, Ixx=float(self.inertia[0]),
                    Izz=float(self.inertia[2]), g=self.g)
        base.update(changes)
        return Robot.prototype(**base)

    @property
    def a_prime(self) -> np.ndarray:
        """a'_j: attachment points relative to their geometric centre C_G (Fig. 1)."""
        return self.a - np.array([0.0, 0.0, self.d])

    def inertia_coefficient(self, theta0: float) -> float:
        """c_I of eq. (47): -Izz (1 - cos theta0) - Ixx cos theta0 (needs Ixx = Iyy)."""
        Ixx, _, Izz = self.inertia
        return -Izz * (1 - math.cos(theta0)) - Ixx * math.cos(theta0)

    def cable_vectors(self, p: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """rho_j = p + Q a_j - b_j (eq. 1), from B_j to A_j. p (..., 3), Q (..., 3, 3) -> (..., 6, 3)."""
        p = np.asarray(p, dtype=float)
        Q = np.asarray(Q, dtype=float)
        Qa = np.einsum("...ik,jk->...ji", Q, self.a)
        return p[..., None, :] + Qa - self.b

    def cable_lengths(self, p: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """Effective cable lengths rho_j = |rho_j| (eq. 1), shape (..., 6)."""
        return np.linalg.norm(self.cable_vectors(p, Q), axis=-1)

    def cable_directions(self, p: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """Unit vectors e_j = rho_j / rho_j, from B_j towards A_j, shape (..., 6, 3)."""
        rho = self.cable_vectors(p, Q)
        return rho / np.linalg.norm(rho, axis=-1, keepdims=True)

    def wrench_matrix(self, p: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """M of eq. (7): columns [rho_j; rho_j x Q a_j], shape (..., 6, 6)."""
        rho = self.cable_vectors(np.asarray(p, float), np.asarray(Q, float))
        Qa = np.einsum("...ik,jk->...ji", np.asarray(Q, float), self.a)
        top = np.swapaxes(rho, -1, -2)
        bottom = np.swapaxes(np.cross(rho, Qa), -1, -2)
        return np.concatenate([top, bottom], axis=-2)

    def as_dict(self) -> dict:
        """The robot's parameters as plain values (JSON)."""
        return {"R": self.R, "r": self.r, "d": self.d, "mass": self.mass,
                "inertia": self.inertia.tolist(), "g": self.g}

