"""What a fresh process pays before its env runs at speed: import, make, the first reset and
the first step (numba compiles there), against a later reset and step, then the first and a
later step of a batched env of 2 copies (its compiled call over the copies and the typed List
of their arguments: cspr_gym.envs.vector); three fresh processes
in a row, with a numba cache folder of their own that starts empty (made here, removed after):
the first process compiles every kernel, the second and third show what numba's on-disk cache
saves (every kernel is cached, the drive loop too: cspr_gym/plant/drive_loop.py).

    python benchmarks/bench_first_step.py [--env-id ID]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import gymnasium as gym
import numpy as np
import cspr_gym
t1 = time.perf_counter()
env = gym.make(sys.argv[1])
t2 = time.perf_counter()
env.reset(seed=0)
t3 = time.perf_counter()
zero = np.zeros(6, np.float32)
env.step(zero)
t4 = time.perf_counter()
env.reset(seed=1)
t5 = time.perf_counter()
env.step(zero)
t6 = time.perf_counter()
venv = gym.make_vec(sys.argv[1], num_envs=2, vectorization_mode="vector_entry_point")
venv.reset(seed=0)
t7 = time.perf_counter()
venv.step(np.zeros((2, 6), np.float32))  # the batch's compiled call and its typed List of arguments
t8 = time.perf_counter()
venv.step(np.zeros((2, 6), np.float32))
t9 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "make": t2 - t1, "first_reset": t3 - t2, "first_step": t4 - t3,
                  "later_reset": t5 - t4, "later_step": t6 - t5, "batch_first": t8 - t7, "batch_later": t9 - t8}))
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-id", default="cspr_gym/Ellipse-v0")
    args = ap.parse_args()
    print(f"{args.env_id}: three fresh processes in a row, seconds (a numba cache empty before the first)")
    print(f"{'process':>8} {'import':>8} {'make':>8} {'1st reset':>10} {'1st step':>9} {'reset':>8} {'step':>9}"
          f" {'batched env 1st step':>21} {'step':>9}")
    with tempfile.TemporaryDirectory(prefix="cspr-numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        runs = [subprocess.run([sys.executable, "-c", CHILD, args.env_id], capture_output=True, text=True,
                               check=True, env=env) for _ in range(3)]
    for i, out in enumerate(runs):
        t = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{i + 1:>8} {t['import']:8.2f} {t['make']:8.2f} {t['first_reset']:10.2f} {t['first_step']:9.2f} "
              f"{t['later_reset']:8.3f} {t['later_step']:9.5f} {t['batch_first']:21.2f} {t['batch_later']:9.5f}")


if __name__ == "__main__":
    main()
