"""`cspr evaluate`: the residual policy against the analytic baseline on held-out test plants.

Both controllers run the same episodes: same test plant seeds, same observation-noise seeds.
The baseline is the env with a zero action (exactly the analytic baseline, tests/test_envs.py).
Errors are sampled at the env's control rate.
"""

from __future__ import annotations

import json
import math
import pathlib

import gymnasium as gym
import numpy as np

from cspr_gym.envs.tracking import PLANT_SEED_SETS
from cspr_gym.training.train import load_agent, normalize_obs

METRIC_KEYS = ("rms_position_mm", "max_position_mm", "rms_orientation_deg", "tension_min_N", "tension_max_N",
               "slack_time_s", "slack_time_transition_s", "control_effort_N")


def held_out_plant_seeds(episodes: int, seed: int, plant_set: str = "test") -> list[int]:
    if plant_set not in ("test", "validation"):
        raise ValueError(f"plant set must be 'test' or 'validation' (training never draws either); got {plant_set!r}")
    lo, hi = PLANT_SEED_SETS[plant_set]
    return [lo + (seed * episodes + i) % (hi - lo) for i in range(episodes)]


def _episode(env, policy, plant_seed: int, noise_seed: int) -> dict:
    obs, _ = env.reset(seed=noise_seed, options={"plant_seed": plant_seed})
    rec = {k: [] for k in ("t", "position_error_mm", "orientation_error_deg", "tension_min_N", "tension_max_N",
                           "slack_time_s", "control_effort_N", "tension_N", "residual_limited_time_s")}
    done = False
    reason = None
    while not done:
        action = policy(obs)
        obs, _, term, trunc, info = env.step(action)
        for k in rec:
            rec[k].append(info[k])
        done = term or trunc
        reason = info["termination_reason"]
    out = {k: np.asarray(v) for k, v in rec.items()}
    out["termination_reason"] = reason
    return out


def _summary(episodes: list[dict], transition_s: float = 0.0) -> dict:
    pe = np.concatenate([e["position_error_mm"] for e in episodes])
    oe = np.concatenate([e["orientation_error_deg"] for e in episodes])
    eff = np.concatenate([e["control_effort_N"] for e in episodes])
    return {
        "rms_position_mm": float(math.sqrt(np.mean(pe**2))),
        "max_position_mm": float(pe.max()),
        "rms_orientation_deg": float(math.sqrt(np.mean(oe**2))),
        "tension_min_N": float(min(e["tension_min_N"].min() for e in episodes)),
        "tension_max_N": float(max(e["tension_max_N"].max() for e in episodes)),
        "slack_time_s": float(sum(e["slack_time_s"].sum() for e in episodes)),
        "slack_time_transition_s": float(sum(e["slack_time_s"][e["t"] <= transition_s + 1e-9].sum() for e in episodes)),
        "control_effort_N": float(math.sqrt(np.mean(eff**2))),
        "residual_limited_time_s": float(sum(e["residual_limited_time_s"].sum() for e in episodes)),
        "terminated_episodes": int(sum(e["termination_reason"] is not None for e in episodes)),
        "per_episode_rms_position_mm": [float(math.sqrt(np.mean(e["position_error_mm"] ** 2))) for e in episodes],
    }


def evaluate(agent_dir: str, episodes: int = 10, seed: int = 0, plot_dir: str | None = None,
             plant_set: str = "test", env_overrides: dict | None = None) -> dict:
    """Policy and baseline on `episodes` held-out plants: the test set (the reported figures)
    or the validation set (for choosing between models without looking at the test set).
    env_overrides: env keywords to change from the agent's config (e.g. a robustness study)."""
    if int(episodes) != episodes or episodes < 1:
        raise ValueError(f"--episodes must be a whole number >= 1; got {episodes!r}")
    if int(seed) != seed or seed < 0:
        raise ValueError(f"--seed must be a whole number >= 0; got {seed!r}")
    seeds = held_out_plant_seeds(episodes, seed, plant_set)
    model, vecnorm, cfg, meta = load_agent(agent_dir)
    overrides = dict(env_overrides or {})
    if overrides:
        import inspect

        from cspr_gym.envs.tracking import CsprTrackingEnv

        allowed = set(inspect.signature(CsprTrackingEnv.__init__).parameters) - {"self", "plant_seeds", "render_mode"}
        unknown = sorted(set(overrides) - allowed)
        if unknown:
            raise ValueError(f"env keyword(s) {unknown} cannot be set for an evaluation; allowed: {sorted(allowed)}")
    env_kwargs = {**(cfg["zoo"].get("env_kwargs") or {}), **overrides, "plant_seeds": plant_set}
    import cspr_gym  # noqa: F401

    env = gym.make(cfg["env_id"], **env_kwargs).unwrapped
    zero = np.zeros(6, np.float32)

    def policy(obs):
        action, _ = model.predict(normalize_obs(vecnorm, obs[None]), deterministic=True)
        return np.clip(action[0], -1.0, 1.0).astype(np.float32)  # the Gaussian's mean, as PPO acts

    runs = {name: [_episode(env, pol, s, 1000 * seed + i) for i, s in enumerate(seeds)]
            for name, pol in (("baseline", lambda obs: zero), ("policy", policy))}
    report = {name: _summary(eps, env.reference.duration) for name, eps in runs.items()}
    report["ratio_rms_position"] = report["policy"]["rms_position_mm"] / report["baseline"]["rms_position_mm"]
    report["env_id"] = cfg["env_id"]
    report["plant_set"] = plant_set
    report["env_overrides"] = overrides
    report["transition_s"] = env.reference.duration
    report["plant_seeds"] = seeds
    report["episodes"] = episodes
    report["agent"] = {k: meta.get(k) for k in ("num_timesteps", "wall_time_s", "env_steps_per_s", "machine", "seed",
                                                "num_timesteps_including_init",
                                                "wall_time_to_this_model_including_init_s") if k in meta}
    if plot_dir:
        plot_comparison(runs, env.dt, pathlib.Path(plot_dir), cfg["env_id"])
    env.close()
    return report


def plot_comparison(runs: dict, dt: float, folder: pathlib.Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cspr_gym.plotting import save_figure

    folder.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(10, 4))
    for name, color in (("baseline", "tab:gray"), ("policy", "tab:blue")):
        e = runs[name][0]
        ax.plot(e["t"], e["position_error_mm"], color=color, lw=1, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("position error [mm]")
    ax.set_title(f"{title}: tracking error, test plant {0}")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, str(folder / "tracking_error.png"))
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for ax, name in zip(axes, ("baseline", "policy")):
        e = runs[name][0]
        for j in range(6):
            ax.plot(e["t"], e["tension_N"][:, j], lw=0.9, label=f"cable {j + 1}")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylabel("tension [N]")
        ax.set_title(f"{name}: cable tensions (cf. paper Figs. 8-9)")
    axes[0].legend(ncol=6, fontsize=7)
    axes[1].set_xlabel("t [s]")
    fig.tight_layout()
    save_figure(fig, str(folder / "tensions.png"))


def format_table(report: dict) -> str:
    rows = [("", "baseline", "policy")]
    for k in METRIC_KEYS:
        rows.append((k, f"{report['baseline'][k]:.4g}", f"{report['policy'][k]:.4g}"))
    rows.append(("ratio_rms_position", "", f"{report['ratio_rms_position']:.3f}"))
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join("  ".join(c.rjust(w[i]) if i else c.ljust(w[i]) for i, c in enumerate(r)) for r in rows)


def write_report(agent_dir: str, report: dict) -> None:
    from cspr_gym.core.atomic import atomic_write

    atomic_write(str(pathlib.Path(agent_dir) / "report.json"), lambda f: json.dump(report, f, indent=2))
