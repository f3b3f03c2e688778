"""Env steps/s of the default env beside the raw mj_step rate of its own model, in one run, and
the efficiency = env steps/s x physics substeps per env step / raw steps/s.

Raw mj_step is timed from the very states the env visited, step by step in alternation: before
each env.step the state is copied (untimed) into a second MjData, the env steps (timed), and
then raw mj_step advances the copy by the same substeps (timed). So both see the same physics
and the same load: on a shared machine the load changes within seconds, and a ratio of rates
timed apart measures the load as much as the code. Efficiency: the median over episodes.

Then the batched env (cspr_gym.envs.vector) beside the single env, in alternation: N copies
stepped by threads over every core this process may use, against one env on one core, each for
the same env steps per round; ratio = batched steps/s / single steps/s (median of the rounds),
and the efficiency per core.

    python benchmarks/bench_env.py [--env-id ID] [--episodes N] [--num-envs 8] [--base task_pi]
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
    ap.add_argument("--num-envs", type=int, default=8, help="copies of the batched env (default 8)")
    ap.add_argument("--base", default="feedforward", help="base controller of both envs (default feedforward)")
    ap.add_argument("--rounds", type=int, default=5, help="rounds of the batched comparison (default 5)")
    args = ap.parse_args()
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_setaffinity") else None
    if cores:
        os.sched_setaffinity(0, {cores[0]})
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
    if cores:
        os.sched_setaffinity(0, set(cores))
    batched(args, raw, substeps, len(cores) if cores else (os.cpu_count() or 1))


def batched(args, raw: float, substeps: int, n_cores: int) -> None:
    """The batched env against the single env, side by side, the same random actions."""
    n = args.num_envs
    kwargs = {} if args.base == "feedforward" else {"base_controller": args.base}
    single = gym.make(args.env_id, **kwargs).unwrapped
    venv = gym.make_vec(args.env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    rng = np.random.default_rng(0)
    steps = single.n_steps  # env steps of each side per round
    actions = rng.uniform(-0.3, 0.3, (steps, 6)).astype(np.float32)
    batch_actions = rng.uniform(-0.3, 0.3, (steps // n + 1, n, 6)).astype(np.float32)
    single.reset(seed=0)
    single.step(actions[0])
    venv.reset(seed=0)
    venv.step(batch_actions[0])  # compile outside the timing
    ratios, rates_single, rates_batched = [], [], []
    for r in range(args.rounds):
        single.reset(seed=r)
        t0 = time.perf_counter()
        for k in range(steps):
            _, _, term, trunc, _ = single.step(actions[k])
            if term or trunc:
                single.reset()
        t1 = time.perf_counter()
        venv.reset(seed=r)
        for k in range(steps // n):
            venv.step(batch_actions[k])
        t2 = time.perf_counter()
        rates_single.append(steps / (t1 - t0))
        rates_batched.append((steps // n) * n / (t2 - t1))
        ratios.append(rates_batched[-1] / rates_single[-1])
    venv.close()
    single_rate, batched_rate, ratio = (float(np.median(x)) for x in (rates_single, rates_batched, ratios))
    print(f"\nbatched env, {n} copies ({args.base} base) on {n_cores} cores, against one env on one core, "
          f"{args.rounds} rounds of {steps} env steps each, side by side:")
    print(f"single env:  {single_rate:10,.0f} env steps/s")
    print(f"batched env: {batched_rate:10,.0f} env steps/s")
    print(f"ratio per round: {', '.join(f'{x:.2f}' for x in ratios)}")
    print(f"ratio batched / single, median = {ratio:.2f} (target >= 1.8 on 2 cores); per core {ratio / n_cores:.2f}; "
          f"efficiency per core = {batched_rate * substeps / raw / n_cores:.2f}")


if __name__ == "__main__":
    main()
