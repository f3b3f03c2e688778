"""Wall time of the scoreboard: one agent against the feedforward baseline and every classical
controller on held-out test plants (`cspr evaluate AGENT`), pinned to one core, with the time
of each controller's episodes beside the total (target: 50 plants in at most 180 s).

    python benchmarks/bench_evaluate.py [--agent agents/combined] [--episodes 50]
"""

import argparse
import os
import time

import torch

from cspr_gym.evaluation.evaluate import all_controllers, evaluate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--agent", default="agents/combined")
    ap.add_argument("--episodes", type=int, default=50)
    args = ap.parse_args()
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


if __name__ == "__main__":
    main()
