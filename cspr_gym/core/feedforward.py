"""Feedforward cable tensions: the exact inverse dynamics (eqs. 4-8) and the paper's closed forms.

The exact solve M k = gamma is unique wherever M is invertible, so it is the truth every
closed form is checked against (tests/test_feedforward.py, docs/errata.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from cspr_gym.core.family import Trajectory, TrajectorySample
from cspr_gym.core.robot import Robot
from cspr_gym.kernel_cache import PackageLocator  # noqa: F401  (numba's cache of the kernels checked against the whole package)


@dataclass(frozen=True)
class Feedforward:
    """Exact inverse dynamics at N samples."""

    k: np.ndarray  # (N, 6) tension-to-length ratios k_j = f_j / rho_j [N/m] (eq. 6)
    tension: np.ndarray  # (N, 6) tau_j = k_j rho_j [N] (eq. 8)
    cable_length: np.ndarray  # (N, 6) rho_j [m] (eq. 1)


@numba.njit(cache=True, nogil=True)
def _inverse_dynamics_kernel(p, Q, p_ddot, omega, omega_dot, a, b, mass, inertia, g, k_out, rho_out):
    """Per sample: build M (eq. 7) and gamma (eq. 5), solve M k = gamma by Gaussian elimination
    with partial pivoting. A singular M (a pivot at most 1e-12 of M's largest entry) gives NaN."""
    n = p.shape[0]
    A = np.empty((6, 7))
    Qa = np.empty((6, 3))
    for s in range(n):
        for j in range(6):
            for i in range(3):
                Qa[j, i] = Q[s, i, 0] * a[j, 0] + Q[s, i, 1] * a[j, 1] + Q[s, i, 2] * a[j, 2]
            r0 = p[s, 0] + Qa[j, 0] - b[j, 0]
            r1 = p[s, 1] + Qa[j, 1] - b[j, 1]
            r2 = p[s, 2] + Qa[j, 2] - b[j, 2]
            rho_out[s, j] = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            A[0, j] = r0
            A[1, j] = r1
            A[2, j] = r2
            A[3, j] = r1 * Qa[j, 2] - r2 * Qa[j, 1]
            A[4, j] = r2 * Qa[j, 0] - r0 * Qa[j, 2]
            A[5, j] = r0 * Qa[j, 1] - r1 * Qa[j, 0]
        A[0, 6] = -mass * p_ddot[s, 0]
        A[1, 6] = -mass * p_ddot[s, 1]
        A[2, 6] = mass * (-g - p_ddot[s, 2])
        w0, w1, w2 = omega[s, 0], omega[s, 1], omega[s, 2]
        L0, L1, L2 = inertia[0] * w0, inertia[1] * w1, inertia[2] * w2
        t0 = inertia[0] * omega_dot[s, 0] + (w1 * L2 - w2 * L1)
        t1 = inertia[1] * omega_dot[s, 1] + (w2 * L0 - w0 * L2)
        t2 = inertia[2] * omega_dot[s, 2] + (w0 * L1 - w1 * L0)
        for i in range(3):
            A[3 + i, 6] = Q[s, i, 0] * t0 + Q[s, i, 1] * t1 + Q[s, i, 2] * t2
        scale = 0.0  # a pivot below 1e-12 of M's largest entry: singular to working precision
        for i in range(6):
            for j in range(6):
                scale = max(scale, abs(A[i, j]))
        singular = False
        for c in range(6):
            piv = c
            big = abs(A[c, c])
            for i in range(c + 1, 6):
                v = abs(A[i, c])
                if v > big:
                    big = v
                    piv = i
            if big <= 1e-12 * scale:
                singular = True
                break
            if piv != c:
                for j in range(c, 7):
                    tmp = A[c, j]
                    A[c, j] = A[piv, j]
                    A[piv, j] = tmp
            inv = 1.0 / A[c, c]
            for i in range(c + 1, 6):
                f = A[i, c] * inv
                if f != 0.0:
                    for j in range(c + 1, 7):
                        A[i, j] -= f * A[c, j]
        if singular:
            for j in range(6):
                k_out[s, j] = np.nan
            continue
        for i in range(5, -1, -1):
            acc = A[i, 6]
            for j in range(i + 1, 6):
                acc -= A[i, j] * k_out[s, j]
            k_out[s, i] = acc / A[i, i]


def inverse_dynamics(robot: Robot, sample: TrajectorySample) -> Feedforward:
    """Exact feedforward: solve M k = gamma (eqs. 4-8) at every sample, batched."""
    return inverse_dynamics_arrays(robot, sample.p, sample.Q, sample.p_ddot, sample.omega,
                                   sample.omega_dot)


def inverse_dynamics_arrays(robot: Robot, p, Q, p_ddot, omega, omega_dot) -> Feedforward:
    """Exact inverse dynamics (eqs. 4-8) for arrays of poses and their derivatives: the cable tensions."""
    p = np.ascontiguousarray(p, dtype=float).reshape(-1, 3)
    n = p.shape[0]
    Q = np.ascontiguousarray(Q, dtype=float).reshape(n, 3, 3)
    arrs = [np.ascontiguousarray(x, dtype=float).reshape(n, 3) for x in (p_ddot, omega, omega_dot)]
    k = np.empty((n, 6))
    rho = np.empty((n, 6))
    _inverse_dynamics_kernel(p, Q, *arrs, robot.a, robot.b, float(robot.mass),
                             np.ascontiguousarray(robot.inertia), float(robot.g), k, rho)
    return Feedforward(k=k, tension=k * rho, cable_length=rho)


def static_stiffness(robot: Robot, p, Q) -> np.ndarray:
    """k holding the platform at rest at (p, Q) against gravity alone; (N, 6)."""
    p = np.asarray(p, float).reshape(-1, 3)
    z = np.zeros_like(p)
    return inverse_dynamics_arrays(robot, p, Q, z, z, z).k


# ---------------------------------------------------------------- closed forms of Section IV


def closed_form_stiffness(traj: Trajectory, t, printed: bool = False) -> np.ndarray:
    """The paper's closed-form k_j on the periodic trajectory at times t; (N, 6).

    Each family holds its own (Trajectory.closed_form_stiffness): natural-translation
    k_sj = -m g / (6 z_s) (Section IV-B-1); natural-combined eq. (65); ellipse eq. (66);
    combined eq. (76), printed=True with the printed h_1, which is wrong (docs/errata.md).
    A family without one (figure-eight) is refused: its feedforward is the exact solve.
    """
    k = traj.closed_form_stiffness(np.atleast_1d(np.asarray(t, float)), printed=printed)
    if k is None:
        raise ValueError(f"trajectory {traj.name!r} has no closed-form stiffness; its feedforward is the "
                         f"exact inverse dynamics (closed_form=False, the default)")
    return k
