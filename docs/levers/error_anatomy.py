"""What is left of the tracking error, and what a lever could still remove (docs/levers.md,
"What limits the combined motion").

1. The residual a fresh PPO policy of a config starts with (its deterministic mean, before any
   learning) against the exploration noise it samples with: how far a zero-initialised last
   layer could move the start (residual policy learning starts at exactly zero).
2. On validation plants, each controller's position error over the periodic part of the episode
   (after the transition), split into the part that repeats from period to period (the mean over
   the periods at the same phase: what a memory indexed by phase can learn and cancel) and the
   rest (what changes from one period to the next: noise, drift, transients), and each period's
   RMS in turn (a memory that learns shows as a falling row); and the repeating part split
   again across the plants, into the waveform common to them all (what a policy blind to the
   plant can cancel) and each plant's own (what needs the plant identified: memory); and how
   often the correction the drives get (base and residual, |a| <= 1) sits at its bound; and the
   transition from rest (before the periodic part) on its own. Every controller that needs no
   reinforcement learning (the ILC among them, where a shipped table fits the env) runs on the
   same plants and noise. Errors are the true position errors, vectors in mm, at the control rate.

    python docs/levers/error_anatomy.py [--agent agents/combined] [--plants 10]
"""

import argparse
import math

import gymnasium as gym
import numpy as np

import cspr_gym  # noqa: F401
from cspr_gym.evaluation.scoreboard import feedforward_env_kwargs, held_out_plant_seeds
from cspr_gym.training.agents import deterministic_policy, load_agent


def initial_residual(cfg: dict, env) -> tuple[float, float, float]:
    """(RMS, max) of a fresh policy's mean correction in mm over one episode's observations of
    the env (normalised as VecNormalize starts), and the std it explores with, in mm."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from cspr_gym.training.algorithms import algorithm_of
    from cspr_gym.training.config import learner_kwargs, normalize_kwargs

    zoo = cfg["zoo"]
    venv = VecNormalize(DummyVecEnv([lambda: gym.make(cfg["env_id"], **(zoo.get("env_kwargs") or {}))]),
                        **normalize_kwargs(zoo))
    algo, _ = algorithm_of(cfg).load()
    model = algo(zoo["policy"], venv, seed=0, device="cpu", **learner_kwargs(zoo))
    obs, means = venv.reset(), []
    done = [False]
    while not done[0]:  # the statistics learn as training would see them
        act, _ = model.predict(obs, deterministic=True)
        means.append(act[0])
        obs, _, done, _ = venv.step(act)
    scale = env.action_scale * env.residual_scale * 1000.0  # mm per unit action (the residual's own bound)
    means = np.asarray(means) * scale
    std = float(torch.exp(model.policy.log_std.detach()).mean()) * scale
    venv.close()
    return float(np.sqrt(np.mean(means**2))), float(np.abs(means).max()), std


def periodic_split(env, policy, plant_seed: int, noise_seed: int) -> tuple:
    """Mean squares (mm^2) over the periodic part of one episode: (all, its repeating part, the
    rest, then each period's own); the repeating waveform; the share of cable-steps at the bound;
    the mean square over the transition. With n periods the mean over them keeps 1/n of the non-repeating variance; the
    repeating part is corrected for it (rest / (n - 1) taken off), so the two add up to all."""
    obs, _ = env.reset(seed=noise_seed, options={"plant_seed": plant_seed})
    if hasattr(policy, "reset"):
        policy.reset()
    errors, applied, done = [], [], False
    while not done:
        obs, _, term, trunc, _ = env.step(policy(obs))
        errors.append(1000.0 * (env.plant.position - env._ref_p[env._k]))
        applied.append(env._prev_applied.copy())  # the correction the drives got (base + residual), in [-1, 1]
        done = term or trunc
    if term:
        raise RuntimeError(f"plant {plant_seed}: the episode terminated early")
    errors = np.asarray(errors)  # errors[i] at control step i + 1
    k0 = int(round(env.reference.duration / env.dt))
    p = env._period_steps
    n = (len(errors) - k0) // p
    if n < 2:
        raise ValueError(f"the episode holds {n} period(s) after its transition; at least 2 are needed")
    periodic = errors[k0:k0 + n * p].reshape(n, p, 3)
    ms = lambda x: float(np.mean(np.sum(x**2, axis=-1)))  # noqa: E731
    mean = periodic.mean(axis=0)
    rest = ms(periodic - mean) * n / (n - 1)
    at_bound = float(np.mean(np.abs(np.asarray(applied)[k0:k0 + n * p]) >= 0.999))
    return (ms(periodic), ms(mean) - rest / n, rest, *(ms(x) for x in periodic)), mean, at_bound, ms(errors[:k0])


def plant_split(waveforms: list) -> tuple[float, float]:
    """The repeating errors of P plants (each one period, (steps, 3)) split into the waveform
    common to them all (what a policy that does not know the plant can cancel) and each plant's
    own (what needs the plant identified): mean squares, the common one corrected for the 1/P of
    the plants' spread its estimate keeps."""
    w = np.asarray(waveforms)
    P = len(w)
    common = w.mean(axis=0)
    own = float(np.mean(np.sum((w - common) ** 2, axis=-1))) * P / (P - 1)
    return float(np.mean(np.sum(common**2, axis=-1))) - own / P, own


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agent", default="agents/combined")
    ap.add_argument("--plants", type=int, default=10)
    args = ap.parse_args()
    if not 2 <= args.plants <= 1000:
        ap.error(f"--plants must be a whole number from 2 to 1000 (a split across plants needs two); got {args.plants}")
    model, stats, cfg, _ = load_agent(args.agent)
    kwargs = dict(cfg["zoo"].get("env_kwargs") or {})
    if kwargs.get("trajectory_distribution") is not None:  # held out means held out: trajectories too
        kwargs["trajectory_seeds"] = "validation"
    env = gym.make(cfg["env_id"], **kwargs, plant_seeds="validation").unwrapped
    rms, peak, std = initial_residual(cfg, env)
    print(f"{args.agent}: a fresh policy of its config starts with a mean correction of {rms:.3f} mm RMS "
          f"(at most {peak:.3f} mm) and explores with a std of {std:.2f} mm per cable")
    from cspr_gym.evaluation.scoreboard import classical_policy

    ff_env = gym.make(cfg["env_id"], **feedforward_env_kwargs(kwargs), plant_seeds="validation").unwrapped
    from cspr_gym.control.controllers import unavailable
    from cspr_gym.evaluation.scoreboard import classical

    controllers = {"feedforward": (ff_env, lambda obs: np.zeros(6, np.float32)),
                   **{name: (ff_env, classical_policy(name, ff_env)) for name in classical()
                      if unavailable(name, ff_env) is None},
                   "policy": (env, deterministic_policy(model, stats))}
    seeds = held_out_plant_seeds(args.plants, 0, "validation")
    print(f"position error after the transition on {args.plants} validation plants (mm, pooled RMS):")
    print(f"{'':12s} {'all':>8s} {'repeating':>10s} {'rest':>8s}  {'repeating share':>15s}  "
          f"{'each period in turn':>20s}  {'repeating: common':>17s} {'own':>6s}  {'transition':>10s}  "
          "at the action bound")
    for name, (e, pol) in controllers.items():
        runs = [periodic_split(e, pol, s, i) for i, s in enumerate(seeds)]
        total, rep, rest, *periods = np.mean([r[0] for r in runs], axis=0)
        common, own = plant_split([r[1] for r in runs])
        print(f"{name:12s} {math.sqrt(total):8.3f} {math.sqrt(max(rep, 0.0)):10.3f} {math.sqrt(rest):8.3f}  "
              f"{rep / total:15.1%}  " + " ".join(f"{math.sqrt(x):6.3f}" for x in periods)
              + f"  {math.sqrt(max(common, 0.0)):17.3f} {math.sqrt(own):6.3f}  "
              f"{math.sqrt(np.mean([r[3] for r in runs])):10.3f}  {np.mean([r[2] for r in runs]):6.1%} of cable-steps")


if __name__ == "__main__":
    main()
