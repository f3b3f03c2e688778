"""Where a residual's margin over a controller comes from, plant by plant (issue 30): from an
agent's report.json (`cspr evaluate AGENT --write-report`), the per-plant ratio of the policy's
RMS position error to the controller's (`--against`, the ILC by default), its spread, how it
goes with the controller's own error on that plant, and with each randomised plant parameter
(each plant's parameter averaged over its six cables; Spearman's rank correlation over the
plants, with its two-sided p-value).

    python docs/levers/ilc_base/per_plant.py agents/combined_ilc [--against ilc]
"""

import argparse
import pathlib
import sys

import gymnasium as gym
import numpy as np
from scipy import stats

import cspr_gym  # noqa: F401
from cspr_gym.core.files import read_json
from cspr_gym.plant.config import randomize
from cspr_gym.training.agents import load_agent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("agent")
    ap.add_argument("--against", default="ilc")
    args = ap.parse_args(argv)
    folder = pathlib.Path(args.agent)
    report = read_json(folder / "report.json", "the agent's report (cspr evaluate AGENT --write-report)")
    runs = report["controllers"]
    if args.against not in runs or "policy" not in runs:
        ap.error(f"--against {args.against!r}: the report holds {sorted(runs)}")
    pol = np.asarray(runs["policy"]["per_episode_rms_position_mm"])
    ref = np.asarray(runs[args.against]["per_episode_rms_position_mm"])
    ratio = pol / ref
    seeds = report["plant_seeds"]
    q = np.quantile(ratio, [0.0, 0.25, 0.5, 0.75, 1.0])
    print(f"{folder}: policy / {args.against} RMS position per plant on {len(ratio)} {report['plant_set']} plants "
          f"(seeds {seeds[0]}..{seeds[-1]}): min {q[0]:.3f}, quartiles {q[1]:.3f} / {q[2]:.3f} / {q[3]:.3f}, "
          f"max {q[4]:.3f}; below 1 on {np.mean(ratio < 1):.0%}, below 0.7 on {np.mean(ratio < 0.7):.0%}")
    rho, p = stats.spearmanr(ref, ratio)
    print(f"against {args.against}'s own RMS on the plant ({ref.min():.2f}..{ref.max():.2f} mm): "
          f"Spearman {rho:+.2f} (p {p:.2g})")
    _, _, cfg, _ = load_agent(folder)
    env = gym.make(cfg["env_id"], **(cfg["zoo"].get("env_kwargs") or {})).unwrapped
    plants = [randomize(env.base_config, int(s), env.ranges) for s in seeds]
    env.close()
    rows = []
    for name in env.ranges:
        lo, hi = env.ranges[name]
        if lo == hi:
            continue
        x = np.array([np.mean(getattr(c, name)) for c in plants])
        rho, p = stats.spearmanr(x, ratio)
        rows.append((abs(rho), name, rho, p))
    print("against each randomised parameter (the mean of its six cables), strongest first:")
    for _, name, rho, p in sorted(rows, reverse=True):
        print(f"  {name:20s} Spearman {rho:+.2f} (p {p:.2g})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
