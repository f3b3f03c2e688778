"""Soak: a million env steps of hostile actions over every registered id and hundreds of plants.

Episodes cycle through the five registered ids and five action kinds (uniform random,
bang-bang, constant +1, constant -1, a shipped policy plus noise), each on a plant seed of its
own; max_slack_s is large, so episodes run their length unless they diverge. Prints the steps,
the exceptions, the non-finite values (observation, reward, info), the termination reasons,
MuJoCo's warnings and the rate. tests/test_soak.py runs a 20,000-step version.

    python benchmarks/soak.py [--steps 1000000] [--plants 250]
"""

import argparse
import collections
import math
import numbers
import time
import traceback

import gymnasium as gym
import numpy as np
import torch

import cspr_gym
from cspr_gym.training.agents import load_agent

IDS = [*cspr_gym.ENV_IDS, cspr_gym.GENERAL_ENV_ID]
KINDS = ("uniform", "bang_bang", "plus_one", "minus_one", "policy_noise")


def _finite(value) -> bool:
    if isinstance(value, numbers.Number) and not isinstance(value, bool):
        return math.isfinite(value)
    if isinstance(value, np.ndarray) and value.dtype.kind == "f":
        return bool(np.isfinite(value).all())
    return True


def soak(steps: int, plants: int = 250, seed: int = 0) -> dict:
    """Run at least `steps` env steps; returns the tallies."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(seed)
    envs = {i: gym.make(i, max_slack_s=1e6).unwrapped for i in IDS}
    agents = []  # (model, normalisation, base controller): each policy runs on its own base
    for name in ("ellipse", "combined"):
        model, norm, cfg, _ = load_agent(f"agents/{name}")
        agents.append((model, norm, (cfg["zoo"].get("env_kwargs") or {}).get("base_controller", "feedforward")))
    policy_envs = {}
    tally = collections.Counter()
    reasons = collections.Counter()
    seeds_used, episode, t0 = set(), 0, time.perf_counter()
    while tally["steps"] < steps:
        env_id, kind = IDS[episode % len(IDS)], KINDS[(episode // len(IDS)) % len(KINDS)]
        plant_seed = episode % plants
        model, norm, base = agents[episode % 2]
        if kind == "policy_noise":
            if (env_id, base) not in policy_envs:
                policy_envs[env_id, base] = gym.make(env_id, max_slack_s=1e6, base_controller=base).unwrapped
            env = policy_envs[env_id, base]
        else:
            env = envs[env_id]
        try:
            obs, _ = env.reset(seed=episode, options={"plant_seed": plant_seed} if env.randomize else None)
            seeds_used.add(plant_seed)
            done, sign = False, 1.0
            while not done:
                if kind == "uniform":
                    a = rng.uniform(-1, 1, 6)
                elif kind == "bang_bang":
                    sign = -sign if rng.random() < 0.2 else sign
                    a = sign * np.where(rng.random(6) < 0.5, 1.0, -1.0)
                elif kind == "plus_one":
                    a = np.ones(6)
                elif kind == "minus_one":
                    a = -np.ones(6)
                else:
                    a, _ = model.predict(norm.normalize_obs(obs[None]), deterministic=True)
                    a = np.clip(a[0] + rng.normal(0, 0.3, 6), -1, 1)
                obs, reward, term, trunc, info = env.step(a.astype(np.float32))
                tally["steps"] += 1
                tally["non_finite"] += int(not (_finite(obs) and _finite(reward)
                                                and all(_finite(v) for v in info.values())))
                tally["mujoco_warnings"] += info["mujoco_warnings"]
                done = term or trunc
            reasons[info["termination_reason"] or "truncated (episode end)"] += 1
        except Exception:  # counted and shown, never hidden
            tally["exceptions"] += 1
            traceback.print_exc()
        episode += 1
    elapsed = time.perf_counter() - t0
    for env in [*envs.values(), *policy_envs.values()]:
        env.close()
    return {"steps": tally["steps"], "episodes": episode, "plant_seeds": len(seeds_used),
            "exceptions": tally["exceptions"], "non_finite": tally["non_finite"],
            "mujoco_warnings": tally["mujoco_warnings"], "termination_reasons": dict(reasons),
            "steps_per_s": tally["steps"] / elapsed, "ids": IDS, "action_kinds": KINDS}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--plants", type=int, default=250)
    args = ap.parse_args()
    r = soak(args.steps, args.plants)
    print(f"steps {r['steps']:,} in {r['episodes']} episodes, {r['plant_seeds']} plant seeds, ids {r['ids']}, "
          f"actions {list(r['action_kinds'])}")
    print(f"exceptions {r['exceptions']}, non-finite values {r['non_finite']}, MuJoCo warnings "
          f"{r['mujoco_warnings']}")
    print("termination reasons: " + ", ".join(f"{k} {v}" for k, v in sorted(r["termination_reasons"].items())))
    print(f"{r['steps_per_s']:,.0f} env steps/s (one process)")


if __name__ == "__main__":
    main()
