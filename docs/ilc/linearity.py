"""How linear is the error's response to a change of the ILC table? (docs/ilc.md, "Learning laws")

On one training plant with the same observation noise, the tuned task-space PI runs with no
table, with a smooth random table d, with 2d and with -d. A linear response would give
e(2d) - e(0) = 2 (e(d) - e(0)) and e(-d) - e(0) = -(e(d) - e(0)); the script prints how far
from that the responses are (relative norms), and the same response on a second plant
(how much it differs from plant to plant), for each RMS amplitude of d.

    python docs/ilc/linearity.py [--trajectory combined] [--amplitudes-mm 0.2,0.5,2]
"""

import argparse
import sys

import numpy as np

import cspr_gym  # noqa: F401
from cspr_gym import env_id
from cspr_gym.control.controllers import default_gains
from cspr_gym.control.ilc import _smooth
from cspr_gym.envs.tracking import PLANT_SEED_SETS
from cspr_gym.training import ilc as learner


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trajectory", default="combined")
    ap.add_argument("--amplitudes-mm", default="0.2,0.5,2")
    ap.add_argument("--smoothing", type=float, default=6.0, help="sigma of d's smoothing [steps]")
    a = ap.parse_args(argv)
    learner._init_worker(env_id(a.trajectory), {}, default_gains("task_pi", a.trajectory))
    steps = learner._WORKER["env"].n_steps
    lo, _ = PLANT_SEED_SETS["train"]
    p1, p2 = lo + 5, lo + 7

    def errors(table, plant):
        return learner._episode((table, plant, 1))["errors"]

    zero = np.zeros((steps, 6))
    e0, f0 = errors(zero, p1), errors(zero, p2)
    rng = np.random.default_rng(0)
    print(f"{a.trajectory}: training plants {p1} and {p2}; relative norms of the departures from a linear response")
    for amp in (float(x) for x in a.amplitudes_mm.split(",")):
        d = _smooth(rng.normal(size=(steps, 6)), a.smoothing)
        d *= amp / 1000.0 / d.std()
        r1 = errors(d, p1) - e0
        r2 = errors(2 * d, p1) - e0
        rm = errors(-d, p1) - e0
        other = errors(d, p2) - f0
        n = np.linalg.norm(r1)
        print(f"  d {amp:g} mm RMS: |r(2d) - 2 r(d)| / |2 r(d)| = {np.linalg.norm(r2 - 2 * r1) / (2 * n):.3f}, "
              f"|r(-d) + r(d)| / |r(d)| = {np.linalg.norm(rm + r1) / n:.3f}, other plant |r'(d) - r(d)| / |r(d)| = "
              f"{np.linalg.norm(other - r1) / n:.3f}, |r(d)| / |d| = {n / np.linalg.norm(d):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
