"""Where the classical controllers' extra slack comes from (README, "Classical controllers").

On the first 8 training plants, every drive step at which a cable is slack is counted, with
whether the correction applied at that step was paying that cable out, and the analytic
feedforward tension it would have carried.

    python docs/slack_analysis.py [--env-id cspr_gym/Ellipse-v0] [--plants 8]
"""

import argparse

import gymnasium as gym
import numpy as np

import cspr_gym  # noqa: F401
from cspr_gym.evaluation.scoreboard import classical_policy
from cspr_gym.evaluation.tuning import training_plants


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-id", default="cspr_gym/Ellipse-v0")
    ap.add_argument("--plants", type=int, default=8)
    args = ap.parse_args()
    env = gym.make(args.env_id).unwrapped
    for name in ("feedforward", "task_pi", "repetitive"):
        slack_steps, paying_out, ff_at_slack, by_cable = 0, 0, [], np.zeros(6, int)
        for i, seed in enumerate(training_plants(args.plants)):
            policy = (lambda obs: np.zeros(6, np.float32)) if name == "feedforward" else classical_policy(name, env)
            obs, _ = env.reset(seed=i, options={"plant_seed": seed})
            if hasattr(policy, "reset"):
                policy.reset()
            done, k = False, 0
            while not done:
                obs, _, term, trunc, _ = env.step(policy(obs))
                done = term or trunc
                drives = env.last_drive_steps()  # the drive steps' tensions and the length correction they were given
                last = {"tension": drives["tension_N"], "dl": drives["length_offset_m"]}
                i0 = k * env.drive_steps
                ff = env.setpoints.ff[i0:i0 + env.drive_steps]
                for step, cable in zip(*np.nonzero(last["tension"] <= 0.0)):
                    slack_steps += 1
                    by_cable[cable] += 1
                    paying_out += int(last["dl"][step, cable] > 0)
                    ff_at_slack.append(ff[step, cable])
                k += 1
        ff_at_slack = np.array(ff_at_slack)
        print(f"{name:>11}: {slack_steps} slack cable-drive-steps (by cable {by_cable.tolist()}), "
              f"{100 * paying_out / max(slack_steps, 1):.0f}% while the correction paid that cable out, "
              f"feedforward tension there: median {np.median(ff_at_slack) if slack_steps else float('nan'):.3f} N")


if __name__ == "__main__":
    main()
