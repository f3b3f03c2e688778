"""Env steps/s of the default env beside the raw mj_step rate of its own model, in one run, and
the efficiency = env steps/s x physics substeps per env step / raw steps/s.

Raw mj_step is timed from the very states the env visited, step by step in alternation: before
each env.step the state is copied (untimed) into a second MjData, the env steps (timed), and
then raw mj_step advances the copy by the same substeps (timed). So both see the same physics
and the same load: on a shared machine the load changes within seconds, and a ratio of rates
timed apart measures the load as much as the code. Efficiency: the median over episodes.

Then the batched env (cspr_gym.envs.vector) beside the single env, for each base controller
(none, the task-space PI, the ILC): one env on one core, and the batched env (N copies) on 1, 2,
... threads up to the cores this process may use, in short rounds taken in turn (400 env steps
of each side, a fifth of a second or so: the host's load changes over seconds), the same random
actions, after one untimed round. Printed per base (medians of the rounds): env steps/s, the
ratio to one env (and its quartiles over the rounds), the speed-up over the batched env on one thread,
the serial fraction that speed-up implies by Amdahl's law (s = (T / speed-up - 1) / (T - 1)),
env steps/s per core, and the efficiency per core against raw mj_step (of the one env's model,
from the state it reached, on one core, timed in the same round: the median of the rounds'
ratios; until 2026-12-22 it used the raw rate of the efficiency's episodes, timed minutes
before, and on a host whose speed moved in between printed figures above 1).

On a machine shared with other work (a virtual machine whose cores the host also gives to
others), what two cores give changes by the minute. So each round also times what the machine
gives right then: the drive loop alone (compiled, no Python, no GIL, no batch), on each of T
threads alone and on all T at once with a plant each (bench_cores.WaitingThreads: threads that
wait for the load spinning, as the batched env's workers wait for a batch; threads started for
each load, as here before 2026-12-22, timed their start and placement too and gave a lower
ceiling: bench_cores.py prints both), and the script prints that ratio (the machine's ceiling
for T threads) beside the batched env's, and the share of CPU time the host took from this
machine during the comparison (steal, from /proc/stat, where there is one).

    python benchmarks/bench_env.py [--env-id ID] [--episodes N] [--num-envs 8]
                                   [--bases feedforward,task_pi,ilc] [--rounds 40] [--round-steps 400]
"""

import argparse
import functools
import os
import sys
import time

import gymnasium as gym
import mujoco
import numpy as np

import cspr_gym  # noqa: F401  (registers the ids)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_cores import WaitingThreads, cpu_times, drive  # noqa: E402  (the ceiling as bench_cores.py times it)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-id", default="cspr_gym/Ellipse-v0")
    ap.add_argument("--episodes", type=int, default=7, help="rounds (episodes)")
    ap.add_argument("--num-envs", type=int, default=8, help="copies of the batched env (default 8)")
    ap.add_argument("--bases", default="feedforward,task_pi,ilc",
                    help="base controllers of the batched comparison, comma-separated (default: none, task_pi, ilc)")
    ap.add_argument("--rounds", type=int, default=40, help="rounds of the batched comparison (default 40)")
    ap.add_argument("--round-steps", type=int, default=400,
                    help="env steps of each side per round (default 400; whole batches; resets included)")
    args = ap.parse_args()
    for name, value, low in (("--episodes", args.episodes, 1), ("--num-envs", args.num_envs, 1),
                             ("--rounds", args.rounds, 1), ("--round-steps", args.round_steps, args.num_envs)):
        if value < low:
            what = f"{low} (--num-envs)" if name == "--round-steps" else f"{low}"
            raise SystemExit(f"{name} must be a whole number >= {what}; got {value}")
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
    batched(args, substeps, len(cores) if cores else (os.cpu_count() or 1))


def batched(args, substeps: int, n_cores: int) -> None:
    """For each base: one env on one core, the batched env on 1 ... n_cores threads, and the
    machine's own ceiling (the drive loop alone on 1 and on n_cores threads), in short slices
    taken in turn, the same random actions: each side's slices see the same load of the host."""
    from cspr_gym.control.controllers import FEEDFORWARD, unavailable
    from cspr_gym.envs.vector import CsprVectorEnv

    n = args.num_envs
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_setaffinity") else None
    threads = list(range(1, n_cores + 1))
    steps = args.round_steps - args.round_steps % n  # env steps of each side per round
    print(f"\nbatched env, {n} copies, against one env on one core; {args.rounds} rounds after an untimed one, in "
          f"each {steps} env steps of one env and of the batched env on {', '.join(map(str, threads))} thread(s), "
          f"in turn; {n_cores} cores")
    for base in args.bases.split(","):
        kwargs = {} if base == FEEDFORWARD else {"base_controller": base}
        single = gym.make(args.env_id, **kwargs).unwrapped
        why = None if base == FEEDFORWARD else unavailable(base, single)
        if why:
            print(f"{base}: skipped ({why})")
            continue
        venvs = {t: CsprVectorEnv(num_envs=n, n_threads=t, **{**single.spec.kwargs, **kwargs}) for t in threads}
        rng = np.random.default_rng(0)
        actions = rng.uniform(-0.3, 0.3, (steps, 6)).astype(np.float32)
        batch_actions = rng.uniform(-0.3, 0.3, (steps // n, n, 6)).astype(np.float32)
        single.reset(seed=0)
        single.step(actions[0])
        for v in venvs.values():
            v.reset(seed=0)
            v.step(batch_actions[0])  # compile and start the threads outside the timing
        probes = [gym.make(args.env_id).unwrapped for _ in range(n_cores)]
        for e in probes:
            e.reset(seed=0)
        waiting = WaitingThreads([functools.partial(drive, e) for e in probes]) if n_cores > 1 else None
        rates = {"single": [], **{t: [] for t in threads}}
        machine, raws = [], []  # the machine's ceiling and raw mj_step's rate, each round
        m, copy = single.model, mujoco.MjData(single.model)
        raw_steps = steps * substeps // 4  # a quarter of one env's round, in raw mj_step
        stat0 = cpu_times()
        for r in range(-1, args.rounds):  # round -1 warms the caches and the threads up, untimed
            if cores:
                os.sched_setaffinity(0, {cores[0]})
            t0 = time.perf_counter()
            for k in range(steps):
                _, _, term, trunc, _ = single.step(actions[k])
                if term or trunc:
                    single.reset()
            if r >= 0:
                rates["single"].append(steps / (time.perf_counter() - t0))
            mujoco.mj_copyData(copy, m, single.data)
            t0 = time.perf_counter()
            mujoco.mj_step(m, copy, nstep=raw_steps)
            if r >= 0:
                raws.append(raw_steps / (time.perf_counter() - t0))
            for t, v in venvs.items():
                if cores:
                    os.sched_setaffinity(0, set(cores[:t]))
                t0 = time.perf_counter()
                for k in range(steps // n):
                    v.step(batch_actions[k])
                if r >= 0:
                    rates[t].append(steps / (time.perf_counter() - t0))
            if cores:
                os.sched_setaffinity(0, set(cores))
            if waiting is not None:
                c = waiting.ratio(max(20, steps // (2 * n_cores)))
                if r >= 0:
                    machine.append(c)
        stat1 = cpu_times()
        if waiting is not None:
            waiting.close()
        for v in venvs.values():
            v.close()
        one = float(np.median(rates["single"]))
        top = threads[-1]
        q = np.percentile(rates["single"], [25, 75])
        print(f"{args.env_id} base {base}: one env {one:8,.0f} env steps/s (median of the rounds; quartiles "
              f"{q[0]:,.0f}-{q[1]:,.0f})")
        print("  threads  env steps/s  x one env  (quartiles)  x 1 thread  serial fraction  steps/s per core  "
              "efficiency per core")
        for t in threads:
            per_round = [b / s for b, s in zip(rates[t], rates["single"])]
            ratio = float(np.median(per_round))
            lo, hi = np.percentile(per_round, [25, 75])
            speedup = float(np.median([b / s for b, s in zip(rates[t], rates[1])]))
            serial = (t / speedup - 1) / (t - 1) if t > 1 else float("nan")
            rate = float(np.median(rates[t]))
            efficiency = float(np.median([b * substeps / w / t for b, w in zip(rates[t], raws)]))
            print(f"  {t:7d}  {rate:11,.0f}  {ratio:9.2f}  {f'{lo:.2f}-{hi:.2f}':>11}  {speedup:10.2f}  "
                  f"{'' if t == 1 else f'{serial:15.1%}':>15}  {rate / t:16,.0f}  {efficiency:19.2f}")
        if machine:
            share = [b / s / c for b, s, c in zip(rates[top], rates["single"], machine)]
            lo, hi = np.percentile(machine, [25, 75])
            slo, shi = np.percentile(share, [25, 75])
            print(f"  the machine: {top} threads of the drive loop alone made {float(np.median(machine)):.2f}x one "
                  f"thread (median of the rounds; quartiles {lo:.2f}-{hi:.2f}); the batched env on {top} threads "
                  f"made {float(np.median(share)):.0%} of that (quartiles {slo:.0%}-{shi:.0%})")
        if stat0 and stat1 and stat1[1] > stat0[1]:
            print(f"  steal: the host took {(stat1[0] - stat0[0]) / (stat1[1] - stat0[1]):.1%} of this machine's CPU "
                  "time during the comparison")


if __name__ == "__main__":
    main()
