"""The collectors that overlap the next rollout with PPO's update (a policy lag of one rollout,
as in IMPALA or APPO: another algorithm than PPO), against the plain runs, in many short rounds
taken in turn: on a host whose load moves within a minute, a ratio is taken within a round and
the medians of the rounds are compared, with how many rounds each collector beat plain batched.

Each round times, one after the other, for the same number of steps after one untimed warm-up
rollout each (bench_train.py's functions):
  - dummy:          the config as committed, n_envs in the learner's process (SB3's DummyVecEnv);
  - batched:        vec_env batched (the envs stepped by threads over the cores);
  - lagged:         the batched env, the update on a second thread (bench_train.lagged_rollouts);
  - process lagged: the batched env, the update in a process of its own, no GIL shared with the
                    collector (bench_train.process_lagged_rollouts);
the order turned by one each round, so that no collector always runs first or last.

    python benchmarks/bench_lag.py [--config configs/combined.yaml] [--rounds 6] [--rollouts 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_train as bt  # noqa: E402  (by name: process_lagged_rollouts' learner process imports it)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/combined.yaml")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--rollouts", type=int, default=2)
    args = ap.parse_args()
    for name in ("rounds", "rollouts"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name} must be a whole number >= 1; got {getattr(args, name)}")
    model, venv = bt._build(args.config, "dummy")
    steps = model.n_steps * model.n_envs * args.rollouts
    venv.close()
    runs = {
        "dummy": lambda: bt._rate(args.config, "dummy", steps, 0),
        "batched": lambda: bt._rate(args.config, "batched", steps, 0),
        "lagged": lambda: bt.lagged_rate(args.config, "batched", steps, 0),
        "process lagged": lambda: bt.lagged_rate(args.config, "batched", steps, 0, in_process=True),
    }
    names = list(runs)
    print(f"{args.config}; {len(os.sched_getaffinity(0))} cores; {args.rounds} rounds of {steps} env steps a run")
    print(f"  {'round':>5} " + " ".join(f"{n:>15}" for n in names) + "   (env steps/s)")
    rates = {n: [] for n in names}
    for r in range(args.rounds):
        order = names[r % len(names):] + names[:r % len(names)]
        got = {n: runs[n]() for n in order}
        for n in names:
            rates[n].append(got[n])
        print(f"  {r + 1:>5} " + " ".join(f"{got[n]:>15.0f}" for n in names), flush=True)
    print("ratio to dummy within each round; median; rounds above plain batched")
    for n in names[1:]:
        ratios = [a / d for a, d in zip(rates[n], rates["dummy"])]
        above = sum(a > b for a, b in zip(rates[n], rates["batched"]))
        tail = "" if n == "batched" else f"; above batched in {above} of {args.rounds}"
        print(f"  {n:>14}: {', '.join(f'{x:.2f}' for x in ratios)}; median {statistics.median(ratios):.2f}{tail}")


if __name__ == "__main__":
    main()
