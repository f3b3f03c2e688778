"""Where a training run's time goes, and its env steps/s on this machine's cores, in one run.

1. The split, on one core: PPO as `cspr train` makes it (the config's n_envs in one process,
   VecNormalize), learning for a few rollouts; env time is timed inside the vectorised env,
   update time inside PPO.train, and the rest of the rollout (policy inference, the rollout
   buffer, normalisation, callbacks) is what remains of the wall time.
2. Env steps/s of a whole training run, side by side, each for the same number of steps:
   - dummy:       the config as committed (vec_env: dummy): n_envs in the learner's process;
   - subproc:     vec_env subproc: each env in its own process, the learner in the main one;
   - 2 x dummy:   two runs at once (what `cspr sweep` does with two cores), summed;
   - batched:     vec_env batched: the envs stepped by threads over the cores, the learner in the
                  main thread (cspr_gym.training.runs.ThreadedVecEnv), in alternation with dummy
                  runs and with batched runs whose threads spin 0.2 ms at most before they sleep
                  (the rule before 2026-12-21), and the most the learner's serial share lets it
                  reach (Amdahl): on these cores, with one thread per env on any number of cores,
                  and with an env that took no time; the learner's time per env step that a
                  1.6x run on these cores would need; and the most a run could make were the
                  rollout's own Python to run beside the env's steps (an asynchronous collector,
                  EnvPool's way), only PPO's update serial, and that bound again with the rollout's
                  Python as it costs per env step at half the envs (such a collector serves half of
                  them per call; its ratio to the cost at all of them, from 3 rounds of the two in
                  alternation, times 1.'s);
   - lagged:      the batched env with the next rollout collected while PPO's update of the last
                  one runs on a second thread (a policy lag of one rollout, as in IMPALA or APPO:
                  another algorithm, its rollout k+1 collected by the weights before update k), in
                  the same alternation; and lagged again with the update in a process of its own
                  (no GIL shared with the collector), the collector on the dummy and on the batched env.
3. The learner's share on the batched env at n_envs 4, 8, 16, 32 (n_steps scaled so a rollout
   keeps the config's n_envs x n_steps samples): env, update and the rest per env step.

    python benchmarks/bench_train.py [--config configs/ellipse.yaml] [--rollouts 3] [--n-envs 4,8,16,32]
"""

from __future__ import annotations

import argparse
import copy
import multiprocessing as mp
import os
import statistics
import time


def _build(config: str, vec_env: str | None, seed: int = 0, n_envs: int | None = None, algo=None):
    """(model, env) of the config with SB3's own PPO (its collector too), or `algo` (bench_collector.py's LeanPPO)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import VecNormalize

    from cspr_gym.training.config import learner_kwargs, load_config, normalize_kwargs
    from cspr_gym.training.runs import make_env

    cfg = load_config(config)
    zoo, cs = cfg["zoo"], cfg["cspr"]
    if n_envs is not None:  # the same samples per rollout over n_envs envs
        zoo = {**zoo, "n_steps": int(zoo["n_steps"]) * int(zoo.get("n_envs", 1)) // n_envs, "n_envs": n_envs}
    torch.set_num_threads(int(cs["torch_threads"]))
    venv = make_env(cfg["env_id"], int(zoo.get("n_envs", 1)), dict(zoo.get("env_kwargs") or {}), seed,
                    vec_env or cs["vec_env"], "train")
    venv = VecNormalize(venv, **normalize_kwargs(zoo))
    algo = algo or PPO
    if cs["policy_lag"]:  # the config's own learner: PPO with each update beside the next rollout
        from cspr_gym.training.algorithms import learner_classes

        algo, _ = learner_classes(cfg)
    model = algo(zoo["policy"], venv, seed=seed, device="cpu", verbose=0, **learner_kwargs(zoo))
    model.set_logger(Logger(None, []))  # a logger of its own: SB3's default makes a /tmp/SB3-<date> folder per learn()
    return model, venv


def amdahl_bound(env_us: float, learner_us: float, cores: float) -> float:
    """The most a run can gain over the dummy run with its env `cores` times faster and its
    learner (serial) as it is: (env + learner) / (env / cores + learner)."""
    return (env_us + learner_us) / (env_us / cores + learner_us)


def learner_needed(env_us: float, cores: int, target: float = 1.6) -> float:
    """The learner's time per env step at which amdahl_bound reaches `target` on these cores (0:
    out of reach whatever the learner)."""
    return env_us * (1 - target / cores) / (target - 1) if cores > target else 0.0


def pipelining_changes_the_bits(n_envs: int, act_dim: int) -> tuple[bool, bool]:
    """Whether a collector that steps half of the envs while the learner serves the other half
    (EnvPool's asynchronous way) would be another learner, not this one bit for bit: (does env 0's
    normalised observation change with env 1's, as SB3's VecNormalize makes it, which updates its
    running statistics with the whole batch before it normalises any; does torch draw the policy's
    noise for n_envs x act_dim actions at once unlike two draws of half as many rows each)."""
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    rng = np.random.default_rng(0)
    dim = 4
    venv = DummyVecEnv([lambda: gym.make("CartPole-v1")] * n_envs)  # only its observation's shape (4) is used
    batch = rng.normal(size=(n_envs, dim)).astype(np.float32)
    other = batch.copy()
    other[1] += 1.0  # env 1 sees something else, env 0 the same
    firsts = []
    for b in (batch, other):
        vn = VecNormalize(venv, norm_reward=False)
        vn.obs_rms.update(b)  # as VecNormalize.step_wait does with the batch, before normalize_obs
        firsts.append(vn.normalize_obs(b)[0])
    venv.close()
    coupled = not np.array_equal(firsts[0], firsts[1])
    dist = torch.distributions.Normal(torch.zeros(n_envs, act_dim), torch.ones(n_envs, act_dim))
    half = torch.distributions.Normal(torch.zeros(n_envs // 2, act_dim), torch.ones(n_envs // 2, act_dim))
    torch.manual_seed(0)
    whole = dist.rsample()
    torch.manual_seed(0)
    halves = torch.cat([half.rsample(), half.rsample()])
    return coupled, not torch.equal(whole, halves)


def lagged_rollouts(model, rollouts: int, record: list | None = None) -> float:
    """`rollouts` rollouts of PPO, each collected while the update of the one before runs on a
    second thread, after one unpipelined rollout; seconds taken by them. The collector acts with
    a copy of the weights from before that update, which it takes up once both are done; the
    update trains the learner's own policy on the rollout the collector filled last. Timing
    only: the learning rate stays at its schedule's start, and the updates log to the model's
    logger. record: a list that gets, for each rollout, (its observations, actions and
    log-probabilities as the collector stored them, the learner's weights before the update that
    ran beside it, after it)."""
    import threading

    learner = model.policy
    behaviour = model.policy_class(model.observation_space, model.action_space, model.lr_schedule,
                                   **model.policy_kwargs)
    behaviour.load_state_dict(learner.state_dict())
    behaviour.set_training_mode(False)
    per_rollout = model.n_steps * model.n_envs
    _, callback = model._setup_learn(per_rollout * (rollouts + 1), None, reset_num_timesteps=False)
    callback.on_training_start(locals(), globals())
    model.policy, filling, spare = behaviour, model.rollout_buffer, copy.deepcopy(model.rollout_buffer)
    model.collect_rollouts(model.env, callback, filling, n_rollout_steps=model.n_steps)
    update = copy.copy(model)  # the learner's view: its own policy and the full buffer
    update.policy = learner
    failed = []

    def train():
        try:
            update.train()
        except BaseException as e:  # noqa: BLE001 (raised again in the main thread)
            failed.append(e)

    t0 = time.perf_counter()
    for _ in range(rollouts):
        update.rollout_buffer, filling = filling, spare
        spare = update.rollout_buffer
        before = copy.deepcopy(learner.state_dict()) if record is not None else None
        worker = threading.Thread(target=train)
        worker.start()
        model.collect_rollouts(model.env, callback, filling, n_rollout_steps=model.n_steps)
        worker.join()
        if failed:
            raise failed[0]
        if record is not None:
            record.append(({k: getattr(filling, k).copy() for k in ("observations", "actions", "log_probs")},
                           before, copy.deepcopy(learner.state_dict())))
        behaviour.load_state_dict(learner.state_dict())
    seconds = time.perf_counter() - t0
    model.policy = learner
    return seconds


def lagged_rate(config: str, vec_env: str | None, steps: int, seed: int, in_process: bool = False) -> float:
    """Env steps/s of lagged_rollouts (in_process: of process_lagged_rollouts), as _rate times a
    run (after one untimed warm-up rollout)."""
    model, venv = _build(config, vec_env, seed)
    per_rollout = model.n_steps * model.n_envs
    model.learn(per_rollout)  # warm-up, as _rate's
    rollouts = max(1, steps // per_rollout)
    seconds = (process_lagged_rollouts(model, rollouts, config, seed) if in_process
               else lagged_rollouts(model, rollouts))
    venv.close()
    return rollouts * per_rollout / seconds


ROLLOUT_FIELDS = ("observations", "actions", "rewards", "returns", "episode_starts", "values", "log_probs",
                  "advantages")  # a RolloutBuffer's arrays that PPO's update reads
LEARNER_WAIT_S = 600.0  # the longest process_lagged_rollouts waits for its learner's answer


def _update_process(config: str, seed: int, n_envs: int | None, conn) -> None:
    """process_lagged_rollouts' learner: the config's PPO (as _build makes it) in a process of its
    own, with the weights and Adam's state it is sent first. For each rollout it is sent: PPO's
    update of it, then the weights after it and the update's seconds back. None ends it."""
    model, venv = _build(config, "dummy", seed, n_envs)
    venv.close()  # the update reads the rollout it is sent, never the env
    policy_state, optimizer_state = conn.recv()
    model.policy.load_state_dict(policy_state)
    model.policy.optimizer.load_state_dict(optimizer_state)
    conn.send("ready")
    buffer = model.rollout_buffer
    while (rollout := conn.recv()) is not None:
        buffer.reset()  # PPO's update flattened its arrays
        for name, value in rollout.items():
            getattr(buffer, name)[...] = value
        buffer.full, buffer.pos = True, buffer.buffer_size
        t0 = time.perf_counter()
        model.train()
        conn.send(({k: v.clone() for k, v in model.policy.state_dict().items()}, time.perf_counter() - t0))
    conn.close()


def _answer(conn, learner):
    """The learner process's next message; an error naming it if it ended or took too long."""
    if not conn.poll(LEARNER_WAIT_S):
        raise RuntimeError(f"the learner process did not answer within {LEARNER_WAIT_S:g} s")
    try:
        return conn.recv()
    except (EOFError, ConnectionError):  # it ended: its end of the pipe closed
        learner.join(timeout=5)
        raise RuntimeError(f"the learner process ended (exit code {learner.exitcode})") from None


def process_lagged_rollouts(model, rollouts: int, config: str, seed: int, n_envs: int | None = None,
                            record: list | None = None) -> float:
    """As lagged_rollouts, with PPO's update in a process of its own (no GIL shared with the
    collector): the model's weights and Adam's state go to a learner process (_update_process,
    built from `config`, `seed` and `n_envs` as the model was), which updates on each rollout
    while the next is collected with the weights from before that update; seconds taken by the
    `rollouts` rollouts. record: a list that gets, for each rollout, (its arrays as the learner
    was sent them, the collector's weights while it filled them, the learner's weights after
    their update)."""
    ctx = mp.get_context("spawn")
    ours, theirs = ctx.Pipe()
    learner = ctx.Process(target=_update_process, args=(config, seed, n_envs, theirs), daemon=True)
    learner.start()
    theirs.close()  # the learner's end is its own: a learner that ends closes the pipe (EOFError, not a hang)
    try:
        ours.send((model.policy.state_dict(), model.policy.optimizer.state_dict()))
        if _answer(ours, learner) != "ready":
            raise RuntimeError("the learner process did not start")
        per_rollout = model.n_steps * model.n_envs
        _, callback = model._setup_learn(per_rollout * (rollouts + 1), None, reset_num_timesteps=False)
        callback.on_training_start(locals(), globals())
        buffer = model.rollout_buffer
        model.collect_rollouts(model.env, callback, buffer, n_rollout_steps=model.n_steps)
        t0 = time.perf_counter()
        for _ in range(rollouts):
            sent = {name: getattr(buffer, name) for name in ROLLOUT_FIELDS}
            ours.send(sent)  # pickled here: the buffer is free to fill again
            sent = {name: a.copy() for name, a in sent.items()} if record is not None else None
            acting = copy.deepcopy(model.policy.state_dict()) if record is not None else None
            model.collect_rollouts(model.env, callback, buffer, n_rollout_steps=model.n_steps)
            weights, _ = _answer(ours, learner)
            if record is not None:
                record.append((sent, acting, weights))
            model.policy.load_state_dict(weights)
        seconds = time.perf_counter() - t0
        ours.send(None)
        learner.join(timeout=60)
    finally:
        ours.close()
        if learner.is_alive():
            learner.terminate()
            learner.join()
    return seconds


def split(config: str, rollouts: int, vec_env: str = "dummy", n_envs: int | None = None, algo=None) -> dict:
    """Seconds in env stepping, in PPO updates and in the rest, over `rollouts` rollouts after one
    untimed warm-up rollout."""
    model, venv = _build(config, vec_env, n_envs=n_envs, algo=algo)
    inner = venv.venv
    timers = {"env": 0.0, "update": 0.0}
    step_wait = inner.step_wait

    def timed_step_wait():
        t0 = time.perf_counter()
        out = step_wait()
        timers["env"] += time.perf_counter() - t0
        return out

    inner.step_wait = timed_step_wait
    train = model.train

    def timed_train():
        t0 = time.perf_counter()
        train()
        timers["update"] += time.perf_counter() - t0

    model.train = timed_train
    per_rollout = model.n_steps * model.n_envs
    model.learn(per_rollout)  # warm-up: compile, first allocations
    timers.update(env=0.0, update=0.0)
    t0 = time.perf_counter()
    model.learn(per_rollout * rollouts, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    venv.close()
    steps = per_rollout * rollouts
    return {"steps": steps, "wall_s": wall, "env_s": timers["env"], "update_s": timers["update"],
            "rest_s": wall - timers["env"] - timers["update"]}


def _rate(config: str, vec_env: str | None, steps: int, seed: int, out=None,
          spin_limit_s: float | None = None) -> float:
    model, venv = _build(config, vec_env, seed)
    if spin_limit_s is not None:  # the batched env's threads spinning for at most that long
        from cspr_gym.training.runs import threaded_of

        threaded_of(venv)._stepper.set_spin_limit(spin_limit_s)
    per_rollout = model.n_steps * model.n_envs
    model.learn(per_rollout)  # warm-up
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    rate = (model.num_timesteps - per_rollout) / (time.perf_counter() - t0)
    venv.close()
    if out is not None:
        out.put(rate)
    return rate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/ellipse.yaml")
    ap.add_argument("--rollouts", type=int, default=3)
    ap.add_argument("--n-envs", default="4,8,16,32", help="n_envs of the learner's-share table")
    args = ap.parse_args()
    if args.rollouts < 1:
        raise SystemExit(f"--rollouts must be a whole number >= 1; got {args.rollouts}")
    try:
        table_envs = [int(x) for x in args.n_envs.split(",")]
    except ValueError:
        table_envs = []
    if not table_envs or min(table_envs) < 1:
        raise SystemExit(f"--n-envs must be whole numbers >= 1, comma-separated; got {args.n_envs!r}")
    print(f"{args.config}; {os.cpu_count()} cores")
    s = split(args.config, args.rollouts)
    w = s["wall_s"]
    print(f"1. one core, {s['steps']} steps: {s['steps'] / w:.0f} env steps/s; of the wall time {w:.1f} s: "
          f"env steps {s['env_s'] / w:.1%}, PPO update {s['update_s'] / w:.1%}, "
          f"policy inference, buffer and the rest {s['rest_s'] / w:.1%}")
    model, venv = _build(args.config, "dummy")
    steps, n_envs_cfg = model.n_steps * model.n_envs * args.rollouts, model.n_envs
    venv.close()
    dummy = _rate(args.config, "dummy", steps, 0)
    sub = _rate(args.config, "subproc", steps, 0)
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=_rate, args=(args.config, "dummy", steps, seed, q)) for seed in (0, 1)]
    for p in procs:
        p.start()
    both = [q.get() for _ in procs]
    for p in procs:
        p.join()
    print(f"2. a training run, {steps} steps each: dummy {dummy:.0f} env steps/s; subproc {sub:.0f} "
          f"({sub / dummy:.2f}x dummy); two dummy runs at once {sum(both):.0f} in all "
          f"({' + '.join(f'{b:.0f}' for b in both)}; {sum(both) / dummy:.2f}x one run)")
    n = s["steps"]
    print(f"   per env step: {1e6 * s['env_s'] / n:.0f} us in the env, {1e6 * s['update_s'] / n:.0f} us in the "
          f"update, {1e6 * s['rest_s'] / n:.0f} us in the rest")
    from cspr_gym.envs.vector import _spin_seconds

    before = _spin_seconds()  # the rule before 2026-12-21: a worker slept after a gap longer than SPINS reads
    rounds = [(_rate(args.config, "dummy", steps, 0), _rate(args.config, "batched", steps, 0),
               _rate(args.config, "batched", steps, 0, spin_limit_s=before),
               lagged_rate(args.config, "batched", steps, 0),
               lagged_rate(args.config, "dummy", steps, 0, in_process=True),
               lagged_rate(args.config, "batched", steps, 0, in_process=True)) for _ in range(2)]
    triples = [r[:3] for r in rounds]
    pairs = [(d, b) for d, b, _ in triples]
    ratio = sorted(b / d for d, b in pairs)
    env_us, learner_us = 1e6 * s["env_s"] / n, 1e6 * (s["update_s"] + s["rest_s"]) / n
    cores = len(os.sched_getaffinity(0))
    bound = amdahl_bound(env_us, learner_us, cores)
    print(f"   batched against dummy, in alternation: {', '.join(f'dummy {d:.0f}, batched {b:.0f}' for d, b in pairs)} "
          f"env steps/s; ratio {ratio[0]:.2f} and {ratio[1]:.2f}")
    print(f"   in the same alternation, batched with its threads spinning {1e3 * before:.2f} ms at most (the rule "
          f"before 2026-12-21): {', '.join(f'{o:.0f}' for _, _, o in triples)} env steps/s; ratio to dummy "
          f"{' and '.join(f'{o / d:.2f}' for d, _, o in triples)}")
    print(f"   the learner ({learner_us:.0f} us per env step) is serial: with the env {cores}x faster on {cores} cores "
          f"a run can be at most {bound:.2f}x the dummy run (Amdahl, from the split of 1.)")
    per_env = amdahl_bound(env_us, learner_us, n_envs_cfg)
    need = learner_needed(env_us, cores)
    print(f"   on any number of cores: one thread per env ({n_envs_cfg} envs) at most {per_env:.2f}x, an env that "
          f"took no time at all {(env_us + learner_us) / learner_us:.2f}x; 1.6x on {cores} cores needs the learner "
          f"at {need:.0f} us per env step at most")
    update_us, rest_us = 1e6 * s["update_s"] / n, 1e6 * s["rest_s"] / n
    overlapped = (env_us + learner_us) / (update_us + (env_us + rest_us) / cores)
    print(f"   were the rollout's own Python (inference, buffer, normalisation: {rest_us:.0f} us) to run beside the "
          f"env's steps on the {cores} cores, perfectly (only the update serial: {update_us:.0f} us), a run could "
          f"make at most {overlapped:.2f}x the dummy run")
    if n_envs_cfg >= 2:  # that collector serves half of the envs per call: the rollout's Python as it costs there
        half_n = n_envs_cfg // 2

        def rest_per_step(t):
            return 1e6 * t["rest_s"] / t["steps"]

        # both sizes in alternation, round by round: the host's load moves within a minute
        pairs = [(rest_per_step(split(args.config, args.rollouts, "dummy")),
                  rest_per_step(split(args.config, args.rollouts, "dummy", half_n))) for _ in range(3)]
        factor = statistics.median(b / a for a, b in pairs)
        half_us = rest_us * factor
        halves = (env_us + learner_us) / (update_us + max(half_us, (env_us + half_us) / cores))
        print(f"   but such a collector serves half of the envs per call, and the rollout's own Python per env step, "
              f"in 3 rounds of alternation, was {', '.join(f'{a:.0f}' for a, _ in pairs)} us at {n_envs_cfg} envs "
              f"and {', '.join(f'{b:.0f}' for _, b in pairs)} at {half_n} (median ratio {factor:.2f}: its cost is "
              f"mostly per call); with the rest of 1. times that ({half_us:.0f} us): at most {halves:.2f}x")
    if n_envs_cfg >= 2:
        coupled, draws = pipelining_changes_the_bits(n_envs_cfg, int(model.action_space.shape[0]))
        print(f"   and that collector would be another learner, not this one bit for bit: env 0's normalised "
              f"observation changes with env 1's (VecNormalize's statistics take the whole batch first): "
              f"{'yes' if coupled else 'no'}; the policy's noise for {n_envs_cfg} x {model.action_space.shape[0]} "
              f"actions drawn at once differs from two draws of half the rows: {'yes' if draws else 'no'}")
    print(f"   a collector that overlaps the next rollout with the update (a policy lag of one rollout: another "
          f"algorithm; every part of a step spread over the {cores} cores would make {cores}x): lagged batched "
          f"{', '.join(f'{r[3]:.0f}' for r in rounds)} env steps/s; ratio to dummy "
          f"{' and '.join(f'{r[3] / r[0]:.2f}' for r in rounds)}")
    print(f"   the same with the update in a process of its own (no GIL shared with the collector): on dummy "
          f"{', '.join(f'{r[4]:.0f}' for r in rounds)}, on batched {', '.join(f'{r[5]:.0f}' for r in rounds)} "
          f"env steps/s; ratio to dummy {' and '.join(f'{r[4] / r[0]:.2f}' for r in rounds)} on dummy, "
          f"{' and '.join(f'{r[5] / r[0]:.2f}' for r in rounds)} on batched")
    print("3. the learner's share on the batched env, per env step (us):")
    print(f"   {'n_envs':>6} {'n_steps':>7} {'steps/s':>8} {'env':>6} {'update':>7} {'rest':>6}")
    for n_envs in table_envs:
        t = split(args.config, args.rollouts, "batched", n_envs)
        k = t["steps"]
        model, venv = _build(args.config, "batched", n_envs=n_envs)
        n_steps = model.n_steps
        venv.close()
        print(f"   {n_envs:>6} {n_steps:>7} {k / t['wall_s']:>8.0f} {1e6 * t['env_s'] / k:>6.0f} "
              f"{1e6 * t['update_s'] / k:>7.0f} {1e6 * t['rest_s'] / k:>6.0f}")


if __name__ == "__main__":
    main()
