"""Exact inverse dynamics against Newton-Euler (eqs. 2-3) directly, and each closed form against it."""

import numpy as np
import pytest

from cspr_gym.core.families.ellipse import ellipse_stiffness_68
from cspr_gym.core.feedforward import closed_form_stiffness, inverse_dynamics, inverse_dynamics_arrays
from cspr_gym.core.orientation import tilt_torsion_matrix
from cspr_gym.core.robot import Robot
from cspr_gym.core.trajectories import (
    FAMILIES,
    Combined,
    Ellipse,
    NaturalCombined,
    NaturalTranslation,
    TransitionFromRest,
)

ALL = [cls() for cls in FAMILIES.values()]


def newton_euler_residual(robot, s, tension):
    """Net cable force/moment from the tensions (eqs. 2-3), minus what the motion requires."""
    rho = robot.cable_vectors(s.p, s.Q)
    e = rho / np.linalg.norm(rho, axis=-1, keepdims=True)
    f = -tension[..., None] * e  # each cable pulls A_j towards B_j
    Qa = np.einsum("nik,jk->nji", s.Q, robot.a)
    force = f.sum(1) + robot.mass * np.array([0, 0, -robot.g]) - robot.mass * s.p_ddot
    I = robot.inertia
    moment = np.cross(Qa, f).sum(1) - np.einsum(
        "nij,nj->ni", s.Q, I * s.omega_dot + np.cross(s.omega, I * s.omega))
    return force, moment


@pytest.mark.parametrize("traj", ALL, ids=lambda t: t.name)
def test_exact_solve_satisfies_newton_euler(traj):
    ref = TransitionFromRest(traj)
    s = ref.sample(np.linspace(0, ref.duration + traj.period, 3000))
    ff = inverse_dynamics(traj.robot, s)
    force, moment = newton_euler_residual(traj.robot, s, ff.tension)
    assert np.abs(force).max() < 1e-12
    assert np.abs(moment).max() < 1e-13


@pytest.mark.parametrize("traj", ALL, ids=lambda t: t.name)
def test_tensions_positive_over_transition_and_period(traj):
    ref = TransitionFromRest(traj)
    s = ref.sample(np.linspace(0, ref.duration + traj.period, 8000))
    assert inverse_dynamics(traj.robot, s).tension.min() > 0.05


def test_batched_equals_single_sample():
    traj = Combined()
    s = traj.sample(np.linspace(0, 2, 64))
    batch = inverse_dynamics(traj.robot, s).k
    for i in range(0, 64, 7):
        one = inverse_dynamics_arrays(traj.robot, s.p[i], s.Q[i], s.p_ddot[i], s.omega[i], s.omega_dot[i]).k
        np.testing.assert_array_equal(one[0], batch[i])


def test_singular_wrench_matrix_gives_nan():
    """Every cable in the exit plane: M has rank < 6, and so it has 1e-14 m off that plane (a
    condition number past 1e15); both give NaN, never a huge finite k. A centimetre off, the
    solve is finite and agrees with numpy's."""
    rob = Robot.prototype()
    zeros = (np.zeros((1, 3)),) * 3
    for dz in (0.0, 1e-14):
        p = np.array([[0.0, 0.0, -rob.d - dz]])
        assert np.isnan(inverse_dynamics_arrays(rob, p, np.eye(3)[None], *zeros).k).all(), dz
    p = np.array([[0.0, 0.0, -rob.d - 0.01]])
    k = inverse_dynamics_arrays(rob, p, np.eye(3)[None], *zeros).k
    gamma = np.array([0.0, 0.0, -rob.mass * rob.g, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(k[0], np.linalg.solve(rob.wrench_matrix(p, np.eye(3)[None])[0], gamma), rtol=1e-9)


def test_random_poses_against_numpy_solve():
    rob = Robot.prototype()
    rng = np.random.default_rng(3)
    n = 500
    p = np.c_[rng.uniform(-1, 1, (n, 2)), rng.uniform(-2.5, -0.5, n)]
    Q = tilt_torsion_matrix(rng.uniform(-3, 3, n), rng.uniform(-1, 1, n), rng.uniform(-0.5, 0.5, n))
    acc, om, omd = (rng.normal(size=(n, 3)) for _ in range(3))
    k = inverse_dynamics_arrays(rob, p, Q, acc, om, omd).k
    M = rob.wrench_matrix(p, Q)
    I = rob.inertia
    gamma = np.concatenate([rob.mass * ([0, 0, -rob.g] - acc),
                            np.einsum("nij,nj->ni", Q, I * omd + np.cross(om, I * om))], 1)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", M, k), gamma, atol=1e-10)


@pytest.mark.parametrize("traj, tol", [
    (NaturalTranslation(), 1e-12),
    (NaturalCombined(), 1e-12),
    (NaturalCombined(direction="cw"), 1e-12),
    (NaturalCombined(theta0=np.radians(7.5)), 1e-12),
    (NaturalCombined(theta0=np.radians(15)), 1e-12),
    (Ellipse(), 1e-12),
    (Ellipse(alpha=0.3, mu1=0.7, mu2=0.5, mu_zc=0.2, z_s=-1.2), 1e-12),
], ids=lambda x: getattr(x, "name", str(x)))
def test_exact_closed_forms(traj, tol):
    """Eq. (65), k_s = -mg/(6 z_s) and eq. (66) are exact solutions: relative error ~1e-15."""
    t = np.linspace(0, traj.period, 3001)
    k = inverse_dynamics(traj.robot, traj.sample(t)).k
    assert np.max(np.abs(closed_form_stiffness(traj, t) / k - 1)) < tol


def test_eq68_is_eq66_on_the_ellipse():
    traj = Ellipse(alpha=1.1)
    t = np.linspace(0, traj.period, 500)
    np.testing.assert_allclose(ellipse_stiffness_68(traj, t), closed_form_stiffness(traj, t), rtol=1e-12)


def test_combined_closed_form_is_an_approximation_within_2_percent():
    """Eq. (76) with the corrected h_1 is within 1.5% of the exact solve (measured 1.49%); the
    symmetric stiffness assumption k_j = k_{j+3} is off by up to 2.2% (k_1 vs k_4)."""
    traj = Combined()
    t = np.linspace(0, traj.period, 3001)
    k = inverse_dynamics(traj.robot, traj.sample(t)).k
    err = np.max(np.abs(closed_form_stiffness(traj, t) / k - 1))
    assert 0.005 < err < 0.02
    printed = np.max(np.abs(closed_form_stiffness(traj, t, printed=True) / k - 1))
    assert printed > 0.5
