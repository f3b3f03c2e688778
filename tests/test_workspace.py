"""Static workspace against hand geometry.

With d = 0 and Q = 1 the six cables meet the platform in three points, and the platform can
rest exactly where its centre lies inside the hexagon cut out by the lines B_j B_{j+2} (a
cable goes slack as the centre crosses the line through the exits of the two cables beside
it): inradius R/2, circumradius R/sqrt(3), at any height.
"""

import math

import numpy as np

from cspr_gym.core.robot import Robot
from cspr_gym.core.trajectories import Ellipse, NaturalTranslation
from cspr_gym.core.workspace import (
    distance_to_static_workspace,
    in_static_workspace,
    static_workspace_report,
)

R = 0.68
NORMALS = np.array([[math.cos(math.pi / 2 + k * math.pi / 3), math.sin(math.pi / 2 + k * math.pi / 3)]
                    for k in range(6)])


def hexagon_distance(xy):
    """Distance from 2-D points to the hexagon (vertices at R/sqrt(3), angles k 60 deg)."""
    ang = np.arange(7) * math.pi / 3
    V = R / math.sqrt(3) * np.stack([np.cos(ang), np.sin(ang)], 1)
    best = np.full(len(xy), np.inf)
    for a, b in zip(V[:-1], V[1:]):
        u = np.clip(((xy - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
        best = np.minimum(best, np.linalg.norm(xy - (a + u[:, None] * (b - a)), axis=1))
    inside = np.all(xy @ NORMALS.T < R / 2, axis=1)
    return np.where(inside, 0.0, best)


def test_inside_and_outside_points():
    rob = Robot.prototype(d=0.0)
    I = np.eye(3)[None]
    assert in_static_workspace(rob, [[0.0, 0.0, -1.5]], I)[0]
    assert in_static_workspace(rob, [[0.0, 0.33, -1.5]], I)[0]
    assert not in_static_workspace(rob, [[0.0, 0.35, -1.5]], I)[0]
    assert not in_static_workspace(rob, [[0.5, 0.0, -1.5]], I)[0]


def test_membership_matches_the_hexagon():
    rob = Robot.prototype(d=0.0)
    rng = np.random.default_rng(1)
    P = np.c_[rng.uniform(-0.6, 0.6, (5000, 2)), rng.uniform(-2.5, -0.2, 5000)]
    hand = np.all(P[:, :2] @ NORMALS.T < R / 2, axis=1)
    num = in_static_workspace(rob, P, np.broadcast_to(np.eye(3), (len(P), 3, 3)))
    assert 0.1 < hand.mean() < 0.9
    np.testing.assert_array_equal(hand, num)


def test_distance_beyond_the_boundary():
    rob = Robot.prototype(d=0.0)
    I = np.eye(3)
    assert distance_to_static_workspace(rob, [0.0, 0.0, -1.5], I) == 0.0
    # beyond an edge midpoint: straight to the edge; beyond a vertex: to the vertex
    assert abs(distance_to_static_workspace(rob, [0.0, 0.5, -1.5], I) - (0.5 - R / 2)) < 1e-4
    assert abs(distance_to_static_workspace(rob, [0.5, 0.0, -1.0], I) - (0.5 - R / math.sqrt(3))) < 1e-4
    vertex = R / math.sqrt(3) * np.array([math.cos(math.pi / 3), math.sin(math.pi / 3)])
    p = np.array([0.3, 0.45])
    assert abs(distance_to_static_workspace(rob, [*p, -1.0], I) - np.linalg.norm(p - vertex)) < 1e-4


def test_report_fraction_against_hexagon():
    tr = NaturalTranslation()  # ellipse of semi-axes 0.5 (x) and 0.25 (y): partly inside
    rep = static_workspace_report(tr, n=720, n_distance=24)
    s = tr.sample(np.linspace(0, tr.period, 720, endpoint=False))
    hand = ~np.all(s.p[:, :2] @ NORMALS.T < R / 2, axis=1)
    assert rep.outside_fraction == hand.mean()
    assert 0 < rep.outside_fraction < 1
    assert abs(rep.max_distance_m - hexagon_distance(s.p[:, :2]).max()) < 2e-4


def test_paper_ellipse_never_enters_the_static_workspace():
    rep = static_workspace_report(Ellipse(), n=360, n_distance=12)
    assert rep.outside_fraction == 1.0 and rep.max_distance_m > 0.5
