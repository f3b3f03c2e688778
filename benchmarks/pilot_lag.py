"""A pilot of what the policy lag does to learning: the config trained for --steps env steps by
plain PPO and by the lagged collector whose update runs in a process of its own
(bench_train.process_lagged_rollouts), from the same seed and the same first rollout. Each pair
is then scored on the validation plants (never the test plants), on the same plants and noise
(`cspr evaluate --plants validation --against`), with a paired 95% CI.

Both sides make the same number of updates; the lagged side collects one rollout more, which no
update uses, and its seconds include its learner process's start (the timing is bench_lag.py's
job, not this script's). Both step the batched env (plain PPO on it is the dummy run's bits). The lagged side's
learning rate stays at its schedule's start (lagged_rollouts' note); the committed configs'
rates are constant. A pilot, not the distribution check the issue asks for: a few seeds and a
fraction of a full run.

    python benchmarks/pilot_lag.py --out DIR [--config configs/combined.yaml] [--steps 400000]
                                   [--seeds 0,1] [--episodes 20]

DIR must not exist yet: the script makes it, and writes an agent folder per side and seed there.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_train as bt  # noqa: E402  (by name: process_lagged_rollouts' learner process imports it)


def _train(config: str, seed: int, steps: int, lagged: bool):
    """(model, its VecNormalize, seconds) after `steps` env steps of plain or lagged PPO."""
    model, venv = bt._build(config, "batched", seed)
    per_rollout = model.n_steps * model.n_envs
    rollouts = max(1, steps // per_rollout)
    t0 = time.perf_counter()
    if lagged:  # the first rollout and its update as plain PPO's, then one rollout behind
        model.learn(per_rollout)
        if rollouts > 1:
            bt.process_lagged_rollouts(model, rollouts - 1, config, seed)
    else:
        model.learn(rollouts * per_rollout)
    return model, venv, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True, help="a folder that does not exist yet")
    ap.add_argument("--config", default="configs/combined.yaml")
    ap.add_argument("--steps", type=int, default=400_000)
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--episodes", type=int, default=20)
    args = ap.parse_args()
    if args.steps < 1:
        raise SystemExit(f"--steps must be a whole number >= 1; got {args.steps}")
    if args.episodes < 2:
        raise SystemExit(f"--episodes must be a whole number >= 2 (a paired CI); got {args.episodes}")
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        seeds = []
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise SystemExit(f"--seeds must be distinct whole numbers >= 0, comma-separated; got {args.seeds!r}")
    out = pathlib.Path(args.out)
    if os.path.lexists(out):
        raise SystemExit(f"--out {str(out)!r} exists; give a folder that does not exist yet (the script makes it)")
    from cspr_gym.evaluation.evaluate import evaluate
    from cspr_gym.training.agent_files import NormStats, save_agent
    from cspr_gym.training.config import load_config

    cfg = load_config(args.config)
    out.mkdir(parents=True)
    print(f"{args.config}; {len(os.sched_getaffinity(0))} cores; {args.steps} env steps a side; seeds {seeds}; "
          f"{args.episodes} validation plants")
    for seed in seeds:
        folders = {}
        for side, lagged in (("plain", False), ("lagged", True)):
            model, venv, seconds = _train(args.config, seed, args.steps, lagged)
            folder = out / f"{side}_s{seed}"
            save_agent(model, NormStats.of(venv), folder, cfg["text"],
                       {"env_id": cfg["env_id"], "seed": seed, "num_timesteps": int(model.num_timesteps),
                        "collector": side, "wall_time_s": seconds})
            venv.close()
            folders[side] = folder
            print(f"  seed {seed} {side:>6}: {max(1, args.steps // (model.n_steps * model.n_envs))} updates, "
                  f"{int(model.num_timesteps)} env steps collected, in {seconds:.0f} s", flush=True)
        report = evaluate(str(folders["lagged"]), episodes=args.episodes, plant_set="validation",
                          controllers=["feedforward", "policy"], against=str(folders["plain"]),
                          workers=len(os.sched_getaffinity(0)))
        rms = {name: report["controllers"][name]["rms_position_mm"] for name in ("feedforward", "against", "policy")}
        print(f"  seed {seed} RMS position error on the validation plants: baseline {rms['feedforward']:.2f} mm, "
              f"plain {rms['against']:.2f} mm, lagged {rms['policy']:.2f} mm", flush=True)
        c = report["comparisons"]
        for key, label in (("policy_vs_feedforward", "lagged against the baseline"),
                           ("policy_vs_against", "lagged against plain")):
            ci = c[key]["ratio_rms_position_ci95"]
            print(f"  seed {seed} {label}: RMS ratio {c[key]['ratio_rms_position']:.3f}"
                  + (f" [95% CI {ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")
                  + f", better on {100 * c[key]['fraction_of_plants_better']:.0f}% of {c[key]['plants']} plants",
                  flush=True)


if __name__ == "__main__":
    main()
