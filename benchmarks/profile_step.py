"""Where one env step's time goes: the compiled step (`tracking._advance`, numba with the GIL
released: the drive loop, observation, reward, base controller, termination), its call included,
against the rest of step(), what runs under the GIL (the action check, the info dict, the
Python of advance). A copy of the batched env holds the GIL for the call of its compiled step
and the few lines of advance; the action check and the info dict the batched env makes once
per batch. One env on one core, three episodes per base controller, each episode's figures
printed (docs/benchmarks.md, "The batched env").

Then two threads, each stepping an env of its own with no batch to wait for (the drive loop
alone, then the whole step, CsprTrackingEnv.advance), beside one thread: wall and CPU time per
step of each thread. What two free threads lose is the most a batched env can lose to the GIL
alone, without its hand-overs at a batch's start and end.

    python benchmarks/profile_step.py [--bases feedforward,task_pi,repetitive] [--free-steps 1500]
"""

import argparse
import threading
import time

import gymnasium as gym
import numpy as np

import cspr_gym  # noqa: F401  (registers the ids)
from cspr_gym.envs import tracking


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-id", default="cspr_gym/Ellipse-v0")
    ap.add_argument("--bases", default="feedforward,task_pi,repetitive")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--free-steps", type=int, default=1500, help="steps of each free thread (0: none)")
    args = ap.parse_args()
    zero = np.zeros(6, np.float32)
    for base in args.bases.split(","):
        env = gym.make(args.env_id, base_controller=base).unwrapped
        env.reset(seed=0)
        env.step(zero)  # compile outside the timing
        spent = [0.0]

        kernel = tracking._advance

        def timed(*a, kernel=kernel, spent=spent):
            t0 = time.perf_counter()
            out = kernel(*a)
            spent[0] += time.perf_counter() - t0
            return out

        tracking._advance = timed
        for ep in range(args.episodes):
            env.reset(seed=ep)
            spent[0], n, done = 0.0, 0, False
            t0 = time.perf_counter()
            while not done:
                _, _, term, trunc, _ = env.step(zero)
                done, n = term or trunc, n + 1
            total = time.perf_counter() - t0
            serial = (total - spent[0]) / total
            print(f"{base:>12}: {total / n * 1e6:5.0f} us per step; compiled step {spent[0] / n * 1e6:4.0f} us "
                  f"({spent[0] / total:.0%}), the rest (under the GIL) {(total - spent[0]) / n * 1e6:4.0f} us "
                  f"({serial:.0%})", flush=True)
        tracking._advance = kernel
        env.close()
    if args.free_steps:
        free_threads(args.env_id, args.bases.split(",")[-1], args.free_steps)


def free_threads(env_id: str, base: str, n: int) -> None:
    """One thread, then two, each stepping an env of its own: wall and CPU time per step."""
    envs = [gym.make(env_id, base_controller=base).unwrapped for _ in range(2)]
    for e in envs:
        e.reset(seed=0)
        e.step(np.zeros(6, np.float32))

    def loop(e, out, i, drive_only):
        a, obs, row = np.zeros(6), np.empty(e.obs_dim, np.float32), np.zeros(len(e._row))
        pl, sp, k = e.plant, e.setpoints, e.drive_steps
        t0, c0 = time.perf_counter(), time.thread_time()
        for _ in range(n):
            if drive_only:
                pl.drive(sp.ff[:k], sp.length[:k], sp.rate[:k], sp.kp, sp.kd)
            else:
                if e._episode_over is not None:
                    e.reset()
                e.advance(a, obs, row)
        out[i] = ((time.perf_counter() - t0) / n * 1e6, (time.thread_time() - c0) / n * 1e6)

    print(f"free threads, {base} base, {n} steps each (us per step, wall / CPU):")
    for drive_only in (True, False):
        one, two = [None], [None, None]
        loop(envs[0], one, 0, drive_only)
        threads = [threading.Thread(target=loop, args=(envs[i], two, i, drive_only)) for i in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        what = "drive loop alone" if drive_only else "whole step (advance)"
        print(f"  {what:21}: one thread {one[0][0]:4.0f} / {one[0][1]:4.0f}; two threads "
              f"{' and '.join(f'{w:4.0f} / {c:4.0f}' for w, c in two)}; two threads' rate "
              f"{2 * one[0][0] / max(w for w, _ in two):.2f}x one")


if __name__ == "__main__":
    main()
