"""Where a training run's time goes, and its env steps/s on this machine's cores, in one run.

1. The split, on one core: PPO as `cspr train` makes it (the config's n_envs in one process,
   VecNormalize), learning for a few rollouts; env time is timed inside the vectorised env,
   update time inside PPO.train, and the rest of the rollout (policy inference, the rollout
   buffer, normalisation, callbacks) is what remains of the wall time.
2. Env steps/s of a whole training run, side by side, each for the same number of steps:
   - dummy:       the config as committed (vec_env: dummy): n_envs in the learner's process;
   - subproc:     vec_env subproc: each env in its own process, the learner in the main one;
   - 2 x dummy:   two runs at once (what `cspr sweep` does with two cores), summed.

    python benchmarks/bench_train.py [--config configs/ellipse.yaml] [--rollouts 3]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time


def _build(config: str, vec_env: str | None, seed: int = 0):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from cspr_gym.training.config import load_config
    from cspr_gym.training.train import make_env, normalize_kwargs, ppo_kwargs

    cfg = load_config(config)
    zoo, cs = cfg["zoo"], cfg["cspr"]
    torch.set_num_threads(int(cs["torch_threads"]))
    venv = make_env(cfg["env_id"], int(zoo.get("n_envs", 1)), dict(zoo.get("env_kwargs") or {}), seed,
                    vec_env or cs["vec_env"], "train")
    venv = VecNormalize(venv, **normalize_kwargs(zoo))
    model = PPO(zoo["policy"], venv, seed=seed, device="cpu", verbose=0, **ppo_kwargs(zoo))
    return model, venv


def split(config: str, rollouts: int) -> dict:
    """Seconds in env stepping, in PPO updates and in the rest, over `rollouts` rollouts after one
    untimed warm-up rollout."""
    model, venv = _build(config, "dummy")
    inner = venv.venv
    timers = {"env": 0.0, "update": 0.0}
    step_wait = inner.step_wait

    def timed_step_wait():
        t0 = time.perf_counter()
        out = step_wait()
        timers["env"] += time.perf_counter() - t0
        return out

    inner.step_wait = timed_step_wait
    train = model.train

    def timed_train():
        t0 = time.perf_counter()
        train()
        timers["update"] += time.perf_counter() - t0

    model.train = timed_train
    per_rollout = model.n_steps * model.n_envs
    model.learn(per_rollout)  # warm-up: compile, first allocations
    timers.update(env=0.0, update=0.0)
    t0 = time.perf_counter()
    model.learn(per_rollout * rollouts, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    venv.close()
    steps = per_rollout * rollouts
    return {"steps": steps, "wall_s": wall, "env_s": timers["env"], "update_s": timers["update"],
            "rest_s": wall - timers["env"] - timers["update"]}


def _rate(config: str, vec_env: str | None, steps: int, seed: int, out=None) -> float:
    model, venv = _build(config, vec_env, seed)
    per_rollout = model.n_steps * model.n_envs
    model.learn(per_rollout)  # warm-up
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    rate = (model.num_timesteps - per_rollout) / (time.perf_counter() - t0)
    venv.close()
    if out is not None:
        out.put(rate)
    return rate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/ellipse.yaml")
    ap.add_argument("--rollouts", type=int, default=3)
    args = ap.parse_args()
    print(f"{args.config}; {os.cpu_count()} cores")
    s = split(args.config, args.rollouts)
    w = s["wall_s"]
    print(f"1. one core, {s['steps']} steps: {s['steps'] / w:.0f} env steps/s; of the wall time {w:.1f} s: "
          f"env steps {s['env_s'] / w:.1%}, PPO update {s['update_s'] / w:.1%}, "
          f"policy inference, buffer and the rest {s['rest_s'] / w:.1%}")
    model, venv = _build(args.config, "dummy")
    steps = model.n_steps * model.n_envs * args.rollouts
    venv.close()
    dummy = _rate(args.config, "dummy", steps, 0)
    sub = _rate(args.config, "subproc", steps, 0)
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=_rate, args=(args.config, "dummy", steps, seed, q)) for seed in (0, 1)]
    for p in procs:
        p.start()
    both = [q.get() for _ in procs]
    for p in procs:
        p.join()
    print(f"2. a training run, {steps} steps each: dummy {dummy:.0f} env steps/s; subproc {sub:.0f} "
          f"({sub / dummy:.2f}x dummy); two dummy runs at once {sum(both):.0f} in all "
          f"({' + '.join(f'{b:.0f}' for b in both)}; {sum(both) / dummy:.2f}x one run)")
    n = s["steps"]
    print(f"   per env step: {1e6 * s['env_s'] / n:.0f} us in the env, {1e6 * s['update_s'] / n:.0f} us in the "
          f"update, {1e6 * s['rest_s'] / n:.0f} us in the rest")


if __name__ == "__main__":
    main()
