"""The paper's periodic trajectory families as value objects, sampled over arrays of t.

Every family is a frozen dataclass whose fields are its design parameters (defaults: the
paper's examples) plus the robot it is planned for. `sample(t)` returns a TrajectorySample
with position, velocity, acceleration, orientation (matrix and quaternion) and body-frame
angular velocity and acceleration at every t.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from cspr_gym.core.errors import check_finite, check_int, check_range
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


def _as_times(t) -> np.ndarray:
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.ndim != 1:
        raise ValueError(f"t must be a scalar or 1-D array; got shape {t.shape}")
    check_finite("t", t)
    return t


def _z_s(z_s: float) -> float:
    z = check_range("z_s", z_s, high=0.0, high_open=True)
    return z


def _theta0(theta0: float) -> float:
    return check_range("theta0", theta0, low=-math.pi / 2, high=math.pi / 2,
                       low_open=True, high_open=True)


class Trajectory:
    """Base of the periodic families: position from `_position`, angles from `_angles`."""

    name: ClassVar[str]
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
        """Central static equilibrium p_s, where a transition from rest starts."""
        raise NotImplementedError

    def _position(self, t):
        raise NotImplementedError

    def _angles(self, t):
        """(phi, theta, sigma), their rates and accelerations, each (N, 3)."""
        z = np.zeros((len(t), 3))
        return z, z, z

    def sample(self, t) -> TrajectorySample:
        """Position, orientation and their derivatives at times t."""
        t = _as_times(t)
        p, v, a = self._position(t)
        return _assemble(t, p, v, a, *self._angles(t))

    def parameters(self) -> dict:
        """The design parameters, as plain values (JSON)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "robot"}


def _assemble(t, p, v, a, angles, rates, accels) -> TrajectorySample:
    Q, omega, omega_dot = tilt_torsion_rates(angles, rates, accels)
    quat = tilt_torsion_quaternion(angles[:, 0], angles[:, 1], angles[:, 2])
    return TrajectorySample(t=t, p=p, p_dot=v, p_ddot=a, Q=Q, quat=quat, omega=omega,
                            omega_dot=omega_dot)


def _harmonic(t, omega, center, c, s):
    """p = center + c cos(wt) + s sin(wt) and its derivatives (eqs. 25-27)."""
    cw, sw = np.cos(omega * t)[:, None], np.sin(omega * t)[:, None]
    c, s = np.asarray(c, float), np.asarray(s, float)
    p = center + c * cw + s * sw
    v = omega * (-c * sw + s * cw)
    a = -omega**2 * (c * cw + s * sw)
    return p, v, a


def _spin_angles(t, omega, phase, theta0):
    """phi = omega t + phase, theta = theta0, sigma = 0 (eqs. 40, 55, 87)."""
    n = len(t)
    angles = np.zeros((n, 3))
    rates = np.zeros((n, 3))
    angles[:, 0] = omega * t + phase
    angles[:, 1] = theta0
    rates[:, 0] = omega
    return angles, rates, np.zeros((n, 3))


@dataclass(frozen=True)
class NaturalTranslation(Trajectory):
    """Natural pure translation (eqs. 25-27): p = p_s + c cos(w_n t) + s sin(w_n t), Q = 1.

    Constant stiffnesses k_sj = -m g / (6 z_s) need d = 0 (Section IV-B-1), so the default
    robot is the prototype with its attachment points moved to the centre of mass.
    """

    name: ClassVar[str] = "natural-translation"
    z_s: float = -1.5
    mu_xc: float = 0.5
    mu_yc: float = 0.0
    mu_zc: float = 0.2
    mu_xs: float = 0.0
    mu_ys: float = 0.25
    mu_zs: float = 0.0
    robot: Robot = field(default_factory=lambda: Robot.prototype(d=0.0))

    def __post_init__(self):
        _z_s(self.z_s)
        for k in ("mu_xc", "mu_yc", "mu_zc", "mu_xs", "mu_ys", "mu_zs"):
            check_range(k, getattr(self, k))

    @property
    def omega(self) -> float:
        """Natural frequency sqrt(-g / z_s), eq. (20) [rad/s]."""
        return math.sqrt(-self.robot.g / self.z_s)  # eq. (20)

    @property
    def center(self):
        """Centre of the motion [m]."""
        return np.array([0.0, 0.0, self.z_s])

    @property
    def c(self):
        """Amplitudes mu_c of the cosine terms (x, y, z)."""
        return np.array([self.mu_xc, self.mu_yc, self.mu_zc])

    @property
    def s(self):
        """Amplitudes mu_s of the sine terms (x, y, z)."""
        return np.array([self.mu_xs, self.mu_ys, self.mu_zs])

    def _position(self, t):
        return _harmonic(t, self.omega, self.center, self.c, self.s)


@dataclass(frozen=True)
class NaturalCombined(Trajectory):
    """Natural combined motion (eqs. 53-61, 65): a horizontal circle at z_s with constant tilt.

    The radius mu (eq. 54) and frequency omega (eqs. 58, 81: omega^2 = K_n / m, with K_n
    depending on omega) follow from z_s, theta0 and the robot; omega is the root of that
    fixed point nearest omega_n = sqrt(K_s / m).
    direction: "ccw" (eq. 55) or "cw" (eq. 56).
    """

    name: ClassVar[str] = "natural-combined"
    z_s: float = -1.5
    theta0: float = math.pi / 6
    direction: str = "ccw"
    robot: Robot = field(default_factory=Robot.prototype)

    def __post_init__(self):
        _z_s(self.z_s)
        _theta0(self.theta0)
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

    @property
    def center(self):
        """Centre of the motion [m]."""
        return np.array([0.0, 0.0, self.z_s])

    def _position(self, t):
        sign = 1.0 if self.direction == "ccw" else -1.0
        return _harmonic(t, self.omega, self.center, [self.mu, 0, 0], [0, sign * self.mu, 0])

    def _angles(self, t):
        # ccw: phi = wt - pi/2 (eq. 55). cw: phi = -wt - pi/2; the printed (56), phi = wt + pi/2,
        # violates x cos(phi) + y sin(phi) = 0 (eq. 52), see docs/errata.md.
        sign = 1.0 if self.direction == "ccw" else -1.0
        return _spin_angles(t, sign * self.omega, -math.pi / 2, self.theta0)


@dataclass(frozen=True)
class Ellipse(Trajectory):
    """Extended elliptical translation (eq. 67), constant orientation, omega_n = sqrt(-g/z_s).

    alpha: angle of the major axis from x; mu1, mu2: semi-axes; mu_zc: z amplitude.
    """

    name: ClassVar[str] = "ellipse"
    alpha: float = math.pi / 4
    z_s: float = -1.5
    mu1: float = 1.0
    mu2: float = 0.6
    mu_zc: float = 0.4
    robot: Robot = field(default_factory=Robot.prototype)

    def __post_init__(self):
        _z_s(self.z_s)
        for k in ("alpha", "mu1", "mu2", "mu_zc"):
            check_range(k, getattr(self, k))

    @property
    def omega(self) -> float:
        """Angular frequency of the motion [rad/s]."""
        return math.sqrt(-self.robot.g / self.z_s)

    @property
    def center(self):
        """Centre of the ellipse [m]."""
        return np.array([0.0, 0.0, self.z_s])

    def _position(self, t):
        ca, sa = math.cos(self.alpha), math.sin(self.alpha)
        c = [self.mu1 * ca, self.mu1 * sa, self.mu_zc]
        s = [-self.mu2 * sa, self.mu2 * ca, 0.0]
        return _harmonic(t, self.omega, self.center, c, s)


@dataclass(frozen=True)
class Combined(Trajectory):
    """Extended combined motion (eqs. 86-87): circle of radius mu, z oscillation mu_zs, tilt theta0.

    omega: None means the paper's choice sqrt(-g / z_s).
    """

    name: ClassVar[str] = "combined"
    z_s: float = -1.5
    mu: float = 1.2
    theta0: float = math.pi / 4
    mu_zs: float = 0.72
    omega_rad_s: float | None = None
    robot: Robot = field(default_factory=Robot.prototype)

    def __post_init__(self):
        _z_s(self.z_s)
        _theta0(self.theta0)
        check_range("mu", self.mu)
        check_range("mu_zs", self.mu_zs)
        if self.omega_rad_s is not None:
            check_range("omega_rad_s", self.omega_rad_s, low=0.0, low_open=True)

    @property
    def omega(self) -> float:
        """Angular frequency of the motion [rad/s]."""
        if self.omega_rad_s is None:
            return math.sqrt(-self.robot.g / self.z_s)
        return float(self.omega_rad_s)

    @property
    def center(self):
        """Centre of the motion [m]."""
        return np.array([0.0, 0.0, self.z_s])

    def _position(self, t):
        return _harmonic(t, self.omega, self.center, [self.mu, 0, 0], [0, self.mu, self.mu_zs])

    def _angles(self, t):
        return _spin_angles(t, self.omega, -math.pi / 2, self.theta0)


FAMILIES: dict[str, type[Trajectory]] = {
    cls.name: cls for cls in (NaturalTranslation, NaturalCombined, Ellipse, Combined)
}
ROBOT_KEYS = ("R", "r", "d", "mass", "Ixx", "Izz")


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
    for key, value in params.items():
        if key not in text_fields:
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
        t = _as_times(t)
        traj = self.trajectory
        p, v, a = traj._position(t)
        angles, rates, accels = traj._angles(t)
        T = self.duration
        if T == 0:
            return _assemble(t, p, v, a, angles, rates, accels)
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
        return _assemble(t, p_out, v_out, a_out, angles_out, rates_out, accels_out)
