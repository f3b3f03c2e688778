"""Raw mj_step rate of the realistic model beside the stepping rate through the plant API
(one control step = n_substeps of physics plus the drives' PD, drum, pulley and cable updates,
compiled), in the same run.

    python benchmarks/bench_plant.py [--seconds S]
"""

import argparse
import os
import time

import mujoco
import numpy as np

from cspr_gym.control.baseline import baseline_setpoints, reference_table
from cspr_gym.control.rollout import reset_plant_to_reference
from cspr_gym.core.trajectories import Combined, TransitionFromRest
from cspr_gym.plant.config import PlantConfig
from cspr_gym.plant.plant import CablePlant


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per measurement")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    ref = TransitionFromRest(Combined())
    cfg = PlantConfig()
    plant = CablePlant(config=cfg)
    n = int(round(args.seconds / plant.control_dt))
    table = reference_table(ref, plant.control_dt, n)
    sp = baseline_setpoints(table, cfg.nominal_EA, cfg.nominal_drum_mass)
    m, d = plant.model, plant.data
    sub = plant.n_substeps

    reset_plant_to_reference(plant, table, cfg.nominal_EA)
    plant.step(table.tension_ff[0])  # sets the drum commands and cable elastics once
    t0 = time.perf_counter()
    mujoco.mj_step(m, d, nstep=n * sub)
    raw = n * sub / (time.perf_counter() - t0)

    reset_plant_to_reference(plant, table, cfg.nominal_EA)
    t0 = time.perf_counter()
    for k in range(n):
        plant.step(table.tension_ff[k])
    api = n / (time.perf_counter() - t0)

    reset_plant_to_reference(plant, table, cfg.nominal_EA)
    t0 = time.perf_counter()
    plant.servo(sp.ff, sp.length, sp.rate, sp.kp, sp.kd)
    closed = n / (time.perf_counter() - t0)
    assert np.all(np.isfinite(plant.position))

    print(f"realistic model, timestep {m.opt.timestep * 1e3:g} ms, {sub} substeps per "
          f"{plant.control_dt * 1e3:g} ms control step, one core")
    print(f"raw mj_step (nstep)             : {raw:10,.0f} physics steps/s")
    print(f"plant.step, one call per step   : {api:10,.0f} control steps/s = {api * sub:10,.0f} physics "
          f"steps/s, ratio to raw {api * sub / raw:.2f}")
    print(f"plant.servo, baseline set-points: {closed:10,.0f} control steps/s = {closed * sub:10,.0f} physics "
          f"steps/s, ratio to raw {closed * sub / raw:.2f}, {closed * plant.control_dt:.0f}x real time")


if __name__ == "__main__":
    main()
