"""Long runs: does a learning controller stay stable over many periods? (docs/ilc.md, "Long runs")

Every controller on the same validation plants and noise over `--periods` periods (the ILC
plays its table's last period again for each period past the three it was learned on): the
task-space PI, the repetitive controller with its tuned gains (its 3-bin spread), the same with
a Gaussian Q filter of `--smoothing` bins (`RepetitiveControl(smoothing=...)`), and the ILC. It
prints each one's RMS position error over the whole episode and over its last period, its
largest error, slack, and how many episodes ended early (diverged or slack).

    python docs/ilc/long_run.py [--trajectory combined] [--periods 20] [--plants 6] [--smoothing 6]
                                [--variant gain=0.1,lead_steps=3,forget=1,smoothing=6 ...]
"""

import argparse
import math
import sys

import gymnasium as gym
import numpy as np

import cspr_gym  # noqa: F401
from cspr_gym import env_id
from cspr_gym.control.controllers import default_gains, make_controller
from cspr_gym.evaluation.scoreboard import held_out_plant_seeds, run_controllers, summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trajectory", default="combined")
    ap.add_argument("--periods", type=int, default=20)
    ap.add_argument("--plants", type=int, default=6)
    ap.add_argument("--smoothing", type=float, default=6.0)
    ap.add_argument("--variant", action="append", default=[], metavar="K=V,K=V",
                    help="another repetitive controller: gains over the tuned ones, e.g. gain=0.1,smoothing=6")
    a = ap.parse_args(argv)
    if not 1 <= a.periods <= 100:
        raise SystemExit(f"--periods must be in [1, 100]; got {a.periods}")
    eid = env_id(a.trajectory)
    kwargs = {"periods": a.periods, "plant_seeds": "validation"}
    env = gym.make(eid, **kwargs).unwrapped
    gains = default_gains("repetitive", env.reference.trajectory.name)
    smoothed = make_controller("repetitive", env.control_context(), **{**gains, "smoothing": a.smoothing})
    seeds = held_out_plant_seeds(a.plants, 0, "validation")
    extra = {f"repetitive_Q{a.smoothing:g}": (env, smoothed)}
    for text in a.variant:
        over = {k: (int(v) if k == "lead_steps" else float(v)) for k, v in (x.split("=") for x in text.split(","))}
        extra["rep_" + text.replace("=", "").replace(",", "_")] = (
            env, make_controller("repetitive", env.control_context(), **{**gains, **over}))
    runs, transition_s = run_controllers(eid, kwargs, ["feedforward", "task_pi", "repetitive", "ilc"], seeds,
                                         list(range(a.plants)), extra=extra)
    period = env.reference.trajectory.period
    end = env.n_steps * env.dt
    print(f"{eid}, {a.periods} periods ({end:.1f} s), validation plants {seeds[0]}..{seeds[-1]}; repetitive gains "
          f"{gains}")
    print(f"{'controller':>34} {'RMS [mm]':>9} {'last period RMS':>16} {'max [mm]':>9} {'slack [s]':>10} "
          f"{'ended early':>12}")
    for name, eps in runs.items():
        m = summary(eps, transition_s)
        last = [e["position_error_mm"][e["t"] > end - period + 1e-9] for e in eps]
        last_rms = math.sqrt(np.mean(np.concatenate(last) ** 2)) if all(len(x) for x in last) else float("nan")
        print(f"{name:>34} {m['rms_position_mm']:9.3f} {last_rms:16.3f} {m['max_position_mm']:9.2f} "
              f"{m['slack_time_s']:10.2f} {m['terminated_episodes']:12d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
