"""`cspr evaluate`: the residual policy against the feedforward baseline and every classical
controller on held-out test plants (cspr_gym.evaluation.scoreboard: same plants, same noise,
paired bootstrap confidence intervals over plants). Errors are sampled at the env's control rate.
"""

from __future__ import annotations

import json
import pathlib

import gymnasium as gym
import numpy as np

from cspr_gym.evaluation.scoreboard import (
    AGAINST,
    FEEDFORWARD,
    METRIC_KEYS,
    POLICY,
    check_workers,
    classical,
    column_color,
    format_scoreboard,
    held_out_plant_seeds,
    held_out_trajectory_pairs,
    run_controllers,
    run_episodes,
    scoreboard,
)
from cspr_gym.training.agents import deterministic_policy, load_agent


def all_controllers() -> tuple[str, ...]:
    """The columns an agent's scoreboard runs by default: the baseline, every classical controller, the policy."""
    return (FEEDFORWARD, *classical(), POLICY)

__all__ = ["evaluate", "compare_controllers", "format_table", "write_report", "held_out_plant_seeds", "METRIC_KEYS"]


def _controller_list(controllers, allowed) -> list[str]:
    names = list(allowed if controllers is None else controllers)
    unknown = [n for n in names if n not in allowed]
    if unknown or not names:
        raise ValueError(f"controllers must name some of {list(allowed)}; got {names!r}")
    return [n for n in allowed if n in names]  # a fixed column order


def _check_count(episodes, seed) -> None:
    if isinstance(episodes, bool) or int(episodes) != episodes or episodes < 1:
        raise ValueError(f"episodes must be a whole number >= 1; got {episodes!r}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a whole number >= 0; got {seed!r}")


def _check_overrides(overrides: dict) -> None:
    from cspr_gym.envs.keywords import check_settable

    check_settable(overrides, "an evaluation's env_overrides")


def evaluate(agent_dir: str, episodes: int = 50, seed: int = 0, plot_dir: str | None = None,
             plant_set: str = "test", env_overrides: dict | None = None, controllers=None,
             against: str | None = None, workers: int = 1) -> dict:
    """The policy, the feedforward baseline and the classical controllers on `episodes` held-out
    plants: the test set (the reported figures) or the validation set (for choosing between
    models without looking at the test set). env_overrides: env keywords to change from the
    agent's config (e.g. a robustness study). controllers: which to run (default all).
    against: another agent, run on its own env with the same plants and noise (a generalist
    against a specialist: both envs must track the same trajectory), compared with the policy.
    workers: processes for the episodes (the same report with any number; `cspr evaluate`
    gives one per core)."""
    _check_count(episodes, seed)
    check_workers(workers)
    names = _controller_list(controllers, all_controllers())
    if POLICY not in names:
        raise ValueError(f"controllers must include 'policy' to evaluate an agent; got {names!r} "
                         "(cspr compare runs the controllers without one)")
    seeds = held_out_plant_seeds(episodes, seed, plant_set)
    noise = [1000 * seed + i for i in range(episodes)]
    import torch

    torch.set_num_threads(1)  # one observation at a time: more threads only contend
    model, vecnorm, cfg, meta = load_agent(agent_dir)
    overrides = dict(env_overrides or {})
    _check_overrides(overrides)
    env_kwargs = {**(cfg["zoo"].get("env_kwargs") or {}), **overrides, "plant_seeds": plant_set}
    env_kwargs, trajectories = held_out_trajectory_pairs(env_kwargs, episodes, seed, plant_set)
    import cspr_gym  # noqa: F401

    env = gym.make(cfg["env_id"], **env_kwargs).unwrapped

    policy = deterministic_policy(model, vecnorm)
    other = None
    if against is not None:  # the other agent checked before the first episode
        shared = {k: v for k, v in overrides.items() if not k.startswith("trajectory_")}  # periods, noise, ...
        other = _against_env(against, cfg["env_id"], env, plant_set, shared)
    skipped = {} if controllers is None else None  # the default columns leave out what cannot run here
    runs, transition_s = run_controllers(cfg["env_id"], env_kwargs, [n for n in names if n != POLICY], seeds, noise,
                                         extra={POLICY: (env, policy)}, trajectory_seeds=trajectories,
                                         skipped=skipped, workers=workers)
    names = [n for n in names if n not in (skipped or {})]
    if other is not None:
        other_env, other_policy = other
        runs[AGAINST] = run_episodes([(other_env, other_policy, s, n, None) for s, n in zip(seeds, noise)], workers)
        other_env.close()
        names = [*names, AGAINST]
    runs = {n: runs[n] for n in names}
    report = scoreboard(runs, transition_s, subject=POLICY, seed=seed)
    if FEEDFORWARD in runs:  # the keys of earlier reports, for existing users
        report["baseline"] = report["controllers"][FEEDFORWARD]
        report["ratio_rms_position"] = report["comparisons"][f"{POLICY}_vs_{FEEDFORWARD}"]["ratio_rms_position"]
    report["policy"] = report["controllers"][POLICY]
    report.update(env_id=cfg["env_id"], plant_set=plant_set, env_overrides=overrides, transition_s=transition_s,
                  plant_seeds=seeds, episodes=episodes, trajectory_seeds=trajectories,
                  base_controller=env.base_controller_name, skipped_controllers=skipped or {})
    report["agent"] = {k: meta.get(k) for k in ("num_timesteps", "wall_time_s", "env_steps_per_s", "machine",
                                                "versions", "seed",
                                                "num_timesteps_including_init",
                                                "wall_time_to_this_model_including_init_s") if k in meta}
    if plot_dir:
        plot_comparison(runs, pathlib.Path(plot_dir), cfg["env_id"], seeds[0])
    env.close()
    return report




def _against_env(agent_dir: str, env_id: str, env, plant_set: str, overrides: dict):
    """(env, policy) of the other agent on its own env (with the same env overrides), refused
    unless it tracks the same one trajectory as `env` (the same reference on the control grid)."""
    model, vecnorm, cfg, _ = load_agent(agent_dir)
    if cfg["env_id"] != env_id:
        raise ValueError(f"against {agent_dir!r} was trained on {cfg['env_id']}, this agent on {env_id}")
    other_kwargs, trajectories = held_out_trajectory_pairs({**(cfg["zoo"].get("env_kwargs") or {}), **overrides,
                                                            "plant_seeds": plant_set}, 1, 0, plant_set)
    if trajectories is not None:
        raise ValueError(f"against {agent_dir!r} draws its trajectory (a trajectory_distribution); an agent is "
                         "compared with another on one trajectory: --set trajectory_nominal=true puts a generalist "
                         "on its family's own")
    other = gym.make(cfg["env_id"], **other_kwargs).unwrapped
    if other.table.p.shape != env.table.p.shape or not np.allclose(other.table.p, env.table.p, atol=1e-12):
        other.close()
        raise ValueError(f"against {agent_dir!r} tracks another trajectory than this agent's env (for a "
                         "generalist, --set trajectory_nominal=true puts it on its family's own trajectory)")
    return other, deterministic_policy(model, vecnorm)


def compare_controllers(env_id: str, env_kwargs: dict | None = None, episodes: int = 50, seed: int = 0,
                        plant_set: str = "test", controllers=None, plot_dir: str | None = None,
                        subject: str | None = None, workers: int = 1) -> dict:
    """`cspr compare`: the feedforward baseline and the classical controllers, no agent; each
    classical controller against the baseline, or `subject` against every other controller.
    workers: processes for the episodes (the same report with any number)."""
    _check_count(episodes, seed)
    check_workers(workers)
    names = _controller_list(controllers, (FEEDFORWARD, *classical()))
    if FEEDFORWARD not in names:
        names = [FEEDFORWARD, *names]
    if subject is not None and subject not in names:
        raise ValueError(f"subject must be one of the controllers run {names}; got {subject!r}")
    kwargs = dict(env_kwargs or {})
    _check_overrides(kwargs)
    based = sorted(k for k in ("base_controller", "base_controller_kwargs") if k in kwargs)
    if based:  # every column runs on the analytic baseline alone: a base would be silently dropped
        raise ValueError(f"compare runs every controller on the analytic baseline, so {', '.join(based)} has no "
                         "meaning here; choose the columns with controllers (CLI: --controllers), their gains "
                         "with cspr tune")
    seeds = held_out_plant_seeds(episodes, seed, plant_set)
    skipped = {} if controllers is None else None
    # held out means held out: an env that draws its trajectory draws it from the same held-out set
    run_kwargs, trajectories = held_out_trajectory_pairs({**kwargs, "plant_seeds": plant_set}, episodes, seed,
                                                         plant_set)
    runs, transition_s = run_controllers(env_id, run_kwargs, names, seeds,
                                         [1000 * seed + i for i in range(episodes)], skipped=skipped,
                                         trajectory_seeds=trajectories, workers=workers)
    if subject is not None and subject not in runs:
        raise ValueError(f"subject {subject!r} cannot run on this env: {skipped[subject]}")
    report = scoreboard(runs, transition_s, subject=subject, seed=seed)
    report.update(env_id=env_id, plant_set=plant_set, env_overrides=kwargs, transition_s=transition_s,
                  plant_seeds=seeds, episodes=episodes, trajectory_seeds=trajectories,
                  skipped_controllers=skipped or {})
    if plot_dir:
        plot_comparison(runs, pathlib.Path(plot_dir), env_id, seeds[0])
    return report


def plot_comparison(runs: dict, folder: pathlib.Path, title: str, plant_seed: int) -> None:
    """Tracking error of every controller, and the tensions of each, over the first episode."""
    from matplotlib.figure import Figure

    from cspr_gym.plotting import save_figure

    folder.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(10, 4))
    ax = fig.subplots()
    for name, eps in runs.items():
        e = eps[0]
        ax.plot(e["t"], e["position_error_mm"], color=column_color(name), lw=1, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("position error [mm]")
    ax.set_title(f"{title}: tracking error, test plant {plant_seed}")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, str(folder / "tracking_error.png"))
    fig = Figure(figsize=(10, 3 * len(runs)))
    axes = np.atleast_1d(fig.subplots(len(runs), 1, sharex=True))
    for ax, (name, eps) in zip(axes, runs.items()):
        e = eps[0]
        for j in range(6):
            ax.plot(e["t"], e["tension_N"][:, j], lw=0.9, label=f"cable {j + 1}")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylabel("tension [N]")
        ax.set_title(f"{name}: cable tensions (cf. paper Figs. 8-9)")
    axes[0].legend(ncol=6, fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    save_figure(fig, str(folder / "tensions.png"))


def format_table(report: dict) -> str:
    """The scoreboard as printed by `cspr evaluate` and `cspr compare`."""
    return format_scoreboard(report)


def write_report(agent_dir: str, report: dict) -> None:
    """Save report.json in the agent folder, atomically."""
    from cspr_gym.core.atomic import atomic_write

    atomic_write(str(pathlib.Path(agent_dir) / "report.json"), lambda f: json.dump(report, f, indent=2))
