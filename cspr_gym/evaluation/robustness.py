"""`cspr robustness`: every controller on the same held-out plants with one plant or loop
parameter moved outside what the agent was trained on, one row per value.

A row moves one thing from the agent's own env: a randomised plant parameter (its range scaled,
`EA=0.5`, or replaced, `EA=250:350`; the env keyword `randomization`), a drive gain (`kp`, `kd`),
the observation noise (`noise_scale`, all four noise stds multiplied; or one of them by name)
or the control latency (`action_delay_steps`). Every controller of the row runs the same plants
and the same noise (cspr_gym.evaluation.scoreboard); each is compared with the row's best
classical controller (lowest RMS position error) by the paired bootstrap over plants.
"""

from __future__ import annotations

import json
import math

import gymnasium as gym

from cspr_gym.core.errors import check_int, check_range, short_repr
from cspr_gym.envs.keywords import defaults, noise_keywords
from cspr_gym.evaluation.scoreboard import (
    FEEDFORWARD,
    POLICY,
    check_workers,
    classical,
    column_color,
    compare,
    held_out_plant_seeds,
    held_out_trajectory_pairs,
    run_controllers,
    summary,
)
from cspr_gym.plant.config import RANDOMIZATION_RANGES, randomization_ranges
from cspr_gym.training.agents import deterministic_policy, load_agent

NOISE_KEYWORDS = noise_keywords()
DEFAULTS = defaults()
LOOP_KEYWORDS = ("kp", "kd", "action_delay_steps", *NOISE_KEYWORDS)  # env keywords a row may set
NOISE_SCALE = "noise_scale"
PARAMETERS = (*RANDOMIZATION_RANGES, *LOOP_KEYWORDS, NOISE_SCALE)
ROW_KEYS = ("rms_position_mm", "rms_orientation_deg", "slack_time_s", "tension_max_N")
MAX_VALUES = 20  # values of one --vary


def parse_vary(texts: list[str] | None) -> list[tuple[str, list]]:
    """[(parameter, [values])] from --vary PARAM=V1,V2,...; each value checked by name."""
    if not texts:
        raise ValueError(f"--vary PARAM=V1,V2,... is required; PARAM one of {list(PARAMETERS)}")
    out, seen = [], set()
    for text in texts:
        if not isinstance(text, str) or "=" not in text:
            raise ValueError(f"--vary must be PARAM=V1,V2,...; got {short_repr(text)}")
        name, _, values = text.partition("=")
        name = name.strip()
        if name not in PARAMETERS:
            raise ValueError(f"--vary: unknown parameter {short_repr(name)}; choose one of {list(PARAMETERS)}")
        if name in seen:
            raise ValueError(f"--vary {name} given twice; put all its values in one --vary {name}=V1,V2,...")
        seen.add(name)
        items = [v.strip() for v in values.split(",")]
        if not all(items) or len(items) > MAX_VALUES:
            raise ValueError(f"--vary {name}: 1 to {MAX_VALUES} comma-separated values; got {short_repr(values)}")
        out.append((name, [_value(name, v) for v in items]))
    return out


def _number(where: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{where} must be a number; got {short_repr(text)}") from None
    return check_range(where, v)


def _value(name: str, text: str):
    where = f"--vary {name} value"
    if name in RANDOMIZATION_RANGES:
        if ":" in text:  # a range, low:high
            lo, _, hi = text.partition(":")
            value = [_number(f"{where} low", lo), _number(f"{where} high", hi)]
        else:  # a scale of the training range
            value = {"scale": _number(f"{where} (a scale of the training range)", text)}
        try:  # refused by name where it leaves the allowed values
            randomization_ranges({name: value})
        except ValueError as err:
            raise ValueError(f"{where} {short_repr(text)}: {err}") from None
        return value
    if name == "action_delay_steps":
        v = _number(where, text)
        if v != int(v):
            raise ValueError(f"{where} must be a whole number of policy steps; got {short_repr(text)}")
        return int(v)
    return check_range(where, _number(where, text), low=0.0)  # a gain, a noise std or a noise scale


def row_overrides(name: str, value, env_kwargs: dict) -> dict:
    """The env keywords of one row: the agent's env with `name` moved to `value`."""
    if name in RANDOMIZATION_RANGES:
        spec = dict(env_kwargs.get("randomization") or {})
        spec[name] = value
        return {"randomization": spec}
    if name == NOISE_SCALE:
        return {k: value * env_kwargs.get(k, DEFAULTS[k]) for k in NOISE_KEYWORDS}
    return {name: value}


def label(name: str, value) -> str:
    """How a row's value is printed: x0.5 for a scale, 250:350 for a range, else the value."""
    if isinstance(value, dict):
        return f"x{value['scale']:g}"
    if isinstance(value, list):
        return f"{value[0]:g}:{value[1]:g}"
    return f"x{value:g}" if name == NOISE_SCALE else f"{value:g}"


def robustness(agent_dir: str, vary: list[tuple[str, list]], episodes: int = 8, seed: int = 0,
               plant_set: str = "test", env_overrides: dict | None = None, workers: int = 1) -> dict:
    """The rows of the study: the agent's own env first ("nominal"), then one per (parameter,
    value); every controller on the same `episodes` held-out plants and noise in every row.
    workers: processes for each row's episodes (the same report with any number)."""
    check_int("episodes", episodes, low=1, high=1000)
    check_workers(workers)
    seeds = held_out_plant_seeds(episodes, seed, plant_set)
    noise = [1000 * seed + i for i in range(episodes)]
    import torch

    torch.set_num_threads(1)
    model, vecnorm, cfg, meta = load_agent(agent_dir)
    policy = deterministic_policy(model, vecnorm)
    base_kwargs = {**(cfg["zoo"].get("env_kwargs") or {}), **(env_overrides or {})}
    rows = [("nominal", None, {})] + [(name, v, row_overrides(name, v, base_kwargs)) for name, values in vary
                                      for v in values]
    import cspr_gym  # noqa: F401

    for name, value, overrides in rows[1:]:  # every row's env checked before the first episode of any
        try:
            gym.make(cfg["env_id"], **{**base_kwargs, **overrides, "plant_seeds": plant_set}).close()
        except ValueError as e:
            raise ValueError(f"--vary {name}={label(name, value)}: {e}") from None
    out = []
    for name, value, overrides in rows:
        kwargs, trajectories = held_out_trajectory_pairs({**base_kwargs, **overrides, "plant_seeds": plant_set},
                                                         episodes, seed, plant_set)
        env = gym.make(cfg["env_id"], **kwargs).unwrapped
        skipped = {}
        runs, transition_s = run_controllers(cfg["env_id"], kwargs, (FEEDFORWARD, *classical()), seeds, noise,
                                             extra={POLICY: (env, policy)}, trajectory_seeds=trajectories,
                                             skipped=skipped, workers=workers)
        env.close()
        metrics = {n: summary(eps, transition_s) for n, eps in runs.items()}
        best = min((n for n in classical() if n in runs), key=lambda n: metrics[n]["rms_position_mm"])
        out.append({
            "parameter": name, "value": value, "label": "nominal" if value is None else label(name, value),
            "env_overrides": overrides, "best_classical": best, "skipped_controllers": skipped,
            "controllers": {n: {k: metrics[n][k] for k in (*ROW_KEYS, "terminated_episodes")} for n in runs},
            "vs_best_classical": {n: compare(runs[n], runs[best], seed) for n in runs if n != best},
        })
    return {"agent": str(agent_dir), "env_id": cfg["env_id"], "plant_set": plant_set, "plant_seeds": seeds,
            "episodes": episodes, "env_overrides": dict(env_overrides or {}),
            "trajectory_seeds": held_out_trajectory_pairs(base_kwargs, episodes, seed, plant_set)[1],
            "base_controller": base_kwargs.get("base_controller", FEEDFORWARD), "rows": out,
            "agent_num_timesteps": meta.get("num_timesteps")}


def verdict(row: dict, name: str = POLICY) -> str:
    """'ahead', 'behind' or 'level' of the row's best classical controller, by the 95% CI."""
    if name == row["best_classical"]:
        return "best"
    c = row["vs_best_classical"][name]
    ci = c["ratio_rms_position_ci95"]
    if ci is None:
        return "ahead" if c["ratio_rms_position"] < 1 else "behind"
    return "ahead" if ci[1] < 1 else "behind" if ci[0] > 1 else "level"


def format_robustness(report: dict) -> str:
    """One line per row: each controller's RMS position [mm] / orientation [deg] / slack [s] /
    max tension [N], the policy's ratio to the best classical controller with its CI."""
    names = list(report["rows"][0]["controllers"])
    head = ["parameter", "value"] + [f"{n} pos/ori/slack/Tmax" for n in names] + ["policy / best classical"]
    lines = [head]
    for row in report["rows"]:
        cells = [row["parameter"], row["label"]]
        for n in names:
            m = row["controllers"][n]
            cells.append(f"{m['rms_position_mm']:.2f}/{m['rms_orientation_deg']:.2f}/{m['slack_time_s']:.2f}/"
                         f"{m['tension_max_N']:.2f}")
        c = row["vs_best_classical"].get(POLICY)
        ci = c and c["ratio_rms_position_ci95"]
        cells.append("policy is best classical?" if c is None else
                     f"{c['ratio_rms_position']:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")
                     + f" vs {row['best_classical']}: {verdict(row)}")
        lines.append(cells)
    w = [max(len(r[i]) for r in lines) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w[i]) for i, c in enumerate(r)).rstrip() for r in lines)


def plot_robustness(report: dict, path: str) -> None:
    """Each metric against each varied parameter, a line per controller; the nominal row dashed."""
    from matplotlib.figure import Figure

    from cspr_gym.plotting import save_figure

    params = []
    for row in report["rows"][1:]:
        if row["parameter"] not in params:
            params.append(row["parameter"])
    if not params:
        raise ValueError("the report has no varied parameter to plot")
    names = list(report["rows"][0]["controllers"])
    fig = Figure(figsize=(3.2 * len(ROW_KEYS), 2.6 * len(params)))
    axes = fig.subplots(len(params), len(ROW_KEYS), squeeze=False)
    nominal = report["rows"][0]["controllers"]
    for i, p in enumerate(params):
        rows = [r for r in report["rows"][1:] if r["parameter"] == p]
        x = list(range(len(rows)))
        for j, key in enumerate(ROW_KEYS):
            ax = axes[i][j]
            for n in names:
                ax.plot(x, [r["controllers"][n][key] for r in rows], "o-", color=column_color(n), lw=1, ms=3, label=n)
                ax.axhline(nominal[n][key], color=column_color(n), lw=0.6, ls="--")
            ax.set_xticks(x, [r["label"] for r in rows], fontsize=7)
            ax.set_title(f"{key} vs {p}", fontsize=8)
    axes[0][0].legend(fontsize=6)
    fig.suptitle(f"{report['env_id']}: {report['episodes']} {report['plant_set']} plants per point "
                 "(dashed: the agent's own plants)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.25 / len(params)))
    save_figure(fig, path)


def write_json(report: dict, path: str) -> None:
    """The report as JSON, atomically (NaN-free: every figure is a finite number or null)."""
    from cspr_gym.core.atomic import atomic_write

    def plain(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: plain(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        return x

    atomic_write(path, lambda f: json.dump(plain(report), f, indent=2))
