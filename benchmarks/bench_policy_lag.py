"""`cspr train`'s `policy_lag: 1` (cspr_gym/training/lagged.py: each PPO update in a learner
process beside the next rollout) against plain PPO, as the rate of a training run's steady
state, in short rounds taken in turn: on a host whose load moves within a minute, each ratio is
taken within its round, and the medians of the rounds are compared.

Each round runs, one after the other (the order turned by one each round):
  - dummy:   --config as committed (configs/combined.yaml: SB3's DummyVecEnv, plain PPO);
  - batched: the same config on vec_env batched (plain PPO, the dummy run's bits);
  - lagged:  --lagged-config (configs/combined_lagged.yaml: the batched env and policy_lag 1);
  - lagged, short spin: the lagged run with the batched env's threads spinning at most as long
             as the rule before 2026-12-21 (SPINS reads, about 0.2 ms, against SPIN_LIMIT_S,
             3 ms): a thread that spins through the collector's gaps takes a core from the learner;
  - nice:    the lagged run with its learner process at niceness +19 (LaggedPPO.learner_nice),
             so that the collector's threads come first where both want a core; the same
             updates, bit for bit (only their timing moves);
  - nice, short spin: both;
  - `--also NAME=CONFIG` (repeatable): another config's run on vec_env batched, named NAME (a
             recipe's lever, e.g. docs/levers/combined_epochs5.yaml, timed beside the recipe);
`--variants` picks which of the six above run (default all; dummy always runs, the ratios' base;
with batched among them, each later variant's ratio to it is printed too);
each `--rollouts` rollouts of a new model from seed 0. A run's rate is the env steps of its
rollouts after the first over the seconds from the end of its first rollout to the end of its
last: each of those cycles is one rollout and one update (side by side for the lagged run), so
the learner process's start and the lagged run's last update alone, paid once a run, are left
out. They are printed as a learn() call's seconds beyond its cycles. Validation is left out
too: it costs both sides the same serial seconds (one env, every eval_freq steps).

    python benchmarks/bench_policy_lag.py [--config configs/combined.yaml]
        [--lagged-config configs/combined_lagged.yaml] [--rounds 6] [--rollouts 4]
        [--variants dummy,batched,lagged,short spin,nice,nice short] [--also NAME=CONFIG ...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_train as bt  # noqa: E402

NICE = 19  # the niced learner's niceness (Linux's lowest priority)
VARIANTS = ("dummy", "batched", "lagged", "short spin", "nice", "nice short")
LAGGED = VARIANTS[2:]  # the variants that run --lagged-config


def cycle_rate(config: str, vec_env: str | None, rollouts: int, seed: int = 0,
               spin_limit_s: float | None = None, learner_nice: int = 0) -> tuple[float, float]:
    """(env steps/s over the cycles after the first rollout, a learn() call's seconds beyond them);
    spin_limit_s: the batched env's threads spinning at most that long; learner_nice: a lagged
    model's learner process at that niceness."""
    from stable_baselines3.common.callbacks import BaseCallback

    class RolloutEnds(BaseCallback):
        def __init__(self):
            super().__init__()
            self.ends = []

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            self.ends.append(time.perf_counter())

    model, venv = bt._build(config, vec_env, seed)
    if learner_nice:
        model.learner_nice = learner_nice
    if spin_limit_s is not None:
        from cspr_gym.training.runs import threaded_of

        threaded_of(venv)._stepper.set_spin_limit(spin_limit_s)
    per_rollout = model.n_steps * model.n_envs
    clock = RolloutEnds()
    t0 = time.perf_counter()
    model.learn(per_rollout * rollouts, callback=clock)
    wall = time.perf_counter() - t0
    venv.close()
    cycles = clock.ends[-1] - clock.ends[0]
    return (rollouts - 1) * per_rollout / cycles, wall - cycles


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/combined.yaml")
    ap.add_argument("--lagged-config", default="configs/combined_lagged.yaml")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--rollouts", type=int, default=4)
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated, of " + ", ".join(VARIANTS))
    ap.add_argument("--also", action="append", default=[], metavar="NAME=CONFIG",
                    help="another config timed on vec_env batched in the same rounds")
    args = ap.parse_args()
    chosen = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in chosen if v not in VARIANTS]
    if unknown or not chosen:
        raise SystemExit(f"--variants must name some of {list(VARIANTS)!r}; got {args.variants!r}")
    also = {}
    for text in args.also:
        name, sep, config = text.partition("=")
        if not sep or not name or not config or len(name) > 10 or name in VARIANTS or name in also:
            raise SystemExit(f"--also {text!r}: expected NAME=CONFIG with NAME new and at most 10 characters")
        if not os.path.isfile(config):
            raise SystemExit(f"--also {text!r}: no config file at {config!r}")
        also[name] = config
    if args.rounds < 1:
        raise SystemExit(f"--rounds must be a whole number >= 1; got {args.rounds}")
    if args.rollouts < 2:
        raise SystemExit(f"--rollouts must be a whole number >= 2 (a cycle after the first rollout); got "
                         f"{args.rollouts}")
    from cspr_gym.training.config import load_config

    if any(v in chosen for v in LAGGED):  # read only where a lagged variant runs
        lagged = load_config(args.lagged_config)
        if lagged["cspr"]["policy_lag"] != 1:
            raise SystemExit(f"--lagged-config {args.lagged_config!r} has cspr.policy_lag "
                             f"{lagged['cspr']['policy_lag']}; give a config with policy_lag: 1")
    from cspr_gym.envs.vector import _spin_seconds

    short = _spin_seconds()
    runs = {"dummy": (args.config, "dummy"), "batched": (args.config, "batched"),
            "lagged": (args.lagged_config, None), "short spin": (args.lagged_config, None, 0, short),
            "nice": (args.lagged_config, None, 0, None, NICE), "nice short": (args.lagged_config, None, 0, short, NICE)}
    runs = {n: r for n, r in runs.items() if n == "dummy" or n in chosen}
    runs.update({n: (config, "batched") for n, config in also.items()})
    names = list(runs)
    print(f"{' and '.join(dict.fromkeys(r[0] for r in runs.values()))}; {len(os.sched_getaffinity(0))} cores; "
          f"{args.rounds} rounds; "
          f"each run {args.rollouts} rollouts, timed over the last {args.rollouts - 1}")
    print(f"  {'round':>5} " + " ".join(f"{n:>10}" for n in names) + "   (env steps/s; a learn()'s other seconds)")
    rates, other = {n: [] for n in names}, {n: [] for n in names}
    for r in range(args.rounds):
        order = names[r % len(names):] + names[:r % len(names)]
        got = {n: cycle_rate(*runs[n][:2], args.rollouts, *runs[n][2:]) for n in order}
        for n in names:
            rates[n].append(got[n][0])
            other[n].append(got[n][1])
        print(f"  {r + 1:>5} " + " ".join(f"{got[n][0]:>10.0f}" for n in names) + "   "
              + ", ".join(f"{n} {got[n][1]:.1f} s" for n in names), flush=True)
    print("ratio to dummy within each round; median; rounds at 1.6x or more")
    for n in names[1:]:
        ratios = [a / d for a, d in zip(rates[n], rates["dummy"])]
        print(f"  {n:>10}: {', '.join(f'{x:.2f}' for x in ratios)}; median {statistics.median(ratios):.2f}; "
              f"{sum(x >= 1.6 for x in ratios)} of {args.rounds} at 1.6x or more")
    others = [n for n in names if n not in ("dummy", "batched")]
    if "batched" in names and others:  # a trainer against plain PPO on the same env
        print("ratio to batched (plain PPO on the same env) within each round; median")
        for n in others:
            ratios = [a / b for a, b in zip(rates[n], rates["batched"])]
            print(f"  {n:>10}: {', '.join(f'{x:.2f}' for x in ratios)}; median {statistics.median(ratios):.2f}")


if __name__ == "__main__":
    main()
