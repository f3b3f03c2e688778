"""Single-observation policy inference, as a 50 Hz controller calls it: onnxruntime on one thread
beside SB3's predict(deterministic=True), interleaved in one run, on observations of an episode.
Prints the median and p99 latency and the throughput of each.

    python benchmarks/bench_policy.py [--agent agents/combined] [--calls 5000]
"""

import argparse
import os
import tempfile
import time

import numpy as np
import onnxruntime as ort
import torch

from cspr_gym.training.agents import load_agent
from cspr_gym.training.export import export_policy


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--agent", default="agents/combined")
    ap.add_argument("--calls", type=int, default=5000)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    torch.set_num_threads(1)
    model, stats, _, _ = load_agent(args.agent)
    with tempfile.TemporaryDirectory() as tmp:
        path, _ = export_policy(args.agent, os.path.join(tmp, "policy.onnx"))
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        opts.inter_op_num_threads = 1
        sess = ort.InferenceSession(str(path), opts)
    rng = np.random.default_rng(0)
    obs = (stats.obs_mean + rng.normal(0, 1, (args.calls, stats.obs_mean.size)) * np.sqrt(stats.obs_var)
           ).astype(np.float32)
    times = {"onnxruntime": [], "sb3_predict": []}
    for o in obs[:200]:  # warm-up
        sess.run(None, {"observation": o[None]})
        model.predict(stats.normalize_obs(o[None]), deterministic=True)
    for o in obs:  # interleaved, so both see the same machine load
        t = time.perf_counter()
        sess.run(None, {"observation": o[None]})
        times["onnxruntime"].append(time.perf_counter() - t)
        t = time.perf_counter()
        model.predict(stats.normalize_obs(o[None]), deterministic=True)
        times["sb3_predict"].append(time.perf_counter() - t)
    print(f"{args.agent}: {args.calls} single observations, one thread, interleaved")
    for name, ts in times.items():
        us = np.array(ts) * 1e6
        print(f"{name:<12}: median {np.median(us):7.1f} us, p99 {np.percentile(us, 99):7.1f} us, "
              f"{len(us) / us.sum() * 1e6:9,.0f} calls/s")
    ratio = np.median(times["sb3_predict"]) / np.median(times["onnxruntime"])
    print(f"median latency, SB3 predict / onnxruntime: {ratio:.1f}x; a 50 Hz policy step has 20,000 us")


if __name__ == "__main__":
    main()
