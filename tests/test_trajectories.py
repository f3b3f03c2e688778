"""Trajectory families: kinematics, the transition from rest, bad parameters."""

import math

import numpy as np
import pytest

from cspr_gym.core.trajectories import (
    FAMILIES,
    Combined,
    Ellipse,
    NaturalCombined,
    TransitionFromRest,
    make_trajectory,
)

ALL = [cls() for cls in FAMILIES.values()]


@pytest.mark.parametrize("traj", ALL, ids=lambda t: t.name)
def test_derivatives_are_consistent(traj):
    t = np.linspace(0, traj.period, 400)
    h = 1e-6
    s, sp, sm = traj.sample(t), traj.sample(t + h), traj.sample(t - h)
    np.testing.assert_allclose((sp.p - sm.p) / (2 * h), s.p_dot, atol=1e-7)
    np.testing.assert_allclose((sp.p_dot - sm.p_dot) / (2 * h), s.p_ddot, atol=1e-6)
    np.testing.assert_allclose((sp.omega - sm.omega) / (2 * h), s.omega_dot, atol=1e-6)


@pytest.mark.parametrize("traj", ALL, ids=lambda t: t.name)
def test_periodic(traj):
    s0, s1 = traj.sample([0.3]), traj.sample([0.3 + traj.period])
    np.testing.assert_allclose(s0.p, s1.p, atol=1e-12)
    np.testing.assert_allclose(s0.Q, s1.Q, atol=1e-12)


def test_paper_examples_are_the_defaults():
    e, c = Ellipse(), Combined()
    assert (e.alpha, e.z_s, e.mu1, e.mu2, e.mu_zc) == (math.pi / 4, -1.5, 1.0, 0.6, 0.4)
    assert (c.z_s, c.mu, c.theta0, c.mu_zs) == (-1.5, 1.2, math.pi / 4, 0.72)
    assert round(e.omega, 4) == 2.5573 and round(c.omega, 4) == 2.5573


def test_ellipse_is_eq67():
    e = Ellipse()
    t = np.linspace(0, 3, 11)
    w = math.sqrt(9.81 / 1.5)
    x = 1.0 * math.cos(e.alpha) * np.cos(w * t) - 0.6 * math.sin(e.alpha) * np.sin(w * t)
    y = 1.0 * math.sin(e.alpha) * np.cos(w * t) + 0.6 * math.cos(e.alpha) * np.sin(w * t)
    z = -1.5 + 0.4 * np.cos(w * t)
    np.testing.assert_allclose(e.sample(t).p, np.stack([x, y, z], 1), atol=1e-14)
    np.testing.assert_allclose(e.sample(t).Q, np.broadcast_to(np.eye(3), (11, 3, 3)))


@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_natural_combined_satisfies_eq52_and_eq58(direction):
    tr = NaturalCombined(direction=direction)
    s = tr.sample(np.linspace(0, tr.period, 100))
    phi = np.arctan2(-s.Q[:, 0, 2], s.Q[:, 1, 2])  # axis s = (cos phi, sin phi, 0) from Q[:, 2]
    np.testing.assert_allclose(s.p[:, 0] * np.cos(phi) + s.p[:, 1] * np.sin(phi), 0, atol=1e-12)
    rob = tr.robot
    cI, K, d = rob.inertia_coefficient(tr.theta0), tr.K_s, rob.d
    Kn = K * (1 + d**2 * K * math.cos(tr.theta0) / (d * tr.z_s * K - cI * tr.omega**2))
    assert tr.omega == pytest.approx(math.sqrt(Kn / rob.mass), rel=1e-12)
    ang = np.unwrap(np.arctan2(s.p[:, 1], s.p[:, 0]))
    assert np.sign(ang[-1] - ang[0]) == (1 if direction == "ccw" else -1)


@pytest.mark.parametrize("traj", ALL, ids=lambda t: t.name)
def test_transition_starts_at_rest_and_joins_exactly(traj):
    ref = TransitionFromRest(traj, n_periods=4)
    s0 = ref.sample([0.0])
    np.testing.assert_allclose(s0.p[0], traj.center, atol=1e-15)
    for v in (s0.p_dot, s0.p_ddot, s0.omega, s0.omega_dot):
        np.testing.assert_allclose(v, 0, atol=1e-15)
    np.testing.assert_allclose(s0.Q[0], np.eye(3), atol=1e-15)
    T = ref.duration
    for tt in (T, T + 0.37, T + 3 * traj.period):
        a, b = ref.sample([tt]), traj.sample([tt])
        for f in ("p", "p_dot", "p_ddot", "Q", "omega", "omega_dot"):
            np.testing.assert_allclose(getattr(a, f), getattr(b, f), atol=1e-12)
    # C2 across the join: left and right limits agree
    h = 1e-7
    a, b = ref.sample([T - h]), ref.sample([T + h])
    np.testing.assert_allclose(a.p_ddot, b.p_ddot, atol=1e-5)
    np.testing.assert_allclose(a.omega_dot, b.omega_dot, atol=1e-5)


@pytest.mark.parametrize("name, kw, msg", [
    ("ellipse", dict(z_s=0.0), r"z_s must be in \(-inf, 0\); got 0"),
    ("ellipse", dict(z_s=0.5), r"z_s must be in \(-inf, 0\); got 0.5"),
    ("ellipse", dict(mu1=float("nan")), "mu1 must be finite; got nan"),
    ("combined", dict(theta0=math.pi / 2), r"theta0 must be in \(-1.5708, 1.5708\); got 1.5708"),
    ("combined", dict(theta0=-2.0), r"theta0 must be in \(-1.5708, 1.5708\); got -2"),
    ("natural-combined", dict(direction="up"), "direction must be 'ccw' or 'cw'; got 'up'"),
    ("combined", dict(omega_rad_s=-1.0), r"omega_rad_s must be in \[0.001, 1000\]; got -1"),
    ("figure-eight", dict(omega_rad_s=1e-7), r"omega_rad_s must be in \[0.001, 1000\]; got 1e-07"),
    ("figure-eight", dict(omega_rad_s=1e-300), r"omega_rad_s must be in \[0.001, 1000\]; got 1e-300"),
])
def test_bad_parameters(name, kw, msg):
    with pytest.raises(ValueError, match=msg):
        make_trajectory(name, **kw)


def test_unknown_family_and_key():
    with pytest.raises(ValueError, match=r"unknown trajectory 'circle'; choose one of"):
        make_trajectory("circle")
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['radius'\] for trajectory 'ellipse'"):
        make_trajectory("ellipse", radius=1.0)


def test_robot_parameters_through_make_trajectory():
    tr = make_trajectory("ellipse", d=0.0, mass=0.5)
    assert tr.robot.d == 0.0 and tr.robot.mass == 0.5


def test_bad_transition_and_time():
    with pytest.raises(ValueError, match=r"transition periods must be a whole number in \[0, 1000\]; got 1.5"):
        TransitionFromRest(Ellipse(), n_periods=1.5)
    with pytest.raises(ValueError, match="t must be finite"):
        Ellipse().sample([0.0, float("nan")])
