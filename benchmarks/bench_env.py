"""Env steps/s of the default env beside the raw mj_step rate of its own model, in one run, and
the efficiency = env steps/s x physics substeps per env step / raw steps/s.

Raw mj_step is timed from the very states the env visited (each restored, untimed, from a
snapshot taken during the episodes) with the same controls, so both rates see the same physics.

    python benchmarks/bench_env.py [--env-id ID] [--episodes N]
"""

import argparse
import os
import time

import gymnasium as gym
import mujoco
import numpy as np

import cspr_gym  # noqa: F401  (registers the ids)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-id", default="cspr_gym/Ellipse-v0")
    ap.add_argument("--episodes", type=int, default=3)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    env = gym.make(args.env_id).unwrapped
    env.reset(seed=0)
    env.step(np.zeros(6))  # compile the servo kernel outside the timing
    substeps = env.drive_steps * env.plant.n_substeps
    steps, elapsed = 0, 0.0
    zero = np.zeros(6, dtype=np.float32)
    m, d = env.model, env.data
    fields = ("qpos", "qvel", "ctrl", "mocap_quat", "act")
    snapshots = []
    for ep in range(args.episodes):
        env.reset(seed=ep)
        t0 = time.perf_counter()
        for _ in range(env.n_steps):
            env.step(zero)
        elapsed += time.perf_counter() - t0
        steps += env.n_steps
        env.reset(seed=ep)  # the same episode again, snapshotting the state before each step
        for _ in range(env.n_steps):
            snapshots.append((d.time, [getattr(d, f).copy() for f in fields], m.actuator_biasprm.copy()))
            env.step(zero)
    env_rate = steps / elapsed
    raw_elapsed = 0.0
    for t, arrays, bias in snapshots:
        d.time = t
        for f, arr in zip(fields, arrays):
            getattr(d, f)[:] = arr
        m.actuator_biasprm[:] = bias
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=substeps)
        raw_elapsed += time.perf_counter() - t0
    raw = len(snapshots) * substeps / raw_elapsed
    print(f"{args.env_id}: dt {env.dt * 1e3:g} ms, {substeps} physics substeps per env step "
          f"({env.drive_steps} drive steps of {env.plant.n_substeps}), one core")
    print(f"env.step (unwrapped)  : {env_rate:10,.0f} env steps/s = {env_rate * substeps:10,.0f} physics steps/s")
    print(f"raw mj_step, same model and states: {raw:10,.0f} physics steps/s")
    print(f"efficiency = {env_rate:,.0f} x {substeps} / {raw:,.0f} = {env_rate * substeps / raw:.2f} (target >= 0.7)")


if __name__ == "__main__":
    main()
