"""What each learner costs in trials of the robot (docs/ilc.md, "Trials"): validation RMS position
error against training episodes for every shipped ILC table (its learning curve, as `cspr
learn-ilc` recorded it) and every shipped PPO agent (its learning_curve.csv; env steps turned
into episodes by the episode's length; a residual on the ILC base counts the trials its base's
table was learned from too, so its curve starts where the table's ends). Writes docs/ilc/trials.md
and docs/ilc/trials.png.

    python docs/ilc/trials.py

The curves' plants: the ILC's first validation plants (the same at every point), the PPO
agent's validation episodes (its eval_episodes plants, drawn from the validation set by its
callback's seed). The figure every method is finally judged by is `cspr evaluate`'s, on the
same 50 test plants (docs/ilc.md's scoreboard).
"""

import csv
import json
import pathlib
import sys

import gymnasium as gym
import yaml

import cspr_gym  # noqa: F401
from cspr_gym.control.ilc import SHIPPED, read_table

ROOT = pathlib.Path(__file__).resolve().parents[2]
AGENTS = ("ellipse", "combined", "ellipse_ilc", "combined_ilc")  # the last two: residuals on the ILC base


def ilc_curves() -> dict:
    out = {}
    for path in sorted(SHIPPED.glob("*.json")):
        rec = read_table(path)["record"]  # checked as any table is
        pts = [(r["training_episodes"], r["validation"]["rms_position_mm"]) for r in rec["curve"] if "validation" in r]
        out[f"ilc {path.stem}"] = {"env_id": rec["env_id"], "points": pts, "wall_time_s": rec["wall_time_s"],
                                   "plants": len(rec["validation_plants"])}
    return out


def ppo_curves(tables: dict) -> dict:
    """Each shipped agent's validation curve against training episodes; `tables`: the ILC
    curves, whose last point is the trials a residual on the ILC base stands on."""
    base_trials = {c["env_id"]: c["points"][-1][0] for c in tables.values()}
    out = {}
    for name in AGENTS:
        folder = ROOT / "agents" / name
        meta = json.loads((folder / "agent.json").read_text())
        cfg = yaml.safe_load((folder / "config.yaml").read_text())
        cfg_env = next(k for k in cfg if k != "cspr")
        kwargs = cfg[cfg_env].get("env_kwargs") or {}
        steps = gym.make(cfg_env, **kwargs).unwrapped.n_steps
        with open(folder / "learning_curve.csv") as f:
            rows = list(csv.DictReader(f))
        base = kwargs.get("base_controller", "feedforward")
        before = base_trials[cfg_env] if base == "ilc" else 0  # the table under it was learned first
        pts = [(before + int(r["timesteps"]) / steps, float(r["validation_rms_position_mm"])) for r in rows]
        out[f"PPO agents/{name}"] = {"env_id": cfg_env, "points": pts, "wall_time_s": meta.get("wall_time_s"),
                                     "plants": None, "base": base}
    return out


def main() -> int:
    tables = ilc_curves()
    curves = {**tables, **ppo_curves(tables)}
    lines = ["| learner | env | training episodes to its last point | validation RMS [mm]: first point -> last "
             "| best point (episodes) | wall time [s] |", "|---|---|---|---|---|---|"]
    for name, c in curves.items():
        pts = c["points"]
        best = min(pts, key=lambda p: p[1])
        wall = "" if c["wall_time_s"] is None else f"{c['wall_time_s']:.0f}"
        lines.append(f"| {name} | {c['env_id']} | {pts[-1][0]:,.0f} | {pts[0][1]:.3f} -> {pts[-1][1]:.3f} | "
                     f"{best[1]:.3f} ({best[0]:,.0f}) | {wall} |")
    (ROOT / "docs" / "ilc" / "trials.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4))
    ax = fig.subplots()
    for name, c in curves.items():
        x, y = zip(*[(max(e, 1), r) for e, r in c["points"]])
        ax.plot(x, y, "o-" if name.startswith("ilc") else "-", ms=3, lw=1, label=f"{name} ({c['env_id'][9:]})")
    ax.set_xscale("log")
    ax.set_xlabel("training episodes (trials of the robot; 0 plotted at 1)")
    ax.set_ylabel("validation RMS position [mm]")
    ax.set_title("What each learner costs in trials")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / "ilc" / "trials.png", dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main())
