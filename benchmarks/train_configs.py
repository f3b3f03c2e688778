"""Every committed config (configs/*.yaml) trained end to end by `cspr train` on the batched env
(`vec_env: batched`) and on SB3's DummyVecEnv (`vec_env: dummy`), side by side, for a few
rollouts each: the wall time of each run (its setup and validations included: not a rate; that
is bench_train.py's), whether the two runs ended with the same weights and normalisation, and
whether their validations (eval/evaluations.npz: every evaluation's returns, lengths and RMS
errors, its wall time aside) are the same (they should: the batched env steps each env as
DummyVecEnv does, bit for bit; tests/test_vector.py checks it on a small config). With
--rollouts large enough for a run to reach its config's eval_freq, the validations are compared
too; before it, the column says "none yet". Run on an otherwise idle machine; the runs
alternate, dummy then batched, config by config.

    python benchmarks/train_configs.py [--rollouts 2] [--configs configs/a.yaml,...] [--out DIR]

The configs' copies and the runs go into a folder this script makes (--out: a folder that does
not exist yet; default: a new temporary folder), which it leaves for inspection.
"""

from __future__ import annotations

import argparse
import glob
import os
import pathlib
import re
import tempfile
import time


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rollouts", type=int, default=2, help="rollouts of each run (default 2)")
    ap.add_argument("--configs", default=None, help="comma-separated configs (default: every configs/*.yaml)")
    ap.add_argument("--out", default=None, help="a new folder for the runs (default: a new temporary folder)")
    args = ap.parse_args()
    if args.rollouts < 1:
        raise SystemExit(f"--rollouts must be a whole number >= 1; got {args.rollouts}")
    if args.out is not None and os.path.exists(args.out):
        raise SystemExit(f"--out {args.out!r} exists; name a folder for this script to make")
    configs = args.configs.split(",") if args.configs else sorted(glob.glob("configs/*.yaml"))
    texts = {path: pathlib.Path(path).read_text() for path in configs}
    for path, text in texts.items():  # every config checked before anything is written
        if not re.search(r"^\s+vec_env:\s*\w+", text, re.M):
            raise SystemExit(f"{path}: no cspr.vec_env line to set")
    out = pathlib.Path(args.out) if args.out else pathlib.Path(tempfile.mkdtemp(prefix="cspr-train-configs-"))
    out.mkdir(parents=True, exist_ok=args.out is None)

    import numpy as np
    import torch
    from stable_baselines3 import PPO

    from cspr_gym.training.config import load_config
    from cspr_gym.training.runs import read_evaluations
    from cspr_gym.training.train import train

    print(f"{len(configs)} configs, {args.rollouts} rollouts each, {len(os.sched_getaffinity(0))} cores; runs in {out}")
    print(f"{'config':28} {'n_envs':>6} {'steps':>7} {'dummy s':>8} {'batched s':>9}  same weights  "
          "same validations")
    for path in configs:
        text = texts[path]
        zoo = load_config(path)["zoo"]
        n_envs = int(zoo.get("n_envs", 1))
        steps = args.rollouts * int(zoo["n_steps"]) * n_envs
        name = pathlib.Path(path).stem
        runs, wall = {}, {}
        for vec in ("dummy", "batched"):
            cfg = out / f"{name}_{vec}.yaml"
            cfg.write_text(re.sub(r"^(\s+vec_env:)\s*\w+", rf"\1 {vec}", text, count=1, flags=re.M))
            t0 = time.perf_counter()
            runs[vec] = train(str(cfg), timesteps=steps, out=str(out / f"{name}_{vec}"), progress_bar=False)
            wall[vec] = time.perf_counter() - t0
        a, b = (PPO.load(runs[v] / "model.zip", device="cpu").policy.state_dict() for v in ("dummy", "batched"))
        same = a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
        x, y = (np.load(runs[v] / "vecnormalize.npz") for v in ("dummy", "batched"))
        same = same and all(np.array_equal(x[k], y[k]) for k in x.files)
        e, f = (read_evaluations(runs[v]) for v in ("dummy", "batched"))
        n_eval = len(e.get("timesteps", ()))
        same_eval = e.keys() == f.keys() and all(np.array_equal(e[k], f[k], equal_nan=True)
                                                 for k in e if k != "wall_time_s")
        counted = f"{n_eval} evaluation{'' if n_eval == 1 else 's'}"
        evals = "none yet" if not e and not f else f"{'yes' if same_eval else 'NO'} ({counted})"
        print(f"{name:28} {n_envs:6d} {steps:7d} {wall['dummy']:8.1f} {wall['batched']:9.1f}  "
              f"{'yes' if same else 'NO':12}  {evals}", flush=True)


if __name__ == "__main__":
    main()
