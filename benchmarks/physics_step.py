"""The physics step, chosen by measurement: every controller at several MuJoCo timesteps on the
same validation plants and noise, against the finest step as the reference.

For each motion (the shipped agents' envs) and each physics_dt: the feedforward baseline, the
task-space PI, the repetitive controller and the shipped policy on N validation plants; per
plant the RMS position error, the slack time and the tension extremes, and their differences
from the reference step; then the ideal plant (the paper's bounds: baseline within 1 mm RMS)
and the stiff-cable plant (elasticity off, EA 2e4 N) for stability. Prints a table per motion
and writes JSON.

    python benchmarks/physics_step.py [--plants 20] [--dts 0.00025,0.0005,0.001,0.002] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import gymnasium as gym
import numpy as np

import cspr_gym  # noqa: F401
from cspr_gym.core.atomic import atomic_write
from cspr_gym.core.outputs import check_output_file, json_with
from cspr_gym.evaluation.scoreboard import held_out_plant_seeds, run_controllers, run_episode
from cspr_gym.training.agents import deterministic_policy, load_agent, shipped_agent_dir

CONTROLLERS = ("feedforward", "task_pi", "repetitive")


def _episode_figures(ep: dict) -> dict:
    err = np.asarray(ep["position_error_mm"])
    return {"rms_position_mm": math.sqrt(float(np.mean(err ** 2))), "slack_time_s": float(np.sum(ep["slack_time_s"])),
            "tension_min_N": float(np.min(ep["tension_min_N"])), "tension_max_N": float(np.max(ep["tension_max_N"])),
            "terminated": ep["termination_reason"]}


def run_motion(agent: str, dt: float, seeds: list[int]) -> dict:
    """Per controller, per plant: the figures of one episode at physics step dt."""
    import torch

    torch.set_num_threads(1)
    model, stats, cfg, _ = load_agent(shipped_agent_dir(agent))
    kwargs = {**(cfg["zoo"].get("env_kwargs") or {}), "plant_seeds": "validation", "physics_dt": dt}
    noise = list(range(len(seeds)))
    env = gym.make(cfg["env_id"], **kwargs).unwrapped
    runs, _ = run_controllers(cfg["env_id"], kwargs, CONTROLLERS, seeds, noise,
                              extra={"policy": (env, deterministic_policy(model, stats))})
    env.close()
    out = {name: [_episode_figures(ep) for ep in eps] for name, eps in runs.items()}
    zero = np.zeros(6, np.float32)
    for condition, extra in (("ideal", {"fidelity": "ideal", "randomize": False}),
                             ("stiff_cable", {"elasticity": False})):
        ekw = {k: v for k, v in kwargs.items() if k not in ("base_controller", "base_controller_kwargs")}
        ekw.update(extra)
        if condition == "ideal":
            ekw.pop("plant_seeds")
        e = gym.make(cfg["env_id"], **ekw).unwrapped
        out[condition] = [_episode_figures(run_episode(e, lambda obs: zero, None if condition == "ideal" else s, n))
                          for s, n in (zip(seeds[:1], noise[:1]) if condition == "ideal" else zip(seeds, noise))]
        e.close()
    return out


def compare(result: dict, ref: dict) -> dict:
    """Per controller: the largest and median per-plant relative change of RMS position error
    against the reference step, slack time and tension extremes' largest differences."""
    rows = {}
    for name, eps in result.items():
        r = np.array([e["rms_position_mm"] for e in eps])
        r0 = np.array([e["rms_position_mm"] for e in ref[name]])
        rel = np.abs(r / r0 - 1.0)
        rows[name] = {
            "rms_position_mm": float(np.sqrt(np.mean(r ** 2))),
            "max_rel_rms_change": float(rel.max()), "median_rel_rms_change": float(np.median(rel)),
            "max_slack_change_s": float(max(abs(a["slack_time_s"] - b["slack_time_s"])
                                            for a, b in zip(eps, ref[name]))),
            "max_tension_min_change_N": float(max(abs(a["tension_min_N"] - b["tension_min_N"])
                                                  for a, b in zip(eps, ref[name]))),
            "max_tension_max_change_N": float(max(abs(a["tension_max_N"] - b["tension_max_N"])
                                                  for a, b in zip(eps, ref[name]))),
            "terminated": sum(e["terminated"] is not None for e in eps),
        }
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--plants", type=int, default=20, help="validation plants (default 20)")
    ap.add_argument("--dts", default="0.00025,0.0005,0.001,0.002", help="physics steps [s]; the first is the "
                    "reference")
    ap.add_argument("--agents", default="ellipse,combined")
    ap.add_argument("--json", help="write every figure here")
    args = ap.parse_args()
    if args.json:  # the writing rule: a new file or this study's own record, checked before the hours of runs
        try:
            check_output_file(args.json, "--json", own=lambda p: json_with(p, ("plants", "dts", "motions")),
                              suffixes=(".json",))
        except (OSError, ValueError) as e:
            ap.error(str(e))
    dts = [float(x) for x in args.dts.split(",")]
    seeds = held_out_plant_seeds(args.plants, 0, "validation")
    record = {"plants": seeds, "dts": dts, "motions": {}}
    for agent in args.agents.split(","):
        results, seconds = {}, {}
        for dt in dts:
            t0 = time.perf_counter()
            results[dt] = run_motion(agent, dt, seeds)
            seconds[dt] = time.perf_counter() - t0
        ref = results[dts[0]]
        print(f"\n{agent}: {args.plants} validation plants, reference physics_dt {dts[0] * 1e3:g} ms "
              "(relative change of each plant's RMS position error; largest differences of slack and tensions)")
        print(f"{'dt_ms':>6} {'controller':>12} {'rms_mm':>8} {'max_rel':>8} {'med_rel':>8} {'d_slack_s':>9} "
              f"{'d_Tmin_N':>9} {'d_Tmax_N':>9} {'term':>5} {'s/run':>6}")
        record["motions"][agent] = {}
        for dt in dts:
            rows = compare(results[dt], ref)
            record["motions"][agent][str(dt)] = {"rows": rows, "seconds": seconds[dt], "episodes": results[dt]}
            for name, row in rows.items():
                print(f"{dt * 1e3:>6g} {name:>12} {row['rms_position_mm']:>8.4g} {row['max_rel_rms_change']:>8.2%} "
                      f"{row['median_rel_rms_change']:>8.2%} {row['max_slack_change_s']:>9.3g} "
                      f"{row['max_tension_min_change_N']:>9.3g} {row['max_tension_max_change_N']:>9.3g} "
                      f"{row['terminated']:>5d} {seconds[dt]:>6.0f}")
    if args.json:
        atomic_write(args.json, lambda f: json.dump(record, f, indent=1))


if __name__ == "__main__":
    main()
