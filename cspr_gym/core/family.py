"""What a trajectory family is: the sample it returns, the conditions it states, the base class.

A family is a frozen dataclass subclassing `Trajectory` whose fields are its design parameters
(defaults: the paper's examples, where the paper has one) plus the robot it is planned for. It
owns everything the project knows about it:

- `sample(t)`: position, orientation and their derivatives at every t (from `_position`, `_angles`);
- `conditions()`: the paper's sufficient positive-tension conditions, evaluated ([] where the
  family has none in closed form: the exact tension check of `core.feasibility` then decides);
- `closed_form_stiffness(t)`: the paper's closed-form k_j (None where there is none: the exact
  inverse dynamics is then the only feedforward);
- `report_figures()`: the family's own figures for `cspr trajectory` (e.g. eqs. 84-91).

Each family lives in its own file under `core/families/` and is registered in `FAMILIES`
(`core/trajectories.py`); docs/trajectories.md has the recipe.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cspr_gym.core.errors import check_finite, check_range
from cspr_gym.core.orientation import tilt_torsion_quaternion, tilt_torsion_rates
from cspr_gym.core.robot import Robot


@dataclass(frozen=True)
class TrajectorySample:
    """Reference motion at times t (N,). Body-frame omega, omega_dot as in eq. (3)."""

    t: np.ndarray
    p: np.ndarray  # (N, 3) centre of mass [m]
    p_dot: np.ndarray  # (N, 3) [m/s]
    p_ddot: np.ndarray  # (N, 3) [m/s^2]
    Q: np.ndarray  # (N, 3, 3) platform to fixed frame
    quat: np.ndarray  # (N, 4) [w, x, y, z]
    omega: np.ndarray  # (N, 3) [rad/s], platform frame
    omega_dot: np.ndarray  # (N, 3) [rad/s^2], platform frame

    def __len__(self) -> int:
        return len(self.t)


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


class Trajectory:
    """Base of the periodic families: position from `_position`, angles from `_angles`.

    A subclass sets `name` (the CLI and config name), `env_name` (its Gymnasium id is
    cspr_gym/<env_name>-v0) and `summary_figures` (keys of `report_figures()` that
    `cspr trajectory` prints), and overrides what it knows.
    """

    name: ClassVar[str]
    env_name: ClassVar[str]
    summary_figures: ClassVar[tuple[str, ...]] = ()
    robot: Robot

    @property
    def omega(self) -> float:
        """Angular frequency of the periodic motion [rad/s]."""
        raise NotImplementedError

    @property
    def period(self) -> float:
        """Period of the motion [s]."""
        return 2 * math.pi / self.omega

    @property
    def center(self) -> np.ndarray:
        """Central static equilibrium p_s = (0, 0, z_s), where a transition from rest starts
        (a family centred elsewhere overrides it)."""
        return np.array([0.0, 0.0, self.z_s])

    def _position(self, t):
        raise NotImplementedError

    def _angles(self, t):
        """(phi, theta, sigma), their rates and accelerations, each (N, 3)."""
        z = np.zeros((len(t), 3))
        return z, z, z

    def sample(self, t) -> TrajectorySample:
        """Position, orientation and their derivatives at times t."""
        t = as_times(t)
        p, v, a = self._position(t)
        return assemble(t, p, v, a, *self._angles(t))

    def parameters(self) -> dict:
        """The design parameters, as plain values (JSON)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "robot"}

    def conditions(self) -> list[Condition]:
        """The paper's sufficient positive-tension conditions, evaluated; [] where the family has
        none in closed form (the exact tension check then decides alone)."""
        return []

    def closed_form_stiffness(self, t: np.ndarray, printed: bool = False) -> np.ndarray | None:
        """The closed-form k_j on the periodic motion at times t, (N, 6); None where there is none.
        printed=True: the formula as the paper prints it, where that differs (docs/errata.md)."""
        return None

    def report_figures(self) -> dict:
        """The family's own figures for its report (JSON values); {} where it has none."""
        return {}


def as_times(t) -> np.ndarray:
    """t as a finite 1-D float array (a scalar becomes one sample)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.ndim != 1:
        raise ValueError(f"t must be a scalar or 1-D array; got shape {t.shape}")
    check_finite("t", t)
    return t


def check_z_s(z_s: float) -> float:
    """The centre's height z_s, which must lie below the cable exits (z_s < 0)."""
    return check_range("z_s", z_s, high=0.0, high_open=True)


def check_theta0(theta0: float) -> float:
    """A constant tilt theta0 in (-pi/2, pi/2)."""
    return check_range("theta0", theta0, low=-math.pi / 2, high=math.pi / 2,
                       low_open=True, high_open=True)


OMEGA_RANGE = (1e-3, 1e3)  # rad/s: periods from 6.3 ms to 105 min, so an episode's length stays bounded


def check_omega(omega_rad_s: float | None) -> None:
    """An optional chosen frequency: None, or a number in OMEGA_RANGE [rad/s] (a period from
    6.3 ms to 105 min: the floor bounds an episode's length before any table is sized)."""
    if omega_rad_s is not None:
        check_range("omega_rad_s", omega_rad_s, low=OMEGA_RANGE[0], high=OMEGA_RANGE[1])


def chosen_or_pendulum_omega(omega_rad_s: float | None, z_s: float, robot: Robot) -> float:
    """omega_rad_s, or where it is None the pendulum frequency sqrt(-g / z_s) [rad/s]."""
    return math.sqrt(-robot.g / z_s) if omega_rad_s is None else float(omega_rad_s)


def assemble(t, p, v, a, angles, rates, accels) -> TrajectorySample:
    """A TrajectorySample from positions and tilt-torsion angles with their derivatives."""
    Q, omega, omega_dot = tilt_torsion_rates(angles, rates, accels)
    quat = tilt_torsion_quaternion(angles[:, 0], angles[:, 1], angles[:, 2])
    return TrajectorySample(t=t, p=p, p_dot=v, p_ddot=a, Q=Q, quat=quat, omega=omega,
                            omega_dot=omega_dot)


def harmonic(t, omega, center, c, s):
    """p = center + c cos(wt) + s sin(wt) and its derivatives (eqs. 25-27)."""
    cw, sw = np.cos(omega * t)[:, None], np.sin(omega * t)[:, None]
    c, s = np.asarray(c, float), np.asarray(s, float)
    p = center + c * cw + s * sw
    v = omega * (-c * sw + s * cw)
    a = -omega**2 * (c * cw + s * sw)
    return p, v, a


def spin_angles(t, omega, phase, theta0):
    """phi = omega t + phase, theta = theta0, sigma = 0 (eqs. 40, 55, 87)."""
    n = len(t)
    angles = np.zeros((n, 3))
    rates = np.zeros((n, 3))
    angles[:, 0] = omega * t + phase
    angles[:, 1] = theta0
    rates[:, 0] = omega
    return angles, rates, np.zeros((n, 3))
