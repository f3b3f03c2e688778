"""The static workspace, and how far a periodic trajectory goes beyond it (Section V's claim).

At a given orientation Q the static workspace is the set of positions p (below the cable
exits) where gravity alone is held with every k_j > 0, i.e. M(p, Q) k = [m g; 0] has a
positive solution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cspr_gym.core.feedforward import static_stiffness
from cspr_gym.core.robot import Robot
from cspr_gym.core.trajectories import Trajectory


def in_static_workspace(robot: Robot, p, Q) -> np.ndarray:
    """True where the platform can rest at (p, Q) with all tensions positive; shape (N,)."""
    p = np.asarray(p, float).reshape(-1, 3)
    Q = np.broadcast_to(np.asarray(Q, float), (len(p), 3, 3))
    k = static_stiffness(robot, p, Q)
    return np.all(k > 0, axis=1) & (p[:, 2] < 0)


def _sphere_directions(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    polar = np.arccos(1 - 2 * i / n)
    azim = math.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(azim) * np.sin(polar), np.sin(azim) * np.sin(polar), np.cos(polar)], 1)


def _cone_directions(axis: np.ndarray, half_angle: float, n: int) -> np.ndarray:
    """n directions spread evenly over the spherical cap of half_angle around axis."""
    i = np.arange(n) + 0.5
    polar = np.arccos(1 - (1 - math.cos(half_angle)) * i / n)
    azim = math.pi * (1 + 5**0.5) * i
    a = axis / np.linalg.norm(axis)
    ref = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(a, ref)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    sp = np.sin(polar)[:, None]
    return sp * np.cos(azim)[:, None] * e1 + sp * np.sin(azim)[:, None] * e2 + np.cos(polar)[:, None] * a


def _first_entry(robot, p, Q, dirs, r_max, step, iters=30):
    """Smallest r along each direction where p + r u enters the static workspace (inf if none)."""
    radii = np.arange(step, r_max + step, step)
    pts = p + dirs[:, None, :] * radii[None, :, None]
    inside = in_static_workspace(robot, pts.reshape(-1, 3), Q).reshape(len(dirs), len(radii))
    hit = inside.any(axis=1)
    first = np.where(hit, inside.argmax(axis=1), 0)
    lo = np.where(first > 0, radii[first - 1], 0.0)
    hi = radii[first]
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        ok = in_static_workspace(robot, p + dirs * mid[:, None], Q)
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
    return np.where(hit, hi, np.inf)


def distance_to_static_workspace(robot: Robot, p, Q, r_max: float = 3.0, step: float = 0.02,
                                 n_dirs: int = 400) -> float:
    """Distance [m] from p to the static workspace at orientation Q (0 inside).

    Rays in n_dirs directions, first entry by bisection, then the best direction refined in
    12- and 2-degree cones (tests/test_workspace.py: within 0.1 mm of hand geometry).
    """
    p = np.asarray(p, float)
    Q = np.asarray(Q, float)
    if in_static_workspace(robot, p[None], Q[None])[0]:
        return 0.0
    dirs = _sphere_directions(n_dirs)
    dist = _first_entry(robot, p, Q, dirs, r_max, step)
    best = int(np.argmin(dist))
    if not np.isfinite(dist[best]):
        return math.inf
    axis, d_best = dirs[best], float(dist[best])
    for half_angle in (math.radians(12), math.radians(2)):
        cone = _cone_directions(axis, half_angle, 200)
        dist = _first_entry(robot, p, Q, cone, d_best + step, step / 4)
        i = int(np.argmin(dist))
        if dist[i] < d_best:
            axis, d_best = cone[i], float(dist[i])
    return d_best


@dataclass(frozen=True)
class StaticWorkspaceReport:
    """How far and how long a trajectory leaves the static workspace."""
    outside_fraction: float  # of the period spent outside the static workspace
    max_distance_m: float  # largest distance beyond its boundary
    t_max_distance_s: float

    def as_dict(self) -> dict:
        """The report as plain values (JSON)."""
        return {"outside_fraction": self.outside_fraction, "max_distance_m": self.max_distance_m,
                "t_max_distance_s": self.t_max_distance_s}


def static_workspace_report(traj: Trajectory, n: int = 2000, n_distance: int = 120) -> StaticWorkspaceReport:
    """Fraction of one period outside the static workspace (at the trajectory's own orientation)
    and the largest distance beyond it (on n_distance times, refined around the worst)."""
    t = np.linspace(0, traj.period, n, endpoint=False)
    s = traj.sample(t)
    outside = ~in_static_workspace(traj.robot, s.p, s.Q)
    frac = float(outside.mean())
    if not outside.any():
        return StaticWorkspaceReport(frac, 0.0, float("nan"))
    idx = np.flatnonzero(outside)
    coarse = idx[np.linspace(0, len(idx) - 1, min(n_distance, len(idx))).astype(int)]
    dists = np.array([distance_to_static_workspace(traj.robot, s.p[i], s.Q[i]) for i in coarse])
    i_best = int(coarse[np.argmax(dists)])
    window = idx[np.abs(idx - i_best) <= max(2, n // n_distance)]
    fine = np.array([distance_to_static_workspace(traj.robot, s.p[i], s.Q[i]) for i in window])
    j = int(window[np.argmax(fine)])
    return StaticWorkspaceReport(frac, float(max(fine.max(), dists.max())), float(t[j]))
