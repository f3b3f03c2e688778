"""Wall time of the scoreboard: one agent against the feedforward baseline and every classical
controller on held-out test plants (`cspr evaluate AGENT`), pinned to one core, with the time
of each controller's episodes beside the total (target: 50 plants in at most 180 s).
With --workers N: the whole scoreboard on one process and on N (`cspr evaluate --workers`),
in alternation for --rounds rounds, on every core this process may use, side by side, and
whether the reports are the same.

    python benchmarks/bench_evaluate.py [--agent agents/combined] [--episodes 50]
    python benchmarks/bench_evaluate.py --workers 2 [--rounds 2] [--episodes 50]
"""

import argparse
import json
import os
import time

import torch

from cspr_gym.evaluation.evaluate import all_controllers, evaluate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--agent", default="agents/combined")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    if args.workers is not None and not 2 <= args.workers <= 256:
        raise SystemExit(f"--workers must be a whole number in [2, 256]; got {args.workers}")
    if args.rounds < 1:
        raise SystemExit(f"--rounds must be a whole number >= 1; got {args.rounds}")
    if args.workers is not None:
        return compare_workers(args)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    torch.set_num_threads(1)
    evaluate(args.agent, episodes=1, seed=99)  # compile and load once, untimed
    per = {}
    for name in all_controllers():
        if name == "policy":
            continue
        t0 = time.perf_counter()
        evaluate(args.agent, episodes=args.episodes, controllers=["policy"] if name == "feedforward" else
                 ["policy", name])
        per[name] = time.perf_counter() - t0
    t0 = time.perf_counter()
    rep = evaluate(args.agent, episodes=args.episodes)
    total = time.perf_counter() - t0
    print(f"{rep['env_id']}: {args.episodes} test plants, one core, controllers {list(rep['controllers'])}")
    print(f"policy alone                     : {per['feedforward']:7.1f} s")
    for name in ("task_pi", "repetitive"):
        print(f"policy + {name:<24}: {per[name]:7.1f} s")
    print(f"all controllers (cspr evaluate)  : {total:7.1f} s, "
          f"{'within' if total <= 180 else 'over'} the 180 s target")


def compare_workers(args):
    """The scoreboard on one process and on args.workers, in alternation, the same report each."""
    torch.set_num_threads(1)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    evaluate(args.agent, episodes=1, seed=99)  # compile and load once, untimed
    times = {1: [], args.workers: []}
    reports = {}
    for _ in range(args.rounds):
        for w in times:
            t0 = time.perf_counter()
            reports[w] = json.dumps(evaluate(args.agent, episodes=args.episodes, workers=w), sort_keys=True)
            times[w].append(time.perf_counter() - t0)
    print(f"{args.agent}: {args.episodes} test plants, every controller, {cores} cores, {args.rounds} rounds "
          "in alternation")
    for w, ts in times.items():
        print(f"workers {w:>3}: " + ", ".join(f"{t:6.1f} s" for t in ts))
    ratios = [a / b for a, b in zip(times[1], times[args.workers])]
    print(f"one process / {args.workers} workers: " + ", ".join(f"{r:.2f}x" for r in ratios))
    print(f"same report: {'yes' if reports[1] == reports[args.workers] else 'NO'}")


if __name__ == "__main__":
    main()
