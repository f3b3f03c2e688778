"""Batched exact inverse dynamics (eqs. 4-8) on one core: samples/s of the compiled kernel,
beside numpy's generic batched solve and a per-sample loop, measured in the same run.

    python benchmarks/bench_inverse_dynamics.py [--samples N]
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from cspr_gym.core.feedforward import inverse_dynamics  # noqa: E402
from cspr_gym.core.trajectories import Combined  # noqa: E402


def numpy_batched(robot, s):
    M = robot.wrench_matrix(s.p, s.Q)
    I = robot.inertia
    tau = np.einsum("nij,nj->ni", s.Q, s.omega_dot * I + np.cross(s.omega, s.omega * I))
    gamma = np.concatenate([robot.mass * (np.array([0, 0, -robot.g]) - s.p_ddot), tau], axis=1)
    return np.linalg.solve(M, gamma[..., None])[..., 0]


def per_sample(robot, s):
    I = robot.inertia
    out = np.empty((len(s), 6))
    for i in range(len(s)):
        M = robot.wrench_matrix(s.p[i], s.Q[i])
        tau = s.Q[i] @ (s.omega_dot[i] * I + np.cross(s.omega[i], s.omega[i] * I))
        gamma = np.concatenate([robot.mass * (np.array([0, 0, -robot.g]) - s.p_ddot[i]), tau])
        out[i] = np.linalg.solve(M, gamma)
    return out


def rate(fn, n, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--loop-samples", type=int, default=5_000)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    traj = Combined()
    robot = traj.robot
    s = traj.sample(np.linspace(0, 50 * traj.period, args.samples))
    small = traj.sample(np.linspace(0, traj.period, args.loop_samples))
    inverse_dynamics(robot, small)  # compile / load the cached kernel outside the timing
    k = inverse_dynamics(robot, s).k
    err = np.max(np.abs(k[:20000] - numpy_batched(robot, traj.sample(s.t[:20000]))))
    r_kernel = rate(lambda: inverse_dynamics(robot, s), args.samples)
    r_numpy = rate(lambda: numpy_batched(robot, s), args.samples)
    r_loop = rate(lambda: per_sample(robot, small), args.loop_samples, repeat=1)
    print(f"samples: {args.samples} (loop: {args.loop_samples}), one core, max |dk| vs numpy {err:.2e}")
    print(f"compiled batched kernel : {r_kernel:12,.0f} samples/s")
    print(f"numpy batched solve     : {r_numpy:12,.0f} samples/s")
    print(f"per-sample numpy loop   : {r_loop:12,.0f} samples/s")
    print(f"ratio kernel / per-sample loop : {r_kernel / r_loop:8.1f}x")
    print(f"ratio kernel / numpy batched   : {r_kernel / r_numpy:8.1f}x")
    print(f"target >= 1,000,000 samples/s : {'met' if r_kernel >= 1e6 else 'NOT met'}")


if __name__ == "__main__":
    main()
