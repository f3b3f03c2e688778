"""What this machine's cores give at once, whatever the code: the ceiling that the batched env's
speed-up over one env (bench_env.py) and its 2-core target are measured against.

Two loads, each run on one core alone and then on T cores at once (T = the cores this process
may use, or --cores), in short rounds taken in turn (the host's load changes over seconds):
  - alu:          a compiled loop of floating-point arithmetic in registers (no memory traffic,
                  no MuJoCo): what the host's cores give to any code;
  - drive loop:   one env step's drive loop (MuJoCo's steps, the servo and cable models, compiled,
                  without the GIL) on a plant of its own, as bench_env.py's ceiling times it;
each of them in T separate processes (no shared memory, no GIL, no allocator in common) and in
T waiting threads of this process (WaitingThreads: asleep between loads, then spinning without
the GIL on a flag for a common start, as the batched env's workers wait for a batch), and the
drive loop also in T threads started for each load (what bench_env.py's ceiling timed before
2026-12-22: the threads' start and their placement on the cores are timed with them). A round
times each worker alone, then all T at once from a common start; its ratio is the sum of the
times alone over the wall time of all at once (T.00x: perfect scaling). Printed: the medians of
the rounds' ratios, their quartiles, and the share of CPU time the host took from this machine
during the run (steal, from /proc/stat, where there is one).

If processes that share nothing make less than T x one on a load with no memory traffic, no
code on this machine can: its cores are not all its own (a virtual machine's vCPUs that the host
shares out, or two hardware threads of one core).

    python benchmarks/bench_cores.py [--env-id cspr_gym/Combined-v1] [--rounds 30] [--ms 60] [--cores T]
"""

import argparse
import functools
import multiprocessing as mp
import os
import threading
import time

import numpy as np


def cpu_times():
    """(steal, total) jiffies of the whole machine since boot (None where /proc/stat is not)."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except OSError:
        return None
    return fields[7], sum(fields[:8])


class WaitingThreads:
    """Threads of this process that sleep between loads and start one together, spinning without
    the GIL on a flag until the calling thread raises it (as the batched env's workers wait for a
    batch: cspr_gym.envs.vector), so that no thread's start, wake-up or placement on a core is
    timed. run(who, n) runs loads[k](n) on each thread k of `who` at once; close() ends them."""

    def __init__(self, loads):
        from cspr_gym.envs.vector import _spin

        self._spin, self._loads = _spin, loads
        self._cond = threading.Condition()
        self._flag = np.zeros(1, np.int64)
        self._job, self._gen, self._spans = None, 0, {}
        self._threads = [threading.Thread(target=self._loop, args=(k,), daemon=True) for k in range(len(loads))]
        for t in self._threads:
            t.start()

    def _loop(self, k: int) -> None:
        seen = 0
        while True:
            with self._cond:
                while self._gen == seen:
                    self._cond.wait()
                seen, job = self._gen, self._job
            if job is None:
                return
            who, n = job
            if k not in who:
                continue
            while not self._spin(self._flag, 0, seen, True, 1 << 24):
                pass
            t0 = time.perf_counter()
            try:
                self._loads[k](n)
                span = (t0, time.perf_counter())
            except BaseException as e:  # raised in run(), not left to hang it
                span = e
            with self._cond:
                self._spans[k] = span
                self._cond.notify_all()

    def run(self, who, n: int) -> list:
        """[(start, end)] of each thread of `who`, all started together."""
        with self._cond:
            self._gen += 1
            self._job, self._spans = (set(who), n), {}
            self._cond.notify_all()
        time.sleep(0.005)  # the threads wake and spin on the flag
        self._flag[0] = self._gen
        with self._cond:
            while len(self._spans) < len(who):
                self._cond.wait()
            spans = list(self._spans.values())
        for span in spans:
            if isinstance(span, BaseException):
                raise span
        return spans

    def ratio(self, n: int) -> float:
        """Each thread alone, then all at once: the sum of the times alone over the wall time."""
        alone = sum(t1 - t0 for k in range(len(self._loads)) for t0, t1 in self.run([k], n))
        spans = self.run(range(len(self._loads)), n)
        return alone / (max(t1 for _, t1 in spans) - min(t0 for t0, _ in spans))

    def close(self) -> None:
        with self._cond:
            self._gen += 1
            self._job = None
            self._cond.notify_all()
        for t in self._threads:
            t.join(timeout=10)


def _alu_kernel():
    import numba

    @numba.njit(nogil=True, cache=True)
    def alu(n):
        """n rounds of dependent multiply-adds on four registers: no memory traffic."""
        a, b, c, d = 1.0, 0.5, 0.25, 0.125
        for _ in range(n):
            a = a * 0.999999 + b
            b = b * 0.999998 + c
            c = c * 0.999997 + d
            d = d * 0.999996 + a * 1e-9
        return a + b + c + d

    return alu


def _env(env_id: str):
    import gymnasium as gym

    import cspr_gym  # noqa: F401  (registers the ids)

    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    env.step(np.zeros(6))  # compile outside the timing
    return env


def drive(env, calls: int) -> None:
    """calls x one env step's drive loop on the env's plant (compiled, without the GIL)."""
    sp, k = env.setpoints, env.drive_steps
    for _ in range(calls):
        env.plant.drive(sp.ff[:k], sp.length[:k], sp.rate[:k], sp.kp, sp.kd)


def _sizes(env, alu, ms: float) -> tuple[int, int]:
    """(alu rounds, drive-loop calls) that take about ms milliseconds each on one core."""
    t0 = time.perf_counter()
    alu(1_000_000)
    alu_n = max(1, int(1_000_000 * ms / 1e3 / (time.perf_counter() - t0)))
    t0 = time.perf_counter()
    drive(env, 20)
    drive_n = max(1, int(20 * ms / 1e3 / (time.perf_counter() - t0)))
    return alu_n, drive_n


def _worker(conn, env_id: str) -> None:
    """A process of its own: runs the load it is sent, from the start time it is sent (a spin on
    the monotonic clock that every process shares), and sends back its start and end."""
    alu, env = _alu_kernel(), _env(env_id)
    alu(10)
    conn.send("ready")
    while True:
        msg = conn.recv()
        if msg is None:
            return
        load, n, start = msg
        while time.perf_counter() < start:
            pass
        t0 = time.perf_counter()
        alu(n) if load == "alu" else drive(env, n)
        conn.send((t0, time.perf_counter()))


def _in_processes(conns, load: str, n: int) -> float:
    """Each process alone, then all at once: the sum of the times alone over the wall time."""
    alone = 0.0
    for c in conns:
        c.send((load, n, time.perf_counter() + 0.002))
        t0, t1 = c.recv()
        alone += t1 - t0
    start = time.perf_counter() + 0.02
    for c in conns:
        c.send((load, n, start))
    spans = [c.recv() for c in conns]
    return alone / (max(t1 for _, t1 in spans) - min(t0 for t0, _ in spans))


def _in_new_threads(envs, n: int) -> float:
    """Each env's drive loop alone on this process's main thread, then a thread started for each
    env at once (bench_env.py's ceiling before 2026-12-22: it times the threads' start and their
    placement on the cores too)."""
    alone = 0.0
    for e in envs:
        t0 = time.perf_counter()
        drive(e, n)
        alone += time.perf_counter() - t0
    threads = [threading.Thread(target=drive, args=(e, n)) for e in envs]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return alone / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-id", default="cspr_gym/Combined-v1")
    ap.add_argument("--rounds", type=int, default=30, help="rounds of each comparison (default 30)")
    ap.add_argument("--ms", type=float, default=60.0, help="milliseconds of each load on one core (default 60)")
    ap.add_argument("--cores", type=int, default=None, help="cores at once (default: those this process may use)")
    args = ap.parse_args()
    n_cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if args.rounds < 1:
        raise SystemExit(f"--rounds must be a whole number >= 1; got {args.rounds}")
    if not 1.0 <= args.ms <= 10_000.0:
        raise SystemExit(f"--ms must be a number of milliseconds in [1, 10000]; got {args.ms}")
    cores = n_cores if args.cores is None else args.cores
    if not 2 <= cores <= 256:
        raise SystemExit(f"--cores must be a whole number in [2, 256]; got {cores}"
                         + (" (this process may use only one core)" if args.cores is None else ""))
    alu, env = _alu_kernel(), _env(args.env_id)
    alu(10)
    alu_n, drive_n = _sizes(env, alu, args.ms)
    envs = [env] + [_env(args.env_id) for _ in range(cores - 1)]
    alu_threads = WaitingThreads([alu] * cores)
    drive_threads = WaitingThreads([functools.partial(drive, e) for e in envs])
    ctx = mp.get_context("spawn")
    pipes = [ctx.Pipe() for _ in range(cores)]
    procs = [ctx.Process(target=_worker, args=(child, args.env_id), daemon=True) for _, child in pipes]
    for p in procs:
        p.start()
    conns = [parent for parent, _ in pipes]
    try:
        for c in conns:
            if c.recv() != "ready":
                raise SystemExit("a worker process did not start")
        sides = {"alu, processes": [], "alu, waiting threads": [], "drive loop, processes": [],
                 "drive loop, waiting threads": [], "drive loop, threads started for it": []}
        before = cpu_times()
        for _ in range(args.rounds):
            sides["alu, processes"].append(_in_processes(conns, "alu", alu_n))
            sides["alu, waiting threads"].append(alu_threads.ratio(alu_n))
            sides["drive loop, processes"].append(_in_processes(conns, "drive", drive_n))
            sides["drive loop, waiting threads"].append(drive_threads.ratio(drive_n))
            sides["drive loop, threads started for it"].append(_in_new_threads(envs, drive_n))
        after = cpu_times()
    finally:
        for c in conns:
            c.send(None)
        for p in procs:
            p.join(timeout=10)
        alu_threads.close()
        drive_threads.close()
    print(f"{args.env_id}: {cores} cores at once against one alone; {args.rounds} rounds taken in turn, "
          f"each load about {args.ms:g} ms on one core ({alu_n:,} alu rounds, {drive_n} drive-loop calls); "
          f"{n_cores} cores present")
    print(f"  {'load':<36} {'x one core (median)':>20} {'quartiles':>12}")
    for name, ratios in sides.items():
        q1, med, q3 = np.percentile(ratios, [25, 50, 75])
        print(f"  {name:<36} {med:>19.2f}x {q1:>6.2f}-{q3:.2f}")
    if before and after and after[1] > before[1]:
        print(f"  steal: the host took {100 * (after[0] - before[0]) / (after[1] - before[1]):.1f}% of this "
              "machine's CPU time during the run")


if __name__ == "__main__":
    main()
