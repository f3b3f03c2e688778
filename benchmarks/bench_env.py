"""Env steps/s of the default env beside the raw mj_step rate of its own model, in one run, and
the efficiency = env steps/s x physics substeps per env step / raw steps/s.

Raw mj_step is timed from the very states the env visited, step by step in alternation: before
each env.step the state is copied (untimed) into a second MjData, the env steps (timed), and
then raw mj_step advances the copy by the same substeps (timed). So both see the same physics
and the same load: on a shared machine the load changes within seconds, and a ratio of rates
timed apart measures the load as much as the code. Efficiency: the median over episodes.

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
    ap.add_argument("--episodes", type=int, default=7, help="rounds (episodes)")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    env = gym.make(args.env_id).unwrapped
    env.reset(seed=0)
    env.step(np.zeros(6))  # compile the servo kernel outside the timing
    substeps = env.drive_steps * env.plant.n_substeps
    zero = np.zeros(6, dtype=np.float32)
    m, d = env.model, env.data
    d2 = mujoco.MjData(m)
    env_rates, raw_rates = [], []
    for ep in range(args.episodes):
        env.reset(seed=ep)
        t_env = t_raw = 0.0
        for _ in range(env.n_steps):
            mujoco.mj_copyData(d2, m, d)
            t0 = time.perf_counter()
            env.step(zero)
            t1 = time.perf_counter()
            mujoco.mj_step(m, d2, nstep=substeps)
            t2 = time.perf_counter()
            t_env += t1 - t0
            t_raw += t2 - t1
        env_rates.append(env.n_steps / t_env)
        raw_rates.append(env.n_steps * substeps / t_raw)
    ratios = [e * substeps / r for e, r in zip(env_rates, raw_rates)]
    env_rate, raw, eff = float(np.median(env_rates)), float(np.median(raw_rates)), float(np.median(ratios))
    print(f"{args.env_id}: dt {env.dt * 1e3:g} ms, {substeps} physics substeps per env step "
          f"({env.drive_steps} drive steps of {env.plant.n_substeps}), one core")
    print(f"env.step (unwrapped), median of {args.episodes} episodes: {env_rate:10,.0f} env steps/s = "
          f"{env_rate * substeps:10,.0f} physics steps/s")
    print(f"raw mj_step, same model and states, median: {raw:10,.0f} physics steps/s")
    print(f"efficiency per round: {', '.join(f'{r:.2f}' for r in ratios)}")
    print(f"efficiency = env steps/s x {substeps} / raw, median of the rounds = {eff:.2f} (target >= 0.7)")


if __name__ == "__main__":
    main()
