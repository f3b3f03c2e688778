"""Soak of the batched env's threads: the batched env on its threads against the same copies on
one thread, and the SB3 adapter (`vec_env: batched`) against SB3's DummyVecEnv, step by step, bit
for bit, with hostile actions and many episode ends.

One thread has no concurrency, so it is the reference: a race between the workers and the
calling thread (a share stepped twice or not at all, a done read before its share was written,
arrays of one batch read in the next) shows as a step whose observations, rewards, terminations
or truncations differ. Cases cycle through ids and base controllers (the task-space PI and the
ILC among them), one with episodes that end every few dozen steps (max_slack_s small), so that
batches with resets and common compiled batches alternate; actions are uniform in the box, with
bursts of bang-bang. A watchdog ends the process with status 3, naming the case and the step,
if no step ends within --hang-s seconds: a hang is reported, not waited on.

Prints, per case: steps, episode ends, the steps that differ, and the rate; then the totals.
tests/test_vector.py runs a short version.

    python benchmarks/soak_batched.py [--steps 20000] [--copies 7] [--threads 2] [--hang-s 120]
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time

import gymnasium as gym
import numpy as np

import cspr_gym  # noqa: F401  (registers the ids)

CASES = (
    ("cspr_gym/Ellipse-v0", {}),
    ("cspr_gym/Combined-v1", {"base_controller": "task_pi"}),
    ("cspr_gym/Ellipse-v0", {"base_controller": "ilc", "max_slack_s": 0.05}),
)


class Watchdog:
    """Ends the process (status 3) when no step has ended for `hang_s` seconds."""

    def __init__(self, hang_s: float):
        self.hang_s, self.where, self.last = hang_s, "start", time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)
        self._thread.start()

    def tick(self, where: str) -> None:
        self.where, self.last = where, time.monotonic()

    def _watch(self) -> None:
        while not self._stop.wait(min(1.0, self.hang_s / 4)):
            if time.monotonic() - self.last > self.hang_s:
                print(f"HANG: no step ended in {self.hang_s:.0f} s, at {self.where}", flush=True)
                os._exit(3)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def _actions(rng, t: int, n: int) -> np.ndarray:
    """Uniform in the box, with a burst of bang-bang every 97 steps."""
    a = rng.uniform(-1.0, 1.0, (n, 6))
    return np.sign(a) if t % 97 < 5 else a


def _differs(x, y) -> bool:
    return not all(np.array_equal(a, b) for a, b in zip(x, y))


def _side_by_side(ref, env, reset, step, steps: int, copies: int, seed: int, dog: Watchdog, where: str) -> dict:
    """`steps` batches of the same actions on both sides. reset(side) gives its first observation;
    step(side, actions) its (observation, reward, termination, truncation) to compare and its
    terminal observations (None for an env whose episode goes on); both sides are closed after."""
    rng = np.random.default_rng(seed)
    try:
        out = {"steps": 0, "ends": 0, "differ": int(not np.array_equal(reset(ref), reset(env)))}
        for t in range(steps):
            a = _actions(rng, t, copies)
            (r1, last1), (r2, last2) = step(ref, a), step(env, a)
            out["differ"] += _differs(r1, r2) or any((x is None) != (y is None) or (
                x is not None and not np.array_equal(x, y)) for x, y in zip(last1, last2))
            out["ends"] += sum(x is not None for x in last1)
            out["steps"] += copies
            dog.tick(f"{where} step {t}")
    finally:
        ref.close()
        env.close()
    return out


def soak_vector(env_id: str, kw: dict, steps: int, copies: int, threads: int, seed: int, dog: Watchdog) -> dict:
    """The batched env on `threads` threads against the same on one thread."""
    make = lambda n: gym.make_vec(env_id, num_envs=copies, vectorization_mode="vector_entry_point",  # noqa: E731
                                  n_threads=n, **kw)

    def step(env, a):
        r = env.step(a)
        return r[:4], [r[0][i] if end else None for i, end in enumerate(r[2] | r[3])]

    return _side_by_side(make(1), make(threads), lambda env: env.reset(seed=seed)[0], step, steps, copies, seed,
                         dog, f"{env_id} {kw} batched env")


def soak_adapter(env_id: str, kw: dict, steps: int, copies: int, threads: int, seed: int, dog: Watchdog) -> dict:
    """The SB3 adapter (ThreadedVecEnv) against SB3's DummyVecEnv of the same envs."""
    from cspr_gym.training.runs import make_env

    def step(env, a):
        obs, rewards, dones, infos = env.step(a.astype(np.float32))
        return (obs, rewards, dones), [i.get("terminal_observation") if d else None for d, i in zip(dones, infos)]

    return _side_by_side(make_env(env_id, copies, kw, seed, vec_env="dummy"),
                         make_env(env_id, copies, kw, seed, vec_env="batched", n_threads=threads),
                         lambda env: env.reset(), step, steps, copies, seed, dog, f"{env_id} {kw} SB3 adapter")


def soak(steps: int, copies: int = 7, threads: int = 2, seed: int = 0, hang_s: float = 120.0,
         log=print) -> dict:
    """Every case on the batched env and on the SB3 adapter, `steps` batches each; the totals."""
    dog = Watchdog(hang_s)
    total = {"steps": 0, "ends": 0, "differ": 0}
    try:
        for k, (env_id, kw) in enumerate(CASES):
            for name, run in (("batched env", soak_vector), ("SB3 adapter", soak_adapter)):
                t0 = time.perf_counter()
                r = run(env_id, kw, steps, copies, threads, seed + k, dog)
                dt = time.perf_counter() - t0
                log(f"{name:<12} {env_id:<22} {str(kw):<48} {r['steps']:>8} copy steps {r['ends']:>6} episode ends "
                    f"{r['differ']:>4} steps differ  {r['steps'] / dt:>7.0f} copy steps/s (both sides)")
                for key in total:
                    total[key] += r[key]
    finally:
        dog.close()
    return total


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20_000, help="batches per case and side (default 20000)")
    ap.add_argument("--copies", type=int, default=7, help="copies (default 7: shares of unequal size on 2 threads)")
    ap.add_argument("--threads", type=int, default=2, help="the batched side's threads (default 2)")
    ap.add_argument("--hang-s", type=float, default=120.0, help="seconds without a step that count as a hang")
    args = ap.parse_args()
    if args.steps < 1:
        raise SystemExit(f"--steps must be a whole number >= 1; got {args.steps}")
    if not 2 <= args.copies <= 64:
        raise SystemExit(f"--copies must be a whole number in [2, 64]; got {args.copies}")
    if not 2 <= args.threads <= args.copies:
        raise SystemExit(f"--threads must be a whole number in [2, --copies ({args.copies})]; got {args.threads}")
    if not 1.0 <= args.hang_s <= 3600.0:
        raise SystemExit(f"--hang-s must be a number of seconds in [1, 3600]; got {args.hang_s}")
    print(f"{len(CASES)} cases x 2 sides, {args.steps} batches of {args.copies} copies each, "
          f"{args.threads} threads against 1 (os.cpu_count {os.cpu_count()})")
    t = soak(args.steps, args.copies, args.threads, hang_s=args.hang_s)
    print(f"in all: {t['steps']} copy steps, {t['ends']} episode ends, {t['differ']} steps that differ")
    sys.exit(1 if t["differ"] else 0)


if __name__ == "__main__":
    main()
