"""What a copy of the batched env holds in memory, measured, beside what its check counts before
the copies are made (cspr_gym.envs.vector.copy_bytes: the reference tables, MuJoCo's model and
data; before 2026-12-22 it counted the tables only). Each case runs in a fresh process:
resident memory (Linux /proc/self/statm) before and after a batched env of --copies copies is
made, reset and stepped, per copy.

    python benchmarks/bench_memory.py [--copies 16]
"""

import argparse
import json
import subprocess
import sys

from cspr_gym.envs.vector import TABLE_ROW_BYTES

CASES = (("cspr_gym/Ellipse-v0", {"periods": 1}), ("cspr_gym/Ellipse-v0", {}),
         ("cspr_gym/Combined-v1", {"base_controller": "task_pi"}), ("cspr_gym/Ellipse-v0", {"periods": 10}))

CHILD = r"""
import json, sys, warnings
import numpy as np, gymnasium as gym
import cspr_gym
from cspr_gym.envs.vector import copy_bytes
warnings.filterwarnings("ignore")

def resident():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096

env_id, kwargs, n = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3])
one = gym.make_vec(env_id, num_envs=1, vectorization_mode="vector_entry_point", **kwargs)  # imports, compiles
one.reset(seed=0); one.step(np.zeros((1, 6)))
before = resident()
envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
envs.reset(seed=1)
for _ in range(3):
    envs.step(np.zeros((n, 6)))
after = resident()
first = envs.unwrapped._copies[0]
print(json.dumps({"rows": len(first.table.t), "counted": copy_bytes(first), "resident": (after - before) / n,
                  "model": first.plant.model.nbuffer, "data": first.plant.data.nbuffer}))
"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--copies", type=int, default=16)
    args = ap.parse_args()
    if not 2 <= args.copies <= 256:
        raise SystemExit(f"--copies must be a whole number in [2, 256]; got {args.copies}")
    print(f"per copy, {args.copies} copies in a fresh process each (MB = 1e6 bytes)")
    print(f"{'env':<22} {'keywords':<28} {'drive steps':>11} {'tables':>7} {'MuJoCo':>7} {'counted':>8} "
          f"{'resident':>9} {'counted/resident':>17} {'tables only/resident':>21}")
    rows = []
    for env_id, kwargs in CASES:
        out = subprocess.run([sys.executable, "-c", CHILD, env_id, json.dumps(kwargs), str(args.copies)],
                             capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        tables, mujoco_bytes = r["counted"]
        counted = tables + mujoco_bytes
        print(f"{env_id.split('/')[1]:<22} {json.dumps(kwargs):<28} {r['rows']:>11,} {tables / 1e6:>7.2f} "
              f"{mujoco_bytes / 1e6:>7.2f} {counted / 1e6:>8.2f} {r['resident'] / 1e6:>9.2f} "
              f"{counted / r['resident']:>17.2f} {tables / r['resident']:>21.2f}")
        rows.append(r)
    print(f"the MuJoCo column: the model's buffer {rows[0]['model'] / 1e6:.2f} MB and two MjData's of "
          f"{rows[0]['data'] / 1e6:.3f} MB each")
    short, long = min(rows, key=lambda r: r["rows"]), max(rows, key=lambda r: r["rows"])
    print(f"resident growth per drive step, from the shortest episode to the longest: "
          f"{(long['resident'] - short['resident']) / (long['rows'] - short['rows']):.0f} bytes "
          f"(the tables' count: {TABLE_ROW_BYTES})")


if __name__ == "__main__":
    main()
