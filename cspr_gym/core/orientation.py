"""Tilt-and-torsion orientation (Section III-B-1, eqs. 40-45).

The paper's axis of tilt is s = [cos phi, sin phi, 0] (eq. 41), so with torsion sigma

    Q = Rz(phi) Rx(theta) Rz(sigma - phi),

which for sigma = 0 is the rotation by theta about s of eq. (42). Angular velocity and
acceleration are returned in the platform frame, as omega and omega_dot in eq. (3).
"""

from __future__ import annotations

import numpy as np


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _qmul(q1, q2):
    w1, x1, y1, z1 = np.moveaxis(q1, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(q2, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], -1)


def tilt_torsion_matrix(phi, theta, sigma=0.0) -> np.ndarray:
    """Q = Rz(phi) Rx(theta) Rz(sigma - phi); shape (..., 3, 3)."""
    phi, theta, sigma = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (phi, theta, sigma)))
    return _rz(phi) @ _rx(theta) @ _rz(sigma - phi)


def tilt_torsion_quaternion(phi, theta, sigma=0.0) -> np.ndarray:
    """The same rotation as a unit quaternion [w, x, y, z] (MuJoCo's order); shape (..., 4)."""
    phi, theta, sigma = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (phi, theta, sigma)))
    z = np.zeros_like(phi)

    def qz(a):
        return np.stack([np.cos(a / 2), z, z, np.sin(a / 2)], -1)

    qx = np.stack([np.cos(theta / 2), np.sin(theta / 2), z, z], -1)
    return _qmul(_qmul(qz(phi), qx), qz(sigma - phi))


def tilt_torsion_rates(angles, rates, accels):
    """Body-frame angular velocity and acceleration of Q = Rz(phi) Rx(theta) Rz(sigma - phi).

    angles, rates, accels: (..., 3) arrays of (phi, theta, sigma) and their first and second
    time derivatives. Returns (Q, omega, omega_dot), omega and omega_dot in the platform frame.
    For constant theta, sigma = 0 and phi_dot = omega this is eq. (44), and eq. (45) for omega_dot.
    """
    phi, theta, sigma = np.moveaxis(np.asarray(angles, float), -1, 0)
    dphi, dtheta, dsigma = np.moveaxis(np.asarray(rates, float), -1, 0)
    ddphi, ddtheta, ddsigma = np.moveaxis(np.asarray(accels, float), -1, 0)
    dpsi, ddpsi = dsigma - dphi, ddsigma - ddphi

    Rz_phi = _rz(phi)
    R1 = Rz_phi @ _rx(theta)
    Q = R1 @ _rz(sigma - phi)
    ez = np.zeros(phi.shape + (3,))
    ez[..., 2] = 1.0
    e1 = Rz_phi[..., :, 0]
    e3 = R1[..., :, 2]
    w1 = dphi[..., None] * ez + dtheta[..., None] * e1  # angular velocity of R1
    omega_fixed = w1 + dpsi[..., None] * e3
    e1_dot = dphi[..., None] * np.cross(ez, e1)
    e3_dot = np.cross(w1, e3)
    omega_dot_fixed = (ddphi[..., None] * ez + ddtheta[..., None] * e1 + dtheta[..., None] * e1_dot
                       + ddpsi[..., None] * e3 + dpsi[..., None] * e3_dot)
    # d/dt (Q^T w) = Q^T w_dot, because Q_dot^T w = -Q^T [w]x w = 0.
    omega = np.einsum("...ji,...j->...i", Q, omega_fixed)
    omega_dot = np.einsum("...ji,...j->...i", Q, omega_dot_fixed)
    return Q, omega, omega_dot


def quaternion_to_matrix(q) -> np.ndarray:
    """Rotation matrix of unit quaternion(s) [w, x, y, z]; shape (..., 3, 3)."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)



def relative_rotation_vector(w1, x1, y1, z1, w2, x2, y2, z2):
    """Rotation vector [rad] of conj(q1) q2, the shortest rotation from q1 to q2 in q1's frame,
    from the quaternions' components (scalars or equal-shape arrays); its norm is the angle."""
    w = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
    x = w1 * x2 - x1 * w2 - y1 * z2 + z1 * y2
    y = w1 * y2 + x1 * z2 - y1 * w2 - z1 * x2
    z = w1 * z2 - x1 * y2 + y1 * x2 - z1 * w2
    s = np.sqrt(x * x + y * y + z * z)
    # 2 atan2(s, |w|) / s, signed so that the angle is at most pi; s -> 0 leaves the vector -> 0
    scale = np.copysign(2.0, w) * np.arctan2(s, np.abs(w)) / np.maximum(s, 1e-300)
    return x * scale, y * scale, z * scale


def rotation_angle_between(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angle [rad] of the rotation between unit quaternions [w, x, y, z], (..., 4) -> (...):
    the norm of relative_rotation_vector."""
    q1, q2 = np.moveaxis(np.asarray(q1, float), -1, 0), np.moveaxis(np.asarray(q2, float), -1, 0)
    return np.sqrt(sum(c * c for c in relative_rotation_vector(*q1, *q2)))
