"""The trajectory families by name, and the transition from rest that starts every episode.

`FAMILIES` is the one registry: the CLI's names, the Gymnasium ids (cspr_gym/<env_name>-v0),
the env's `trajectory` keyword and the tests' parametrisations all follow from it. Each family
is one class in one file under `core/families/` (what a family provides: `core/family.py`);
docs/trajectories.md has the recipe for adding one. Every family samples arrays of t and
returns a TrajectorySample with position, velocity, acceleration, orientation (matrix and
quaternion) and body-frame angular velocity and acceleration at every t.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from cspr_gym.core.errors import check_int, check_range
from cspr_gym.core.families.combined import Combined
from cspr_gym.core.families.ellipse import Ellipse
from cspr_gym.core.families.figure_eight import FigureEight
from cspr_gym.core.families.natural_combined import NaturalCombined
from cspr_gym.core.families.natural_translation import NaturalTranslation
from cspr_gym.core.family import Condition, Trajectory, TrajectorySample, as_times, assemble
from cspr_gym.core.robot import Robot

__all__ = ["FAMILIES", "MAX_PERIODS", "ROBOT_KEYS", "Combined", "Condition", "Ellipse", "FigureEight",
           "NaturalCombined", "NaturalTranslation", "Trajectory", "TrajectorySample", "TransitionFromRest",
           "make_trajectory"]

FAMILIES: dict[str, type[Trajectory]] = {
    cls.name: cls for cls in (NaturalTranslation, NaturalCombined, Ellipse, Combined, FigureEight)
}
ROBOT_KEYS = ("R", "r", "d", "mass", "Ixx", "Izz")


def env_ids() -> dict[str, str]:
    """The Gymnasium id of every family: {"cspr_gym/<env_name>-v0": family name}."""
    return {f"cspr_gym/{cls.env_name}-v0": name for name, cls in FAMILIES.items()}


def make_trajectory(name: str, **params) -> Trajectory:
    """Build a family by its CLI name with design and robot parameters (e.g. mu=1.0, d=0.0)."""
    if name not in FAMILIES:
        raise ValueError(f"unknown trajectory {name!r}; choose one of {sorted(FAMILIES)}")
    cls = FAMILIES[name]
    fields = {f.name for f in dataclasses.fields(cls)} - {"robot"}
    unknown = set(params) - fields - set(ROBOT_KEYS)
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {sorted(unknown)} for trajectory {name!r}; "
            f"allowed: {sorted(fields)} and robot parameters {list(ROBOT_KEYS)}")
    text_fields = {f.name for f in dataclasses.fields(cls) if isinstance(f.default, str)}
    optional = {f.name for f in dataclasses.fields(cls) if "None" in str(f.type)}  # None: the family's own choice
    for key, value in params.items():
        if key not in text_fields and not (key in optional and value is None):
            check_range(key, value)
    robot_changes = {k: params.pop(k) for k in ROBOT_KEYS if k in params}
    robot = cls().robot if not robot_changes else cls().robot.with_changes(**robot_changes)
    return cls(robot=robot, **params)


def _smoothstep7(u):
    """C3 blend 0 -> 1 on u in [0, 1]: value, first and second derivative in u."""
    u = np.clip(u, 0.0, 1.0)
    s = u**4 * (35 - 84 * u + 70 * u**2 - 20 * u**3)
    ds = 140 * u**3 * (1 - u) ** 3
    dds = 420 * u**2 * (1 - u) ** 2 * (1 - 2 * u)
    return s, ds, dds


MAX_PERIODS = 1000  # periods of a transition or an episode: bounds every table sized by them


@dataclass(frozen=True)
class TransitionFromRest:
    """Start at rest at the trajectory's static equilibrium and blend into the periodic motion.

    For t < T = n_periods * period the displacement from the centre p_s and the tilt and
    torsion are scaled by a C3 blend b(t/T) (b = 0, b' = b'' = b''' = 0 at both ends), the
    azimuth phi keeps its periodic value. At t = 0 the platform is at p_s, level and at rest;
    from t = T on the reference is exactly the periodic trajectory (same phase: T is a whole
    number of periods). This plays the role of the transitions of ref. [15] in the paper.
    """

    trajectory: Trajectory
    n_periods: int = 4

    def __post_init__(self):
        check_int("transition periods", self.n_periods, low=0, high=MAX_PERIODS)

    @property
    def duration(self) -> float:
        """Length of the transition from rest to the periodic motion [s]."""
        return self.n_periods * self.trajectory.period

    @property
    def robot(self) -> Robot:
        """The trajectory's robot."""
        return self.trajectory.robot

    def episode_duration(self, periods: int) -> float:
        """The transition and `periods` whole periods (1 to MAX_PERIODS) of the periodic motion [s]."""
        check_int("periods", periods, low=1, high=MAX_PERIODS)
        return self.duration + periods * self.trajectory.period

    def episode_steps(self, periods: int, dt: float) -> int:
        """episode_duration(periods) in steps of dt, to the nearest whole step."""
        check_range("dt", dt, low=0.0, low_open=True)
        return int(round(self.episode_duration(periods) / dt))

    def sample(self, t) -> TrajectorySample:
        """The transition, then the periodic motion, at times t (from rest at t = 0)."""
        t = as_times(t)
        traj = self.trajectory
        p, v, a = traj._position(t)
        angles, rates, accels = traj._angles(t)
        T = self.duration
        if T == 0:
            return assemble(t, p, v, a, angles, rates, accels)
        b, db, ddb = _smoothstep7(t / T)
        b, db, ddb = b[:, None], db[:, None] / T, ddb[:, None] / T**2
        dp = p - traj.center
        p_out = traj.center + b * dp
        v_out = db * dp + b * v
        a_out = ddb * dp + 2 * db * v + b * a
        angles_out, rates_out, accels_out = angles.copy(), rates.copy(), accels.copy()
        for i in (1, 2):  # tilt and torsion are blended; the azimuth is not
            x, dx, ddx = angles[:, i : i + 1], rates[:, i : i + 1], accels[:, i : i + 1]
            angles_out[:, i : i + 1] = b * x
            rates_out[:, i : i + 1] = db * x + b * dx
            accels_out[:, i : i + 1] = ddb * x + 2 * db * dx + b * ddx
        return assemble(t, p_out, v_out, a_out, angles_out, rates_out, accels_out)
