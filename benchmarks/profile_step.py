"""Where one env step's time goes: the compiled drive loop (`CablePlant.drive`, numba
with the GIL released) against the rest of the step, what runs under the GIL: the step's Python and
its small compiled kernels (observation, reward, base controller). A copy of the batched env holds
the GIL for that rest less the action check and the info dict of step(), which the batched env
makes once per batch. One env on one core, three episodes per base controller, each episode's
figures printed, with the speed-up Amdahl's law allows two threads when that rest is serial.

    python benchmarks/profile_step.py [--bases feedforward,task_pi,repetitive]
"""

import argparse
import time

import gymnasium as gym
import numpy as np

import cspr_gym  # noqa: F401  (registers the ids)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-id", default="cspr_gym/Ellipse-v0")
    ap.add_argument("--bases", default="feedforward,task_pi,repetitive")
    ap.add_argument("--episodes", type=int, default=3)
    args = ap.parse_args()
    zero = np.zeros(6, np.float32)
    for base in args.bases.split(","):
        env = gym.make(args.env_id, base_controller=base).unwrapped
        env.reset(seed=0)
        env.step(zero)  # compile outside the timing
        servo = env.plant.drive
        spent = [0.0]

        def timed(*a, servo=servo, spent=spent, **k):
            t0 = time.perf_counter()
            out = servo(*a, **k)
            spent[0] += time.perf_counter() - t0
            return out

        env.plant.drive = timed
        for ep in range(args.episodes):
            env.reset(seed=ep)
            spent[0], n, done = 0.0, 0, False
            t0 = time.perf_counter()
            while not done:
                _, _, term, trunc, _ = env.step(zero)
                done, n = term or trunc, n + 1
            total = time.perf_counter() - t0
            serial = (total - spent[0]) / total
            print(f"{base:>12}: {total / n * 1e6:5.0f} us per step; drive loop {spent[0] / n * 1e6:4.0f} us "
                  f"({spent[0] / total:.0%}), the rest (Python under the GIL) {(total - spent[0]) / n * 1e6:4.0f} us; "
                  f"Amdahl's cap on 2 threads with that rest serial {1 / (serial + (1 - serial) / 2):.2f}x", flush=True)
        env.close()


if __name__ == "__main__":
    main()
