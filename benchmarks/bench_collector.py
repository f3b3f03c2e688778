"""A training run's rate with collector.py's rollouts (`cspr: collector: lean`) and with SB3's own
collect_rollouts, on the dummy and the batched env, side by side in one run.

1. Rates: four runs of the config, each made once and learning on (with its updates) for
   `--rollouts` rollouts a round, in alternation round after round: dummy with SB3's collector
   (the run as SB3 makes it), batched with SB3's, batched with the lean one, dummy with the lean
   one. Each round's rates, their medians, and the ratios: to the dummy run with SB3's collector,
   and batched to dummy with the same collector.
2. The same weights: the lean and SB3 runs of each env, after the same steps, compared bit for bit.
3. The split of a rollout-and-update, per env step, on each env with each collector (bench_train.py's
   split: env time inside the vectorised env, the update inside PPO.train, the rest is the
   rollout's own Python), in alternation; and the env's time on dummy over its time batched, round
   by round (the batched env's share of a run); and the most the learner may take per env step
   for 1.6x were the batched env's step a perfect cores-times the dummy env's (bench_train.py's
   learner_needed), beside what the update and the rest took.

    python benchmarks/bench_collector.py [--config configs/combined.yaml] [--rounds 6] [--rollouts 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

VARIANTS = (("dummy", "sb3"), ("batched", "sb3"), ("batched", "lean"), ("dummy", "lean"))


class _OwnRandom:
    """The global random streams a model draws from (Python's, numpy's, torch's: SB3 seeds all three),
    kept apart for each of the runs that learn in turn in this process, so each is the run it would
    be alone."""

    def __init__(self):
        self.state = None

    def __enter__(self):
        import random

        import numpy as np
        import torch

        if self.state is not None:
            random.setstate(self.state[0])
            np.random.set_state(self.state[1])
            torch.set_rng_state(self.state[2])

    def __exit__(self, *exc):
        import random

        import numpy as np
        import torch

        self.state = (random.getstate(), np.random.get_state(), torch.get_rng_state())


def main():
    import torch
    from bench_train import _build, learner_needed, split

    from cspr_gym.training.collector import LeanPPO, lean_reason

    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/combined.yaml")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--rollouts", type=int, default=2, help="rollouts (with their updates) per run per round")
    args = ap.parse_args()
    for name in ("rounds", "rollouts"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name} must be a whole number >= 1; got {getattr(args, name)}")
    algos = {"sb3": None, "lean": LeanPPO}
    runs, own = {}, {k: _OwnRandom() for k in VARIANTS}
    for vec, collector in VARIANTS:
        with own[(vec, collector)]:
            model, venv = _build(args.config, vec, algo=algos[collector])
        if collector == "lean" and lean_reason(model) is not None:
            raise SystemExit(f"{args.config}: the lean collector stands aside here ({lean_reason(model)})")
        with own[(vec, collector)]:
            model.learn(model.n_steps * model.n_envs)  # warm-up, untimed: first allocations, first resets
        runs[(vec, collector)] = model
    per = model.n_steps * model.n_envs * args.rollouts
    print(f"{args.config}; {os.cpu_count()} cores; n_envs {model.n_envs}, {per} env steps a run a round, "
          f"torch threads {torch.get_num_threads()}")
    rates = {k: [] for k in runs}
    names = {k: f"{k[0]}+{k[1]}" for k in runs}
    print("1. env steps/s per round (ratio to dummy+sb3):")
    for r in range(args.rounds):
        for k, model in runs.items():
            with own[k]:
                t0 = time.perf_counter()
                model.learn(per, reset_num_timesteps=False)
                rates[k].append(per / (time.perf_counter() - t0))
        base = rates[("dummy", "sb3")][-1]
        print(f"   round {r}: " + ", ".join(f"{names[k]} {v[-1]:.0f} ({v[-1] / base:.2f}x)" for k, v in rates.items()),
              flush=True)
    med = {k: statistics.median(v) for k, v in rates.items()}
    base = med[("dummy", "sb3")]
    print("   medians: " + ", ".join(f"{names[k]} {v:.0f} ({v / base:.2f}x)" for k, v in med.items()))
    for collector in ("sb3", "lean"):
        per_round = sorted(b / d for d, b in zip(rates[("dummy", collector)], rates[("batched", collector)]))
        print(f"   batched / dummy, both with {collector}'s collector: median {statistics.median(per_round):.2f} "
              f"(rounds {per_round[0]:.2f}-{per_round[-1]:.2f})")
    for vec in ("dummy", "batched"):
        per_round = sorted(b / a for a, b in zip(rates[(vec, "sb3")], rates[(vec, "lean")]))
        print(f"   {vec}: lean / sb3 collector: median {statistics.median(per_round):.2f} "
              f"(rounds {per_round[0]:.2f}-{per_round[-1]:.2f})")
    print("2. the same weights after the same steps, lean against sb3's collector:")
    for vec in ("dummy", "batched"):
        a, b = (runs[(vec, c)].policy.state_dict() for c in ("sb3", "lean"))
        same = all(torch.equal(a[k], b[k]) for k in a)
        print(f"   {vec}: {'yes' if same else 'NO'} ({runs[(vec, 'lean')].num_timesteps} steps)")
    for model in runs.values():
        model.env.close()
    print("3. per env step (us), in alternation (2 rounds): env, update, rest (the rollout's own Python)")
    env_us, learner_us = {}, {}
    for r in range(2):
        for vec, collector in VARIANTS:
            s = split(args.config, args.rollouts, vec, algo=algos[collector])
            n = s["steps"]
            env_us[(r, vec, collector)] = 1e6 * s["env_s"] / n
            learner_us[(r, vec, collector)] = (1e6 * s["update_s"] / n, 1e6 * s["rest_s"] / n)
            print(f"   round {r} {vec}+{collector}: env {1e6 * s['env_s'] / n:.0f}, update "
                  f"{1e6 * s['update_s'] / n:.0f}, rest {1e6 * s['rest_s'] / n:.0f}", flush=True)
    for collector in ("sb3", "lean"):  # the env's own share of a run: its step on dummy over its step batched
        print(f"   env time, dummy / batched, with {collector}'s collector: " + ", ".join(
            f"round {r} {env_us[(r, 'dummy', collector)] / env_us[(r, 'batched', collector)]:.2f}x" for r in range(2)))
    cores = len(os.sched_getaffinity(0))
    for r in range(2):  # Amdahl, with the batched env's step a perfect `cores` times the dummy env's
        need = learner_needed(env_us[(r, "dummy", "lean")], cores)
        update, rest = learner_us[(r, "batched", "lean")]
        print(f"   round {r}: with the env's step {cores}x faster batched, 1.6x needs the learner (update and rest) "
              f"at {need:.0f} us per env step at most (from dummy+lean's env); batched+lean's update alone took "
              f"{update:.0f}, its rest {rest:.0f}")


if __name__ == "__main__":
    main()
