"""Where a batched env's step goes outside its copies' steps: the serial part of a batch, which
the calling thread runs while no copy steps, timed in place (after the copies' compiled steps
have run through the caches) and then each piece alone in a loop (its caches warm).

In place: the action check, the copies' steps (the stepper's run_compiled, or its run_shares
where a copy resets: the compiled calls, advance_copies, with the copies' noise draws, and the
few lines of Python around them), the info dict of arrays, and the rest of step() (the rewards,
terminations and truncations read off the rows, the arrays returned), per batch. The serial
part is all but the compiled calls: on many cores it bounds the speed-up, as a batch takes at
least it plus one copy's step.

It also prints the bound that serial part sets on C cores (--cores): N copies' compiled steps,
one after another, against the serial part plus ceil(N / C) of them. A bound, not a forecast:
the compiled physics does not scale perfectly over cores either (bench_env.py measures that).

With --base, the copies run on that classical base controller (the env's base_controller): its
compiled step is part of each copy's step, and any Python it needs is part of the serial part.

    python benchmarks/profile_batch.py [--env-id cspr_gym/Combined-v1] [--num-envs 8] [--batches 1000]
                                       [--cores 2,16] [--base feedforward|task_pi|repetitive|ilc]
"""

import argparse
import os
import time

import numpy as np

import cspr_gym  # noqa: F401  (registers the ids)
from cspr_gym.envs import vector


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-id", default="cspr_gym/Combined-v1")
    ap.add_argument("--num-envs", type=int, default=8)
    ap.add_argument("--batches", type=int, default=1000)
    ap.add_argument("--cores", default="2,16", help="core counts to print the bound for (default 2,16)")
    ap.add_argument("--base", default="feedforward", help="the copies' base controller (default: none, feedforward)")
    args = ap.parse_args()
    from cspr_gym.control.controllers import FEEDFORWARD, base_controllers

    bases = base_controllers()
    if args.base not in bases:
        raise SystemExit(f"--base must be one of {', '.join(bases)}; got {args.base!r}")
    for name, value in (("--num-envs", args.num_envs), ("--batches", args.batches)):
        if value < 1:
            raise SystemExit(f"{name} must be a whole number >= 1; got {value}")
    try:
        cores = [int(c) for c in args.cores.split(",")]
    except ValueError:
        cores = [0]
    if min(cores) < 1:
        raise SystemExit(f"--cores must be whole numbers >= 1, comma-separated; got {args.cores!r}")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core, one thread: no overlap
    import gymnasium as gym

    from cspr_gym.control.controllers import unavailable

    kwargs = {} if args.base == FEEDFORWARD else {"base_controller": args.base}
    if args.base != FEEDFORWARD:
        single = gym.make(args.env_id, **kwargs).unwrapped
        why = unavailable(args.base, single)
        single.close()
        if why:
            raise SystemExit(f"--base {args.base} cannot run on {args.env_id}: {why}")
    n = args.num_envs
    v = gym.make_vec(args.env_id, num_envs=n, vectorization_mode="vector_entry_point", n_threads=1,
                     **kwargs).unwrapped
    v.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (args.batches + 50, n, 6)).astype(np.float32)
    for k in range(50):
        v.step(actions[k])
    spent = {"action check": 0.0, "copies' steps": 0.0, "info dict": 0.0}
    # within those pieces: the compiled calls, the copies' resets (episodes that ended) and
    # Gymnasium's merging of their infos
    inner = {"compiled": 0.0, "reset": 0.0, "merge": 0.0}
    calls = {}

    def timed(into, name, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            into[name] += time.perf_counter() - t0
            calls[name] = calls.get(name, 0) + 1
            return out
        return wrapper

    kernel, check, infos = vector.advance_copies, v._check_actions, v._step_infos
    v._check_actions = timed(spent, "action check", check)
    # the copies' steps: the whole batch compiled (run_compiled), or with Python on its threads where a copy resets
    v._stepper.run_compiled = timed(spent, "copies' steps", v._stepper.run_compiled)
    v._stepper.run_shares = timed(spent, "copies' steps", v._stepper.run_shares)
    v._step_infos = timed(spent, "info dict", infos)
    for c in v._copies:
        c.reset = timed(inner, "reset", c.reset)
    v._add_info = timed(inner, "merge", v._add_info)
    vector.advance_copies = timed(inner, "compiled", kernel)
    t0 = time.perf_counter()
    for k in range(50, 50 + args.batches):
        v.step(actions[k])
    total = time.perf_counter() - t0
    vector.advance_copies = kernel
    b = args.batches
    base = "no base" if args.base == FEEDFORWARD else f"base {args.base}"
    print(f"{args.env_id}, {base}: {n} copies, one thread on one core, {b} batches; us per batch")
    print(f"  whole step {total / b * 1e6:8.1f}")
    for name, s in spent.items():
        print(f"  {name:14} {s / b * 1e6:8.1f}")
        if name == "copies' steps":
            print(f"    of which compiled {inner['compiled'] / b * 1e6:8.1f} (advance_copies, without the GIL)")
    rest = total - sum(spent.values())
    serial = total - inner["compiled"]
    print(f"  rest of step {rest / b * 1e6:8.1f}")
    print(f"  of the serial part, the copies' resets ({calls.get('reset', 0)} in all, where an episode ended) "
          f"{inner['reset'] / b * 1e6:.1f} and Gymnasium's merging of their infos {inner['merge'] / b * 1e6:.1f}")
    print(f"  serial part (all but the compiled steps) {serial / b * 1e6:.1f} us = {serial / total:.1%} of a batch")
    step = inner["compiled"] / (b * n)  # one copy's compiled step
    for c in cores:  # a batch takes at least the serial part and ceil(n / c) copies' steps one after another
        bound = n * step / (serial / b + -(-n // c) * step)
        print(f"  on {c} cores, were the compiled steps to scale perfectly: at most {bound:.1f}x the copies' "
              f"compiled steps one after another ({step * 1e6:.0f} us each)")
    stepped = np.ones(n, np.bool_)
    warm = {"action check": lambda: check(actions[0]), "info dict": lambda: infos(stepped)}
    print("  each piece alone, in a loop of 3000 (caches warm):")
    for name, fn in warm.items():
        fn()
        t0 = time.perf_counter()
        for _ in range(3000):
            fn()
        print(f"  {name:14} {(time.perf_counter() - t0) / 3000 * 1e6:8.1f}")
    reset_costs(v)
    v.close()


def reset_costs(v, n: int = 40) -> None:
    """What a copy's reset costs the batch, each piece alone in a loop of n (caches warm): the
    reset itself; setting the copy's new tuple of arguments into the batch's typed List (from
    its five parts, vector._held_set); numba typing the whole tuple in Python (what setting it
    cost before 2026-12-22: the tuple holds the copy's generator, which numba's dispatcher types
    in Python); making an MjData (what each new plant config cost before 2026-12-22, for
    mj_setConst)."""
    import mujoco
    import numba

    c = v._copies[0]
    held = v._held.current()

    def loop(fn) -> float:
        fn(0)
        t0 = time.perf_counter()
        for k in range(n):
            fn(k)
        return (time.perf_counter() - t0) / n * 1e6

    tuples = []

    def reset_one(k):
        c.reset(seed=k)
        tuples.append(c.held)  # each reset's new tuple, for the timings after

    reset = loop(reset_one)
    setting = loop(lambda k: vector._held_set(held, 0, *tuples[k]))
    typing = loop(lambda k: numba.typeof(tuples[k]))
    v._held.current()  # the List holds copy 0's tuple as the copy does
    mjdata = loop(lambda k: mujoco.MjData(c.model))
    print(f"  a copy's reset, each piece alone in a loop of {n} (caches warm), us:")
    print(f"  reset          {reset:8.1f}")
    print(f"  its arguments into the typed List {setting:8.1f}; numba typing their whole tuple in Python "
          f"(before 2026-12-22) {typing:8.1f}; making an MjData (before 2026-12-22, each config) {mjdata:8.1f}")


if __name__ == "__main__":
    main()
