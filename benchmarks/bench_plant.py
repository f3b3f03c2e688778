"""Raw mj_step rate of the realistic model beside the stepping rate through the plant API
(one control step = n_substeps of physics plus the drives' PD, drum, pulley and cable updates,
compiled), in the same run: the three are timed in alternation, in rounds of 0.5 simulated
seconds each, and each ratio is the median of the rounds' ratios (the load of a shared machine
changes within seconds).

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

    chunk = int(round(0.5 / plant.control_dt))
    rounds = []
    ks = range(chunk)  # each round: the first 0.5 s of the reference, from its start
    for _ in range(n // chunk):
        reset_plant_to_reference(plant, table, cfg.nominal_EA)
        plant.step(table.tension_ff[ks[0]])  # sets the drum commands and cable elastics once
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=chunk * sub)
        t_raw = time.perf_counter() - t0
        reset_plant_to_reference(plant, table, cfg.nominal_EA)
        t0 = time.perf_counter()
        for k in ks:
            plant.step(table.tension_ff[k])
        t_api = time.perf_counter() - t0
        reset_plant_to_reference(plant, table, cfg.nominal_EA)
        sl = slice(ks[0], ks[-1] + 1)
        t0 = time.perf_counter()
        plant.servo(sp.ff[sl], sp.length[sl], sp.rate[sl], sp.kp, sp.kd)
        t_servo = time.perf_counter() - t0
        assert np.all(np.isfinite(plant.position))
        rounds.append((chunk * sub / t_raw, chunk / t_api, chunk / t_servo))
    raw, api, closed = (float(np.median(x)) for x in zip(*rounds))
    r_api = float(np.median([a * sub / w for w, a, _ in rounds]))
    r_servo = float(np.median([c * sub / w for w, _, c in rounds]))

    print(f"realistic model, timestep {m.opt.timestep * 1e3:g} ms, {sub} substeps per "
          f"{plant.control_dt * 1e3:g} ms control step, one core")
    print(f"raw mj_step (nstep)             : {raw:10,.0f} physics steps/s")
    print(f"plant.step, one call per step   : {api:10,.0f} control steps/s = {api * sub:10,.0f} physics "
          f"steps/s, ratio to raw {r_api:.2f}")
    print(f"plant.servo, baseline set-points: {closed:10,.0f} control steps/s = {closed * sub:10,.0f} physics "
          f"steps/s, ratio to raw {r_servo:.2f}, {closed * plant.control_dt:.0f}x real time")
    print(f"(medians of {len(rounds)} rounds of {chunk} control steps; each the first 0.5 s of the reference)")


if __name__ == "__main__":
    main()
