"""Geometry against the paper's tables and against hand computation."""

import ast
import math
import pathlib

import numpy as np
import pytest

from cspr_gym.core.orientation import (
    quaternion_to_matrix,
    tilt_torsion_matrix,
    tilt_torsion_quaternion,
    tilt_torsion_rates,
)
from cspr_gym.core.robot import Robot

TABLE_I = [[0.589, 0.34, 0], [0.000, 0.68, 0], [-0.589, 0.34, 0], [-0.589, -0.34, 0],
           [0.000, -0.68, 0], [0.589, -0.34, 0]]
TABLE_II = [[0.000, 0.10, 0.035], [0.087, -0.05, 0.035], [-0.087, -0.05, 0.035]] * 2


def test_prototype_matches_tables_i_and_ii():
    rob = Robot.prototype()
    np.testing.assert_allclose(rob.b, TABLE_I, atol=5e-4)  # printed to 3 decimals
    np.testing.assert_allclose(rob.a, TABLE_II, atol=5e-4)
    assert rob.mass == 0.316 and rob.d == 0.035
    np.testing.assert_allclose(np.linalg.norm(rob.b, axis=1), 0.68)
    np.testing.assert_allclose(np.linalg.norm(rob.a_prime, axis=1), 0.1)


def test_eq1_against_hand_computation():
    rob = Robot.prototype()
    p = np.array([0.1, -0.2, -1.2])
    Q = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # 90 degrees about z
    # cable 1: b1 = R(cos 30, sin 30, 0); a1 = (0, r, d) -> Q a1 = (-r, 0, d)
    R, r, d = 0.68, 0.1, 0.035
    rho1 = np.array([0.1 - r - R * math.sqrt(3) / 2, -0.2 - R / 2, -1.2 + d])
    # cable 5: b5 = (0, -R, 0); a5 = (r cos(-30), r sin(-30), d) -> Q a5 = (r/2, r cos 30, d)
    rho5 = np.array([0.1 + r / 2, -0.2 + r * math.sqrt(3) / 2 + R, -1.2 + d])
    rho = rob.cable_vectors(p, Q)
    np.testing.assert_allclose(rho[0], rho1, atol=1e-15)
    np.testing.assert_allclose(rho[4], rho5, atol=1e-15)
    np.testing.assert_allclose(rob.cable_lengths(p, Q)[[0, 4]], [np.linalg.norm(rho1), np.linalg.norm(rho5)])
    np.testing.assert_allclose(np.linalg.norm(rob.cable_directions(p, Q), axis=-1), 1.0)


def test_wrench_matrix_columns_are_force_and_moment_of_unit_k():
    rob = Robot.prototype()
    p, Q = np.array([0.2, 0.1, -1.3]), tilt_torsion_matrix(0.3, 0.4)
    M = rob.wrench_matrix(p, Q)
    for j in range(6):
        rho = p + Q @ rob.a[j] - rob.b[j]
        np.testing.assert_allclose(M[:3, j], rho)
        np.testing.assert_allclose(M[3:, j], np.cross(rho, Q @ rob.a[j]))


def test_eq42_expanded_matrix():
    phi, th = 0.7, 0.4
    c0, s0, cp, sp = math.cos(th), math.sin(th), math.cos(phi), math.sin(phi)
    printed = np.array([[cp**2 + c0 * sp**2, cp * sp * (1 - c0), s0 * sp],
                        [cp * sp * (1 - c0), sp**2 + c0 * cp**2, -s0 * cp],
                        [-s0 * sp, s0 * cp, c0]])
    np.testing.assert_allclose(tilt_torsion_matrix(phi, th), printed, atol=1e-15)
    np.testing.assert_allclose(quaternion_to_matrix(tilt_torsion_quaternion(phi, th, 0.2)),
                               tilt_torsion_matrix(phi, th, 0.2), atol=1e-14)


def test_eq44_eq45_angular_velocity_and_acceleration():
    w, th = 2.5, 0.6
    t = np.linspace(0, 3, 50)
    phi = w * t - 1.0
    n = len(t)
    angles = np.stack([phi, np.full(n, th), np.zeros(n)], 1)
    rates = np.stack([np.full(n, w), np.zeros(n), np.zeros(n)], 1)
    _, om, omd = tilt_torsion_rates(angles, rates, np.zeros((n, 3)))
    eq44 = w * np.stack([-math.sin(th) * np.sin(phi), math.sin(th) * np.cos(phi),
                         np.full(n, -1 + math.cos(th))], 1)
    eq45 = -w**2 * math.sin(th) * np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], 1)
    np.testing.assert_allclose(om, eq44, atol=1e-13)
    np.testing.assert_allclose(omd, eq45, atol=1e-13)


def test_general_rates_match_finite_differences():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(3, 3))

    def ang(t):
        return np.stack([c[i, 0] * np.sin(c[i, 1] * t + c[i, 2]) for i in range(3)], -1)

    t = np.linspace(0, 2, 7)
    h = 1e-5
    a0, ap, am = ang(t), ang(t + h), ang(t - h)
    app, amm = ang(t + 2 * h), ang(t - 2 * h)
    rates, accels = (ap - am) / (2 * h), (ap - 2 * a0 + am) / h**2
    Q, om, omd = tilt_torsion_rates(a0, rates, accels)
    Qp = tilt_torsion_matrix(*ap.T)
    Qm = tilt_torsion_matrix(*am.T)
    W = np.einsum("nji,njk->nik", Q, (Qp - Qm) / (2 * h))  # Q^T Q_dot = [omega]x in the body
    np.testing.assert_allclose(np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], 1), om, atol=1e-7)
    _, omp, _ = tilt_torsion_rates(ap, (app - a0) / (2 * h), accels)
    _, omm, _ = tilt_torsion_rates(am, (a0 - amm) / (2 * h), accels)
    np.testing.assert_allclose((omp - omm) / (2 * h), omd, atol=1e-4)


@pytest.mark.parametrize("kw, msg", [
    (dict(mass=-1.0), "mass must be in"),
    (dict(R=float("nan")), "R must be finite"),
    (dict(Ixx=0.0), "Ixx must be in"),
    (dict(r=0.0), "r must be in"),
])
def test_bad_robot_parameters(kw, msg):
    with pytest.raises(ValueError, match=msg):
        Robot.prototype(**kw)


def test_unknown_robot_change():
    with pytest.raises(ValueError, match=r"unknown robot parameter\(s\) \['spool'\]"):
        Robot.prototype().with_changes(spool=1.0)


def test_analytic_core_imports_only_numpy_numba_and_stdlib():
    core = pathlib.Path(__file__).resolve().parents[1] / "cspr_gym" / "core"
    allowed = {"numpy", "numba", "math", "numbers", "dataclasses", "typing", "__future__", "os", "tempfile",
               "reprlib", "cspr_gym", "json", "pathlib", "stat", "zipfile"}  # the last four: the file rules
    for f in core.glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                assert name.split(".")[0] in allowed, f"{f.name} imports {name}"


def test_importing_the_core_loads_no_simulator_or_learning_library():
    """In a fresh process: every module of cspr_gym.core imports without MuJoCo, Gymnasium, torch
    or SB3; and `import cspr_gym` then gymnasium registers the ids all the same."""
    import subprocess
    import sys

    code = ("import sys, pkgutil, importlib, cspr_gym.core as core\n"
            "[importlib.import_module('cspr_gym.core.' + m.name) for m in pkgutil.iter_modules(core.__path__)]\n"
            "print(sorted(m for m in ('mujoco', 'gymnasium', 'torch', 'stable_baselines3') if m in sys.modules))\n"
            "import gymnasium\n"
            "print('cspr_gym/Combined-v0' in gymnasium.envs.registration.registry)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["[]", "True"]
