"""The drives' 500 Hz servo loop, compiled: encoder, PD, drum motor, cable elastics, pulley swivel,
and MuJoCo's own mj_step (called through its C API), with no Python between substeps.

One call runs n control steps. At each step the drive reads its encoder (realistic plant) or
the cable length (ideal plant), computes

    u = ff + kp (l_meas - l_ref) + kd (l_meas_dot - l_ref_dot) - kp dl - kd dl_dot

and holds it for n_substeps physics steps. dl is an offset to the length set-point (whoever
computes it); with a command floor u_floor, the offset may not take u below min(u_floor, u
without the offset): it can never be what makes a drive command less than u_floor (the steps
where it was limited are flagged). On the realistic plant u drives the drum motor
(torque drum_radius u, saturated at torque_limit when spools are on, divided by the true
effective radius); on the ideal plant u is the cable tension, and a cable cannot push
(u < 0 gives zero tension and counts as slack).

Why the kernel calls mj_step itself: the drives update every substep group (500 Hz against
MuJoCo's 2 kHz), and a Python round trip per drive step would cost more than the physics
(benchmarks/bench_plant.py: the loop runs at 0.95x raw mj_step). It takes MuJoCo's C mj_step
from the library the binding loaded, checked against the binding's version at import, and the
model and data pointers of the binding's objects. The kernel gets mj_step's address as an
argument (MJ_STEP, read in this process) and calls through it (`_call_c`), so the compiled
code holds no address of one process and numba's on-disk cache can keep it
(benchmarks/bench_first_step.py: what a fresh process pays for its first reset and step).
"""

from __future__ import annotations

import ctypes
import glob
import math
import os

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from cspr_gym.kernel_cache import PackageLocator  # noqa: F401  (numba's cache of the kernels checked against the whole package)


def _mj_step_c():
    """MuJoCo's C mj_step from the library the Python binding ships (the kernel calls it between
    its own drive updates, with no Python in between); refused unless it is the binding's version."""
    folder = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco*.dll"):
        hits = sorted(glob.glob(os.path.join(folder, pattern)))
        if hits:
            lib = ctypes.CDLL(hits[0])
            lib.mj_versionString.restype = ctypes.c_char_p
            version = lib.mj_versionString().decode()
            if version != mujoco.mj_versionString():
                raise ImportError(f"the MuJoCo library {hits[0]} is version {version}, the Python binding "
                                  f"{mujoco.mj_versionString()}: reinstall mujoco")
            fn = lib.mj_step
            fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
            fn.restype = None
            return fn
    raise ImportError(f"cannot find the MuJoCo shared library in {folder}")


_MJ_STEP_FN = _mj_step_c()  # kept: the library stays loaded while this module lives
MJ_STEP = ctypes.cast(_MJ_STEP_FN, ctypes.c_void_p).value  # its address, for the kernels' `fn` argument


@intrinsic
def _call_c(typingctx, fn, m, d):
    """The C function void f(void *, void *) at address fn, called with the pointers m and d
    (all three integers): a call through an address the kernel receives, not one compiled in."""
    if not all(isinstance(t, types.Integer) for t in (fn, m, d)):
        return None

    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        f = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [ptr, ptr]).as_pointer())
        builder.call(f, [builder.inttoptr(args[1], ptr), builder.inttoptr(args[2], ptr)])
        return context.get_dummy_value()

    return types.none(fn, m, d), codegen

# integer layout of the `idx` array passed to the kernel
I_QP, I_QV, I_NSUB, I_IDEAL, I_PULLEYS, I_SPOOLS, I_ELASTIC = range(7)
I_CABLE_ACT, I_DRUM_ACT, I_DRUM_QP, I_DRUM_QV, I_MOCAP = 7, 13, 19, 25, 31
N_IDX = 37
# rows of the per-cable `par` array
P_EA, P_DAMP, P_WSCALE, P_WAMP, P_WPHASE, P_TLIM, P_SIGMA_HOME, P_ENC_HOME = range(8)
N_PAR = 8


@numba.njit(nogil=True, cache=True)
def _quat_rotate(q, v):
    w, x, y, z = q[0], q[1], q[2], q[3]
    # v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    cx = y * v[2] - z * v[1]
    cy = z * v[0] - x * v[2]
    cz = x * v[1] - y * v[0]
    return (v[0] + 2 * (w * cx + y * cz - z * cy),
            v[1] + 2 * (w * cy + z * cx - x * cz),
            v[2] + 2 * (w * cz + x * cy - y * cx))


@numba.njit(nogil=True, cache=True)
def _drum_angle(ds, rs, a, psi, q0):
    """Encoder angle q with rs q + a (sin(q + psi) - sin psi) = ds, Newton from q0."""
    q = q0
    for _ in range(3):
        f = rs * q + a * (math.sin(q + psi) - math.sin(psi)) - ds
        q -= f / (rs + a * math.cos(q + psi))
    return q, rs + a * math.cos(q + psi)


@numba.njit(nogil=True, cache=True)
def measure(idx, par, scal, qpos, qvel, b, a, q_state, length, rate, r_eff_out):
    """Cable lengths and rates as the drives measure them (see CablePlant.measured_cable_length)."""
    qp, qv = idx[I_QP], idx[I_QV]
    if idx[I_IDEAL] == 1:
        quat = qpos[qp + 3:qp + 7]
        wx, wy, wz = _quat_rotate(quat, qvel[qv + 3:qv + 6])  # body -> world angular velocity
        for j in range(6):
            ax, ay, az = _quat_rotate(quat, a[j])
            rx = qpos[qp] + ax - b[j, 0]
            ry = qpos[qp + 1] + ay - b[j, 1]
            rz = qpos[qp + 2] + az - b[j, 2]
            L = math.sqrt(rx * rx + ry * ry + rz * rz)
            vx = qvel[qv] + wy * az - wz * ay
            vy = qvel[qv + 1] + wz * ax - wx * az
            vz = qvel[qv + 2] + wx * ay - wy * ax
            length[j] = L
            rate[j] = (rx * vx + ry * vy + rz * vz) / L
        return
    r = scal[0]
    for j in range(6):
        sigma = qpos[idx[I_DRUM_QP + j]]
        sigma_dot = qvel[idx[I_DRUM_QV + j]]
        rs = r * (1.0 + par[P_WSCALE, j])
        q, r_eff = _drum_angle(sigma - par[P_SIGMA_HOME, j], rs, par[P_WAMP, j], par[P_WPHASE, j], q_state[j])
        q_state[j] = q
        r_eff_out[j] = r_eff
        length[j] = par[P_ENC_HOME, j] + r * q
        rate[j] = r * sigma_dot / r_eff


@numba.njit(nogil=True, cache=True)
def run_servo(fn, m_ptr, d_ptr, idx, par, scal, qpos, qvel, ctrl, mocap_quat, biasprm, act_force,
              b, a, q_state, swivel, ff, l_ref, r_ref, dl, dr, u_floor, kp, kd, out_tension, out_flags,
              out_command, out_pose):
    """n = len(ff) control steps, mj_step (its address fn, MJ_STEP) on the model and data at
    m_ptr and d_ptr. dl, dr (n, 6): length set-point offset and its rate;
    u_floor: command floor (-inf: none). out_tension (n, 6): tensions after each step;
    out_flags (n, 9): any cable slack, any drum torque-limited, any offset limited by the
    floor, then each cable slack; out_command (n, 6): the drive commands u;
    out_pose (n, 7): platform position and quaternion after each step."""
    n = ff.shape[0]
    nsub = idx[I_NSUB]
    ideal = idx[I_IDEAL] == 1
    length = np.empty(6)
    rate = np.empty(6)
    r_eff = np.empty(6)
    r = scal[0]
    for k in range(n):
        measure(idx, par, scal, qpos, qvel, b, a, q_state, length, rate, r_eff)
        sat = False
        limited = False
        for j in range(6):
            u_base = ff[k, j] + kp * (length[j] - l_ref[k, j]) + kd * (rate[j] - r_ref[k, j])
            u_res = -kp * dl[k, j] - kd * dr[k, j]
            u = u_base + u_res
            if u_res < 0.0 and u < u_floor:
                lo = u_base if u_base < u_floor else u_floor
                if u < lo:
                    u = lo
                    limited = True
            out_command[k, j] = u
            if ideal:
                ctrl[idx[I_CABLE_ACT + j]] = u if u > 0.0 else 0.0
                continue
            if idx[I_SPOOLS] == 1:
                torque = r * u
                lim = par[P_TLIM, j]
                if torque > lim:
                    torque = lim
                    sat = True
                elif torque < -lim:
                    torque = -lim
                    sat = True
                ctrl[idx[I_DRUM_ACT + j]] = torque / r_eff[j]
            else:
                ctrl[idx[I_DRUM_ACT + j]] = u
        if not ideal:
            set_elastics(idx, par, scal, qpos, biasprm)
            if idx[I_PULLEYS] == 1:
                swivel_pulleys(idx, qpos, b, a, swivel, mocap_quat)
        for _ in range(nsub):
            _call_c(fn, m_ptr, d_ptr)
        slack = False
        for j in range(6):
            f = act_force[idx[I_CABLE_ACT + j]]
            t = f if ideal else -f
            out_tension[k, j] = t + 0.0
            cable_slack = out_command[k, j] <= 0.0 if ideal else t <= 1e-6
            out_flags[k, 3 + j] = 1.0 if cable_slack else 0.0
            if cable_slack:
                slack = True
        out_flags[k, 0] = 1.0 if slack else 0.0
        out_flags[k, 1] = 1.0 if sat else 0.0
        out_flags[k, 2] = 1.0 if limited else 0.0
        qp = idx[I_QP]
        for i in range(7):
            out_pose[k, i] = qpos[qp + i]


@numba.njit(nogil=True, cache=True)
def set_elastics(idx, par, scal, qpos, biasprm):
    """Cable j: force = -k (L - rest) - c L_dot, k = EA / s, c = EA_damping / s (rigid cable: c
    as given), s the free length; L - rest is the stretch, so c damps the stretch rate only."""
    rest, free_off = scal[1], scal[2]
    for j in range(6):
        s = free_off + qpos[idx[I_DRUM_QP + j]]
        if s < 0.05:
            s = 0.05
        kc = par[P_EA, j] / s
        c = par[P_DAMP, j] / s if idx[I_ELASTIC] == 1 else par[P_DAMP, j]
        ia = idx[I_CABLE_ACT + j]
        biasprm[ia, 0] = kc * rest
        biasprm[ia, 1] = -kc
        biasprm[ia, 2] = -c


@numba.njit(nogil=True, cache=True)
def swivel_pulleys(idx, qpos, b, a, swivel, mocap_quat):
    """Turn each pulley about the vertical through B_j to face its attachment point A_j.
    swivel (12,): each pulley's heading as (cos, sin)."""
    qp = idx[I_QP]
    quat = qpos[qp + 3:qp + 7]
    for j in range(6):
        ax, ay, _ = _quat_rotate(quat, a[j])
        hx = qpos[qp] + ax - b[j, 0]
        hy = qpos[qp + 1] + ay - b[j, 1]
        h = math.sqrt(hx * hx + hy * hy)
        if h > 1e-9:  # directly below B_j the swivel keeps its last heading
            swivel[2 * j] = hx / h
            swivel[2 * j + 1] = hy / h
        c, s = swivel[2 * j], swivel[2 * j + 1]
        # rotation about z by the heading angle, from its cosine and sine (half-angle formulas)
        im = idx[I_MOCAP + j]
        mocap_quat[im, 0] = math.sqrt(max(0.0, 0.5 * (1.0 + c)))
        mocap_quat[im, 1] = 0.0
        mocap_quat[im, 2] = 0.0
        mocap_quat[im, 3] = math.copysign(math.sqrt(max(0.0, 0.5 * (1.0 - c))), s)
