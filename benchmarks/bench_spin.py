"""How the batched env's threads wait between steps that come with a learner's work between them.

A training run steps its envs, then infers (a millisecond or so for 4 envs: SB3's Python and
torch, holding the GIL), then steps again. A worker thread that sleeps in that gap takes
0.16-0.5 ms to wake on a virtual machine (printed first), at every step. This times, in rounds taken in turn,
the config's envs on SB3's DummyVecEnv and on the batched env (`vec_env: batched`) with its
threads spinning up to SPIN_LIMIT_S, with only the calling thread's wait for the workers' last
copies that long, and with both up to one SPINS spin (the rule before 2026-12-21: a worker
slept after any gap longer than that), each step followed by the same gap of busy
Python (the learner's stand-in), the same random actions. Printed: env steps/s (medians of the
rounds, quartiles) and each batched side's ratio to dummy (median of the rounds' ratios). First,
what a sleeping thread takes to wake here: a worker waiting on a threading.Condition, notified
every 1 ms by a thread that then spins without the GIL (as the calling thread steps its copies).

    python benchmarks/bench_spin.py [--config configs/combined.yaml] [--gap-us 1000] [--rounds 20]
                                    [--round-steps 200]
"""

import argparse
import time

import numpy as np


def _busy(seconds: float) -> None:
    """Python holding the GIL for that long (a learner's inference does, mostly)."""
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def wake_latency(samples: int = 300) -> np.ndarray:
    """Seconds from notify() to the sleeping worker running, `samples` times, 1 ms apart."""
    import threading

    from cspr_gym.envs.vector import SPINS, _spin, _spin_seconds

    cond, state, out = threading.Condition(), {"go": 0, "t": 0.0}, []
    never = np.zeros(1, np.int64)
    reads_per_s = SPINS / _spin_seconds()

    def worker():
        seen = 0
        while True:
            with cond:
                while state["go"] == seen:
                    cond.wait()
                seen = state["go"]
            if seen < 0:
                return
            out.append(time.perf_counter() - state["t"])

    t = threading.Thread(target=worker, daemon=True)
    t.start()
    for i in range(samples + 1):
        _spin(never, 0, 1, True, int(1e-3 * reads_per_s))  # 1 ms without the GIL
        with cond:
            state["t"], state["go"] = time.perf_counter(), (i + 1 if i < samples else -1)
            cond.notify_all()
    t.join()
    return np.array(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/combined.yaml")
    ap.add_argument("--gap-us", type=float, default=1000.0, help="busy Python after each step (default 1000 us)")
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--round-steps", type=int, default=200, help="vectorised steps of each side per round")
    args = ap.parse_args()
    for name, value in (("--rounds", args.rounds), ("--round-steps", args.round_steps)):
        if value < 1:
            raise SystemExit(f"{name} must be a whole number >= 1; got {value}")
    if not 0 <= args.gap_us <= 1e6:
        raise SystemExit(f"--gap-us must be a number of microseconds in [0, 1e6]; got {args.gap_us}")
    from cspr_gym.envs.vector import SPIN_LIMIT_S, _spin_seconds
    from cspr_gym.training.config import load_config
    from cspr_gym.training.runs import make_env

    lat = wake_latency() * 1e6
    print(f"waking a sleeping thread: median {np.median(lat):.0f} us, 90th percentile {np.percentile(lat, 90):.0f} us "
          f"({len(lat)} wakes, notified 1 ms apart)")
    cfg = load_config(args.config)
    zoo = cfg["zoo"]
    n = int(zoo.get("n_envs", 1))
    kw = dict(zoo.get("env_kwargs") or {})
    before = _spin_seconds()
    limits = {"dummy": None, f"batched, both spin <= {SPIN_LIMIT_S * 1e3:.1f} ms": (SPIN_LIMIT_S, SPIN_LIMIT_S),
              f"batched, caller only {SPIN_LIMIT_S * 1e3:.1f} ms": (before, SPIN_LIMIT_S),
              f"batched, both <= {before * 1e3:.2f} ms (before)": (before, before)}
    sides = {}
    for name, limit in limits.items():
        sides[name] = make_env(cfg["env_id"], n, kw, 0, "dummy" if limit is None else "batched")
        if limit is not None:  # the workers' spin between batches, the calling thread's for the workers
            sides[name]._stepper.set_spin_limit(*limit)
    rng = np.random.default_rng(0)
    for venv in sides.values():
        venv.reset()
    gap = args.gap_us * 1e-6
    rates = {k: [] for k in sides}
    for r in range(args.rounds + 1):  # the first round untimed
        actions = rng.uniform(-0.3, 0.3, (args.round_steps, n, 6)).astype(np.float32)
        for name, venv in sides.items():
            t0 = time.perf_counter()
            for a in actions:
                venv.step(a)
                _busy(gap)
            if r:
                rates[name].append(args.round_steps * n / (time.perf_counter() - t0))
    print(f"{cfg['env_id']} ({args.config}): {n} envs, {args.rounds} rounds of {args.round_steps} steps per side in "
          f"turn, {args.gap_us:.0f} us of busy Python after each step")
    dummy = np.array(rates["dummy"])
    for name, r in rates.items():
        r = np.array(r)
        q1, q3 = np.percentile(r, [25, 75])
        line = f"  {name:<36} {np.median(r):>7.0f} env steps/s (quartiles {q1:.0f}-{q3:.0f})"
        if name != "dummy":
            ratios = r / dummy
            line += f"; x dummy {np.median(ratios):.2f} (quartiles {np.percentile(ratios, 25):.2f}-" \
                    f"{np.percentile(ratios, 75):.2f})"
        print(line)
    for venv in sides.values():
        venv.close()


if __name__ == "__main__":
    main()
