"""The batched env equals N single envs bit for bit (Gymnasium's SyncVectorEnv of the same
keywords), terminations mid-batch and autoreset included; SB3's threaded VecEnv equals its
DummyVecEnv; bad inputs are refused by name."""

import gymnasium as gym
import numpy as np
import pytest

import cspr_gym  # noqa: F401
from cspr_gym.envs.vector import CsprVectorEnv
from cspr_gym.training.runs import ThreadedVecEnv

SHORT = {"transition_periods": 3, "periods": 1}  # 491 steps: the shortest feasible episode


def _benchmark(script: str):
    """A script of benchmarks/, imported as a module (its main() not run)."""
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / script
    spec = importlib.util.spec_from_file_location(script.removesuffix(".py"), path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _assert_infos_equal(a: dict, b: dict, where: str) -> None:
    assert set(a) == set(b), (where, set(a) ^ set(b))
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, dict):
            _assert_infos_equal(x, y, f"{where}.{key}")
        elif np.asarray(x).dtype == object:
            assert len(x) == len(y), (where, key)
            for u, v in zip(x, y):
                assert (u is None and v is None) or np.array_equal(np.asarray(u), np.asarray(v)), (where, key, u, v)
        else:
            assert np.asarray(x).dtype == np.asarray(y).dtype, (where, key, np.asarray(x).dtype, np.asarray(y).dtype)
            assert np.array_equal(np.asarray(x), np.asarray(y)), (where, key, x, y)


def _run_pair(env_id: str, kwargs: dict, n: int, steps: int, action_scale: float, seed: int = 3,
              reset_options=None, autoreset_mode=None) -> int:
    """Both vectorisations side by side, the same actions; returns how many copies ended."""
    modes = {} if autoreset_mode is None else {"vector_kwargs": {"autoreset_mode": autoreset_mode}}
    batched = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs,
                           **({} if autoreset_mode is None else {"autoreset_mode": autoreset_mode}))
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", **modes, **kwargs)
    assert isinstance(batched.unwrapped, CsprVectorEnv)
    assert batched.single_observation_space == sync.single_observation_space
    assert batched.single_action_space == sync.single_action_space
    ob, ib = batched.reset(seed=seed, options=reset_options)
    os_, is_ = sync.reset(seed=seed, options=reset_options)
    assert np.array_equal(ob, os_)
    _assert_infos_equal(ib, is_, "reset")
    rng = np.random.default_rng(seed)
    ended = 0
    for k in range(steps):
        a = rng.uniform(-action_scale, action_scale, (n, 6)).astype(np.float32)
        rb = batched.step(a)
        rs = sync.step(a)
        for name, x, y in zip(("obs", "reward", "terminated", "truncated"), rb[:4], rs[:4]):
            assert x.dtype == y.dtype and np.array_equal(x, y), (k, name)
        _assert_infos_equal(rb[4], rs[4], f"step {k}")
        ended += int(np.sum(rb[2] | rb[3]))
    batched.close()
    sync.close()
    return ended


@pytest.mark.parametrize("env_id, kwargs", [
    ("cspr_gym/Ellipse-v0", {}),
    ("cspr_gym/Combined-v0", {"base_controller": "task_pi"}),
    ("cspr_gym/Ellipse-v0", {"base_controller": "repetitive", "fidelity": "ideal", "randomize": False}),
])
def test_batched_env_equals_sync_vector_env_bit_for_bit_through_truncation_and_autoreset(env_id, kwargs):
    steps = gym.make(env_id, **SHORT).unwrapped.n_steps
    ended = _run_pair(env_id, {**SHORT, **kwargs}, n=3, steps=steps + 20, action_scale=0.3)
    assert ended >= 3  # every copy ended and was reset


# every keyword that changes what a step computes, a few at a time (SHORT episodes; a tight
# divergence limit ends copies at different steps, so resets fall mid-batch)
KEYWORD_CASES = [
    ("cspr_gym/Ellipse-v0", {"observe_last_period": True, "preview_steps": [1, 5], "action_delay_steps": 2}),
    ("cspr_gym/Ellipse-v0", {"w_tension_margin": 0.5, "tension_margin_N": 2.0, "residual_tension_floor_N": 0.5,
                             "residual_scale": 0.5, "w_action_rate": 0.3, "max_slack_s": 0.05}),
    ("cspr_gym/Ellipse-v0", {"trajectory_distribution": {"mu1": [0.6, 1.2], "alpha": [0.0, 3.14159]},
                             "base_controller": "task_pi"}),
    ("cspr_gym/Ellipse-v0", {"elasticity": False, "pulleys": False, "position_noise_mm": 1.0,
                             "base_controller": "repetitive", "base_controller_kwargs": {"smoothing": 1.0}}),
    ("cspr_gym/Ellipse-v0", {"fidelity": "ideal", "randomize": False, "control_rate_hz": 25.0,
                             "divergence_mm": 6.0}),
    ("cspr_gym/Ellipse-v0", {"plant_seeds": "validation", "randomization": {"EA": [0.5, 1.5]},
                             "divergence_mm": 6.0}),
]


@pytest.mark.parametrize("env_id, kwargs", KEYWORD_CASES)
def test_batched_env_equals_sync_vector_env_for_every_keyword(env_id, kwargs):
    assert _run_pair(env_id, {**SHORT, **kwargs}, n=3, steps=520, action_scale=0.6) >= 3


def test_batched_env_on_the_ilc_base_equals_sync_vector_env():
    """The ILC's shipped table fits the combined recipe's own episode (not SHORT's)."""
    kwargs = {"base_controller": "ilc", "residual_scale": 0.2, "divergence_mm": 4.0}
    assert _run_pair("cspr_gym/Combined-v1", kwargs, n=3, steps=150, action_scale=1.0) >= 3


@pytest.mark.parametrize("mode", ["same_step", "disabled"])
def test_autoreset_modes_same_step_and_disabled_equal_sync_vector_env(mode):
    from gymnasium.vector import AutoresetMode

    kwargs = {**SHORT, "divergence_mm": 4.0}
    if mode == "same_step":
        assert _run_pair("cspr_gym/Ellipse-v0", kwargs, n=3, steps=120, action_scale=1.0,
                         autoreset_mode=AutoresetMode.SAME_STEP) >= 3
        return
    venv = gym.make_vec("cspr_gym/Ellipse-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode=AutoresetMode.DISABLED, **kwargs)
    sync = gym.make_vec("cspr_gym/Ellipse-v0", num_envs=2, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED}, **kwargs)
    for v in (venv, sync):
        v.reset(seed=1)
    ones = np.ones((2, 6), np.float32)
    for _ in range(200):
        rb, rs = venv.step(ones), sync.step(ones)
        for x, y in zip(rb[:4], rs[:4]):
            assert np.array_equal(x, y)
        _assert_infos_equal(rb[4], rs[4], "disabled")
        if (rb[2] | rb[3]).any():
            break
    assert (rb[2] | rb[3]).any()
    with pytest.raises(RuntimeError, match="autoreset_mode DISABLED"):
        venv.step(ones)
    done = rb[2] | rb[3]
    ob, _ = venv.reset(options={"reset_mask": done})
    os_, _ = sync.reset(options={"reset_mask": done})
    assert np.array_equal(ob, os_)
    rb, rs = venv.step(ones), sync.step(ones)
    assert np.array_equal(rb[0], rs[0]) and np.array_equal(rb[1], rs[1])
    venv.close()
    sync.close()


def test_a_copy_that_raises_stops_the_batch_and_the_threads_end_at_close():
    from cspr_gym.envs.vector import Stepper

    stepper = Stepper(5, 2)
    seen = []

    def fn(i):
        if i == 3:
            raise ValueError("copy 3 failed")
        seen.append(i)

    with pytest.raises(ValueError, match="copy 3 failed"):
        stepper.run(fn)
    assert sorted(seen) == [0, 1, 2, 4]  # the other copies stepped; the error came out of the worker
    stepper.run(lambda i: seen.append(10 + i))
    assert sorted(seen[4:]) == [10, 11, 12, 13, 14]
    stepper.close()
    assert not any(t.is_alive() for t in stepper._threads)
    with pytest.raises(RuntimeError, match="close"):
        stepper.run(fn)
    stepper.close()  # again: harmless
    import gc
    import threading

    forgotten = Stepper(3, 2)  # never closed: collected, it ends its thread
    forgotten.run(lambda i: None)
    names = {t.name for t in forgotten._threads}
    del forgotten
    gc.collect()
    assert not names & {t.name for t in threading.enumerate() if t.is_alive()}


def _compiled_batch_copies(n: int):
    """n copies and n single envs beside them, reset alike, and the copies' held arguments."""
    from cspr_gym.envs.vector import HeldArguments

    copies = [gym.make("cspr_gym/Ellipse-v0", **SHORT, base_controller="task_pi").unwrapped for _ in range(n)]
    singles = [gym.make("cspr_gym/Ellipse-v0", **SHORT, base_controller="task_pi").unwrapped for _ in range(n)]
    for i in range(n):
        copies[i].reset(seed=i)
        singles[i].reset(seed=i)
    return copies, singles, HeldArguments(copies)


def test_advance_copies_steps_each_unclaimed_copy_once_as_its_own_env_would():
    """Threads share a batch through the claimed array: a copy whose slot is taken (by another
    thread, or -1: it resets) is not stepped again; one that is free is stepped exactly as its
    env's own step (its noise drawn from its own generator, also one set since its reset), and
    its slot then names who stepped it."""
    from cspr_gym.envs.vector import advance_copies

    n = 4
    copies, singles, holder = _compiled_batch_copies(n)
    rng = np.random.default_rng(1)
    obs, draws = np.zeros((n, copies[0].obs_dim), np.float32), np.zeros((n, 18))
    rows, codes = np.zeros((n, copies[0]._row.shape[0])), np.zeros(n, np.int64)
    for step in range(4):
        if step == 3:  # a generator set without a reset: the next batch draws from it
            for env in (copies[0], singles[0]):
                env.np_random = np.random.default_rng(9)
        held, actions = holder.current(), rng.uniform(-1, 1, (n, 6))
        claimed = np.array([0, -1, 0, 0], np.int64)  # copy 1 is not to step
        advance_copies(np.array([2, 0], np.int64), claimed, 1, held, actions, obs, rows, draws, codes)
        advance_copies(np.array([3, 2, 1, 0], np.int64), claimed, 2, held, actions, obs, rows, draws, codes)
        assert claimed.tolist() == [1, -1, 1, 2]
        for i in (0, 2, 3):  # each env's own step, its noise drawn from its own generator
            o, row = np.empty(copies[0].obs_dim, np.float32), np.zeros_like(rows[i])
            assert singles[i].advance(actions[i], o, row) is None
            assert np.array_equal(o, obs[i]) and np.array_equal(row, rows[i]), (step, i)
            assert copies[i]._k == singles[i]._k == step + 1 and copies[i].base.k == singles[i].base.k
    assert copies[1]._k == 0  # never stepped


def test_compiled_batches_step_every_copy_once_on_the_arrays_of_the_batch():
    """Stepper.run_compiled: the workers step their shares in their compiled loop, on the arrays
    bound to them; each batch steps every free copy exactly once, as its own env would, also
    when new arrays come (the workers take them), after the workers fell asleep (batches far
    apart), and when the calling thread's spin runs out before a worker is done (it looks
    again every WAKE_S: a worker's compiled loop tells no condition)."""
    import threading
    import time

    from cspr_gym.envs.vector import Stepper

    n = 4
    copies, singles, holder = _compiled_batch_copies(n)
    stepper = Stepper(n, 2)
    rng = np.random.default_rng(1)
    actions = np.zeros((n, 6))

    def arrays():  # a batch's arrays, kept from batch to batch (new ones are bound anew)
        return (np.zeros(n, np.int64), np.zeros((n, copies[0].obs_dim), np.float32),
                np.zeros((n, copies[0]._row.shape[0])), np.zeros((n, 18)), np.zeros(n, np.int64))

    first, second = arrays(), arrays()
    # batches back to back keep the worker in its compiled loop (it spins twice the last gap)
    plan = ([(first, None)] * 3 + [(second, None), (first, None)] + [(first, None)] * 2 + [(first, "asleep")]
            + [(first, None)] * 3 + [(first, "wait runs out")] * 3 + [(second, None)] * 3
            + [(second, "wait runs out")] * 2)
    wanted, got = [], []

    def batches():  # each batch's single-env steps before it, so that batches come evenly apart
        for (claimed, obs, rows, draws, codes), how in plan:
            free = [1] if how == "wait runs out" else [0, 1, 2, 3]
            actions[...] = rng.uniform(-1, 1, (n, 6))
            ref = {i: (np.empty(copies[0].obs_dim, np.float32), np.zeros(rows.shape[1])) for i in free}
            for i in free:
                assert singles[i].advance(actions[i], *ref[i]) is None
            wanted.append(ref)
            obs[:], rows[:] = -7.0, -7.0  # what a copy that did not step would leave
            # "wait runs out": only the worker's first copy is to step, and the calling thread waits
            # for it (or takes it, where the worker is slow to wake)
            claimed[:] = [0 if i in free else -1 for i in range(n)]
            if how == "asleep":
                time.sleep(0.05)  # far apart: the worker sleeps, and the batch wakes it
            stepper._wait_spins = 0 if how == "wait runs out" else wait_spins
            stepper.run_compiled(claimed, holder.current(), actions, obs, rows, draws, codes)
            got.append((claimed.copy(), obs.copy(), rows.copy()))

    wait_spins = stepper._wait_spins
    caller = threading.Thread(target=batches, daemon=True)
    caller.start()
    caller.join(timeout=120)
    assert not caller.is_alive(), f"batch {len(got)} of {len(plan)} did not come back"
    assert len(got) == len(plan)
    for step, (ref, (claimed, obs, rows)) in enumerate(zip(wanted, got)):
        assert all(claimed[i] in (1, 2) for i in ref), (step, claimed)  # each free copy stepped once
        for i in range(n):
            if i not in ref:
                assert claimed[i] == -1 and (obs[i] == -7.0).all(), (step, i)
            else:  # as its own env would
                assert np.array_equal(ref[i][0], obs[i]) and np.array_equal(ref[i][1], rows[i]), (step, i)
    waits = sum(how == "wait runs out" for _, how in plan)
    assert [c._k for c in copies] == [s._k for s in singles] == [len(plan) - waits, len(plan)] + [len(plan) - waits] * 2
    stepper.close()
    assert not any(t.is_alive() for t in stepper._threads)


def test_an_idle_stepper_takes_no_core_after_compiled_batches():
    """After compiled batches back to back, none for a while: the workers' compiled loop gives up
    its spin and they sleep (an idle batched env burns no CPU between a training run's rollouts)."""
    import time

    from cspr_gym.envs.vector import Stepper

    n = 2
    copies, _, holder = _compiled_batch_copies(n)
    stepper = Stepper(n, 2)
    obs, rows = np.zeros((n, copies[0].obs_dim), np.float32), np.zeros((n, copies[0]._row.shape[0]))
    args = (holder.current(), np.zeros((n, 6)), obs, rows, np.zeros((n, 18)), np.zeros(n, np.int64))
    claimed = np.zeros(n, np.int64)
    for _ in range(20):  # back to back: the worker waits in its compiled loop, spinning
        claimed[:] = 0
        stepper.run_compiled(claimed, *args)
    time.sleep(0.05)  # then none for a while: its spin runs out, and it sleeps
    c0, t0 = time.process_time(), time.perf_counter()
    time.sleep(0.5)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    stepper.close()
    assert cpu < 0.1 * wall, (cpu, wall)  # a worker spinning all along would take about the whole wall time


def test_only_copies_whose_episodes_end_take_python_of_their_own(monkeypatch):
    """A batch's common path is one compiled call per thread: a copy's Python (after_advance)
    runs only in the step that ends its episode (or logs MuJoCo's warnings), and a copy's own
    advance() never runs."""
    from cspr_gym.envs.tracking import CsprTrackingEnv

    calls = []
    after = CsprTrackingEnv.after_advance
    monkeypatch.setattr(CsprTrackingEnv, "after_advance", lambda self, code, row: calls.append(self) or after(
        self, code, row))
    monkeypatch.setattr(CsprTrackingEnv, "advance", lambda *a, **k: pytest.fail("a copy's own advance() ran"))
    kwargs = {**SHORT, "divergence_mm": 4.0}
    venv = gym.make_vec("cspr_gym/Ellipse-v0", num_envs=4, vectorization_mode="vector_entry_point", **kwargs)
    venv.reset(seed=3)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(120):
        _, _, term, trunc, _ = venv.step(rng.uniform(-1, 1, (4, 6)).astype(np.float32))
        ended += int(np.sum(term | trunc))
        assert len(calls) == ended
    assert ended >= 4  # copies ended at different steps, and were reset
    venv.close()


def test_terminations_mid_batch_are_equal_and_autoreset_as_gymnasium_does():
    """A tight divergence limit and large actions end copies at different steps."""
    kwargs = {**SHORT, "divergence_mm": 4.0}
    assert _run_pair("cspr_gym/Ellipse-v0", kwargs, n=4, steps=200, action_scale=1.0) >= 4


def test_per_copy_plant_seeds_in_reset_options():
    seeds = [1_000_003, 1_000_001]
    venv = gym.make_vec("cspr_gym/Ellipse-v0", num_envs=2, vectorization_mode="vector_entry_point", **SHORT)
    _, info = venv.reset(seed=0, options={"plant_seed": seeds})
    assert list(info["plant_seed"]) == seeds
    single = gym.make("cspr_gym/Ellipse-v0", **SHORT).unwrapped
    for i, s in enumerate(seeds):
        obs, _ = single.reset(seed=i, options={"plant_seed": s})
        assert np.array_equal(venv.unwrapped._env_obs[i], obs)
    venv.close()


def test_sb3_threaded_vec_env_equals_dummy_vec_env():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    kwargs = {**SHORT, "divergence_mm": 6.0, "base_controller": "task_pi", "observe_last_period": True}
    envs = [make_vec_env("cspr_gym:cspr_gym/Ellipse-v0", n_envs=3, seed=5, env_kwargs=kwargs, vec_env_cls=cls)
            for cls in (ThreadedVecEnv, DummyVecEnv)]
    assert isinstance(envs[0], ThreadedVecEnv) and envs[0]._direct  # the batched step, not the wrappers
    obs = [e.reset() for e in envs]
    assert np.array_equal(*obs)
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(300):
        a = rng.uniform(-1, 1, (3, 6)).astype(np.float32)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = (e.step(a) for e in envs)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        for x, y in zip(i1, i2):
            assert set(x) == set(y)
            for key in x:
                if key == "episode":  # Monitor's record: its wall-clock "t" differs, its return and length not
                    assert (x[key]["r"], x[key]["l"]) == (y[key]["r"], y[key]["l"])
                else:
                    assert np.array_equal(np.asarray(x[key]), np.asarray(y[key])), key
        dones += int(d1.sum())
    assert dones >= 3
    for m1, m2 in zip(*(e.envs for e in envs)):  # Monitor's own record, kept by monitor_step
        assert (m1.episode_returns, m1.episode_lengths, m1.total_steps, m1.rewards) == (
            m2.episode_returns, m2.episode_lengths, m2.total_steps, m2.rewards)
    for e in envs:
        e.close()


def test_the_batched_env_refuses_a_step_before_reset():
    venv = gym.make_vec("cspr_gym/Ellipse-v0", num_envs=3, vectorization_mode="vector_entry_point", **SHORT)
    actions = np.zeros((3, 6), np.float32)
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\) of copies \[0, 1, 2\]"):
        venv.step(actions)
    venv.reset(seed=0, options={"reset_mask": np.array([True, False, True])})
    with pytest.raises(RuntimeError, match=r"before reset\(\) of copies \[1\]; call reset\(\) first"):
        venv.step(actions)
    venv.reset(seed=0)
    venv.step(actions)  # every copy reset: it steps
    venv.close()


def test_sb3_threaded_vec_env_refuses_a_step_before_reset():
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env("cspr_gym:cspr_gym/Ellipse-v0", n_envs=2, env_kwargs=SHORT, vec_env_cls=ThreadedVecEnv)
    venv._stepped_once[:] = True  # past the wrappers' first step: the batched step itself
    with pytest.raises(RuntimeError, match=r"env 0: step\(\) called before reset\(\); call reset\(\)"):
        venv.step(np.zeros((2, 6), np.float32))
    venv.close()


def test_cspr_train_with_vec_env_batched(tmp_path):
    import json

    from conftest import TINY

    from cspr_gym.training.train import train

    cfg = tmp_path / "batched.yaml"
    cfg.write_text(TINY.replace("n_envs: 1", "n_envs: 2").replace("cspr:\n", "cspr:\n  vec_env: batched\n"))
    run = train(str(cfg), timesteps=512, out=str(tmp_path / "run"), progress_bar=False)
    meta = json.loads((run / "agent.json").read_text())
    assert meta["vec_env"] == "batched" and meta["n_envs"] == 2 and meta["num_timesteps"] == 512
    from cspr_gym.envs.vector import default_threads

    assert meta["vec_env_threads"] == default_threads(2)  # one per core this process may use, at most one per env
    assert (run / "best" / "agent.json").is_file()


def test_a_training_run_on_the_batched_env_is_the_dummy_run_bit_for_bit(tmp_path):
    """vec_env batched changes a run's speed, not its result: the same config trained on SB3's
    DummyVecEnv and on the batched env (2 envs, an episode end and a validation inside) ends
    with the same weights, normalisation and validation record."""
    import json

    import torch
    from conftest import TINY

    from cspr_gym.training.train import train

    runs = {}
    for vec in ("dummy", "batched"):
        cfg = tmp_path / f"{vec}.yaml"
        cfg.write_text(TINY.replace("n_envs: 1", "n_envs: 2").replace("cspr:\n", f"cspr:\n  vec_env: {vec}\n"))
        runs[vec] = train(str(cfg), timesteps=1024, out=str(tmp_path / vec), progress_bar=False)
    from stable_baselines3 import PPO

    a, b = (PPO.load(run / "model.zip", device="cpu").policy.state_dict() for run in runs.values())
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    for name in ("vecnormalize.npz", "eval/evaluations.npz"):
        x, y = (np.load(run / name) for run in runs.values())
        assert x.files == y.files and all(np.array_equal(x[k], y[k]) for k in x.files if k != "wall_time_s"), name
    curves = [[line.split(",") for line in (run / "learning_curve.csv").read_text().splitlines()]
              for run in runs.values()]
    wall = curves[0][0].index("wall_time_s")
    assert len(curves[0]) >= 3 and [[c for j, c in enumerate(row) if j != wall] for row in curves[0]] == [
        [c for j, c in enumerate(row) if j != wall] for row in curves[1]]  # the validations' figures
    records = [json.loads((run / "agent.json").read_text()) for run in runs.values()]
    assert (records[0]["vec_env"], records[1]["vec_env"]) == ("dummy", "batched")


@pytest.mark.parametrize("argv, message", [
    (["--rollouts", "0"], "--rollouts must be a whole number >= 1; got 0"),
    (["--out", "EXISTS"], "exists; name a folder for this script to make"),
    (["--configs", "NO_VEC_ENV", "--out", "NEW"], "no cspr.vec_env line to set"),
])
def test_train_configs_refuses_bad_arguments_by_name(tmp_path, monkeypatch, argv, message):
    import sys

    module = _benchmark("train_configs.py")
    (tmp_path / "given").mkdir()
    bare = tmp_path / "given" / "bare.yaml"
    bare.write_text("cspr_gym/Ellipse-v0:\n  n_steps: 8\ncspr:\n  seed: 0\n")
    names = {"EXISTS": str(tmp_path), "NO_VEC_ENV": str(bare), "NEW": str(tmp_path / "new")}
    argv = [names.get(a, a) for a in argv]
    monkeypatch.setattr(sys, "argv", ["train_configs.py", *argv])
    with pytest.raises(SystemExit, match=message.replace("(", r"\(")):
        module.main()
    assert [p.name for p in tmp_path.iterdir()] == ["given"]  # nothing written


@pytest.fixture(scope="module")
def venv():
    v = gym.make_vec("cspr_gym/Ellipse-v0", num_envs=2, vectorization_mode="vector_entry_point", **SHORT)
    v.reset(seed=0)
    yield v
    v.close()


@pytest.mark.parametrize("actions, name, value", [
    (np.zeros((2, 5)), "actions", "(2, 5)"),
    (np.zeros(6), "actions", "(6,)"),
    (np.zeros((3, 6)), "actions", "(3, 6)"),
    (np.array([["a"] * 6] * 2), "actions", "dtype <U1"),
    (np.array([[0, 0, 0, 0, 0, 0], [0, 0, 2.0, 0, 0, 0]]), "action", "[0.0, 0.0, 2.0, 0.0, 0.0, 0.0]"),
    (np.array([[0, 0, 0, 0, 0, np.nan], [0] * 6]), "action", "finite"),
])
def test_bad_actions_are_refused_by_name(venv, actions, name, value):
    with pytest.raises(ValueError) as e:
        venv.step(actions)
    assert name in str(e.value) and value in str(e.value), str(e.value)


@pytest.mark.parametrize("call, name, value", [
    (lambda v: v.reset(seed=0, options={"plant_seed": [1, 2, 3]}), "plant_seed", "got 3"),
    (lambda v: v.reset(seed=0, options={"plant_seed": [1, -2]}), "plant_seed", "-2"),
    (lambda v: v.reset(seed=0, options={"plant_seed": [1, 2.5]}), "plant_seed", "2.5"),
    (lambda v: v.reset(seed=[1, 2, 3]), "seed", "num_envs"),
])
def test_bad_reset_options_are_refused_by_name(venv, call, name, value):
    with pytest.raises(ValueError) as e:
        call(venv)
    assert name in str(e.value) and value in str(e.value), str(e.value)


@pytest.mark.parametrize("kwargs, name, value", [
    ({"num_envs": 0}, "num_envs", "0"),
    ({"num_envs": 2.0}, "num_envs", "2.0"),
    ({"num_envs": 10**6}, "num_envs", "1000000"),
    ({"num_envs": 2, "n_threads": 3}, "n_threads", "3"),
    ({"num_envs": 2, "periods": 0}, "periods", "0"),
    ({"num_envs": 2, "physics_dt": 0.0007}, "physics_dt", "0.0007"),
])
def test_bad_batched_env_keywords_are_refused_by_name(kwargs, name, value):
    with pytest.raises(ValueError) as e:
        CsprVectorEnv(**kwargs)
    assert name in str(e.value) and value in str(e.value), str(e.value)


def test_an_idle_stepper_takes_no_core():
    """Between batches far apart (a learner's update, say) the workers sleep straight away
    (worker_spins): an idle stepper burns no CPU."""
    import time

    from cspr_gym.envs.vector import Stepper

    stepper = Stepper(4, 2)
    for _ in range(5):
        stepper.run(lambda i: None)
        time.sleep(0.02)  # batches far apart
    c0, t0 = time.process_time(), time.perf_counter()
    time.sleep(0.5)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    stepper.close()
    assert cpu < 0.1 * wall, (cpu, wall)  # a worker spinning all along would take about the whole wall time


def test_a_worker_spins_while_batches_come_close_together_and_sleeps_when_far_apart():
    """worker_spins: a gap of 1 ms (a learner's inference between two training steps) is waited
    for spinning, twice as long; a gap of SPIN_LIMIT_S or more (an update, an idle env) asleep."""
    from cspr_gym.envs.vector import SPIN_LIMIT_S, SPINS, _spin_seconds, worker_spins

    per_read = _spin_seconds() / SPINS
    assert worker_spins(0.0) == SPINS  # back to back: the shortest spin
    assert worker_spins(0.001) * per_read == pytest.approx(0.002, rel=0.01)
    assert worker_spins(0.9 * SPIN_LIMIT_S) * per_read == pytest.approx(SPIN_LIMIT_S, rel=0.01)  # at most the limit
    assert worker_spins(SPIN_LIMIT_S) == 0 and worker_spins(0.02) == 0


@pytest.mark.parametrize("script, argv, message", [
    ("bench_env.py", ["--rounds", "0"], "--rounds must be a whole number >= 1; got 0"),
    ("bench_env.py", ["--num-envs", "8", "--round-steps", "4"],
     r"--round-steps must be a whole number >= 8 \(--num-envs\); got 4"),
    ("bench_env.py", ["--episodes", "0"], "--episodes must be a whole number >= 1; got 0"),
    ("profile_batch.py", ["--batches", "0"], "--batches must be a whole number >= 1; got 0"),
    ("profile_batch.py", ["--num-envs", "-1"], "--num-envs must be a whole number >= 1; got -1"),
    ("profile_batch.py", ["--base", "pid"], "--base must be one of feedforward, task_pi, repetitive, ilc; got 'pid'"),
    ("profile_batch.py", ["--cores", "2,x"], "--cores must be whole numbers >= 1, comma-separated; got '2,x'"),
    ("bench_cores.py", ["--rounds", "0"], "--rounds must be a whole number >= 1; got 0"),
    ("bench_cores.py", ["--ms", "0.5"], r"--ms must be a number of milliseconds in \[1, 10000\]; got 0.5"),
    ("bench_cores.py", ["--cores", "1"], r"--cores must be a whole number in \[2, 256\]; got 1"),
    ("bench_train.py", ["--rollouts", "0"], "--rollouts must be a whole number >= 1; got 0"),
    ("bench_train.py", ["--n-envs", "4,0"], "--n-envs must be whole numbers >= 1, comma-separated; got '4,0'"),
    ("bench_train.py", ["--n-envs", "4,x"], "--n-envs must be whole numbers >= 1, comma-separated; got '4,x'"),
    ("bench_lag.py", ["--rounds", "0"], "--rounds must be a whole number >= 1; got 0"),
    ("bench_lag.py", ["--rollouts", "-2"], "--rollouts must be a whole number >= 1; got -2"),
    ("bench_policy_lag.py", ["--rounds", "0"], "--rounds must be a whole number >= 1; got 0"),
    ("bench_policy_lag.py", ["--rollouts", "1"],
     r"--rollouts must be a whole number >= 2 \(a cycle after the first rollout\); got 1"),
    ("bench_policy_lag.py", ["--lagged-config", "configs/combined.yaml"],
     "--lagged-config 'configs/combined.yaml' has cspr.policy_lag 0; give a config with policy_lag: 1"),
    ("bench_policy_lag.py", ["--variants", "batched,fast"],
     r"--variants must name some of \['dummy', 'batched', 'lagged', 'short spin', 'nice', 'nice short'\]; "
     r"got 'batched,fast'"),
    ("bench_policy_lag.py", ["--also", "epochs5"], "--also 'epochs5': expected NAME=CONFIG with NAME new and at most "
     "10 characters"),
    ("bench_policy_lag.py", ["--also", "lagged=configs/combined.yaml"], "--also 'lagged=configs/combined.yaml': "
     "expected NAME=CONFIG with NAME new"),
    ("bench_policy_lag.py", ["--also", "e5=/nonexistent.yaml"],
     "--also 'e5=/nonexistent.yaml': no config file at '/nonexistent.yaml'"),
    ("pilot_lag.py", ["--out", "/nonexistent/pilot", "--steps", "0"], "--steps must be a whole number >= 1; got 0"),
    ("pilot_lag.py", ["--out", "/nonexistent/pilot", "--episodes", "1"],
     r"--episodes must be a whole number >= 2 \(a paired CI\); got 1"),
    ("pilot_lag.py", ["--out", "/nonexistent/pilot", "--seeds", "0,0"],
     "--seeds must be distinct whole numbers >= 0, comma-separated; got '0,0'"),
    ("pilot_lag.py", ["--out", "/"], "--out '/' exists; give a folder that does not exist yet"),
    ("bench_mujoco_rollout.py", ["--num-envs", "0"], "--num-envs must be a whole number >= 1; got 0"),
    ("bench_mujoco_rollout.py", ["--round-steps", "-1"], "--round-steps must be a whole number >= 1; got -1"),
    ("bench_learner.py", ["--rounds", "0"], "--rounds must be a whole number >= 1; got 0"),
    ("bench_learner.py", ["--calls", "-3"], "--calls must be a whole number >= 1; got -3"),
    ("soak_batched.py", ["--steps", "0"], "--steps must be a whole number >= 1; got 0"),
    ("soak_batched.py", ["--copies", "1"], r"--copies must be a whole number in \[2, 64\]; got 1"),
    ("soak_batched.py", ["--copies", "4", "--threads", "5"],
     r"--threads must be a whole number in \[2, --copies \(4\)\]; got 5"),
    ("soak_batched.py", ["--hang-s", "0.5"], r"--hang-s must be a number of seconds in \[1, 3600\]; got 0.5"),
    ("bench_spin.py", ["--round-steps", "0"], "--round-steps must be a whole number >= 1; got 0"),
    ("bench_spin.py", ["--gap-us", "-5"], r"--gap-us must be a number of microseconds in \[0, 1e6\]; got -5.0"),
    ("bench_memory.py", ["--copies", "1"], r"--copies must be a whole number in \[2, 256\]; got 1"),
    ("bench_evaluate.py", ["--workers", "1"], r"--workers must be a whole number in \[2, 256\]; got 1"),
    ("bench_evaluate.py", ["--workers", "2", "--rounds", "0"], "--rounds must be a whole number >= 1; got 0"),
])
def test_benchmarks_refuse_bad_arguments_by_name_before_any_work(monkeypatch, script, argv, message):
    import sys

    module = _benchmark(script)
    monkeypatch.setattr(sys, "argv", [script, *argv])
    with pytest.raises(SystemExit, match=message):
        module.main()


def test_bench_policy_lag_reads_the_lagged_config_only_where_a_lagged_variant_runs(monkeypatch):
    """With --variants dummy,batched a config without policy_lag 1 as --lagged-config is not
    refused: the rounds start (stood in for here), timing --config alone."""
    import sys

    module = _benchmark("bench_policy_lag.py")

    def first_run(config, vec_env, *rest):
        raise RuntimeError(f"a round started: {config} on {vec_env}")

    monkeypatch.setattr(module, "cycle_rate", first_run)
    monkeypatch.setattr(sys, "argv", ["bench_policy_lag.py", "--variants", "dummy,batched", "--lagged-config",
                                      "configs/combined.yaml", "--rounds", "1"])
    with pytest.raises(RuntimeError, match="a round started: configs/combined.yaml on dummy"):
        module.main()
    monkeypatch.setattr(sys, "argv", ["bench_policy_lag.py", "--variants", "dummy,nice", "--lagged-config",
                                      "configs/combined.yaml"])
    with pytest.raises(SystemExit, match="has cspr.policy_lag 0; give a config with policy_lag: 1"):
        module.main()


# torch's own deprecation, raised as the compile lever imports its compiler
@pytest.mark.filterwarnings("ignore:`torch.jit.script_method` is deprecated:DeprecationWarning")
def test_the_learners_levers_are_on_in_the_update_and_off_after_it():
    """bench_learner._Lever: Adam's path is set after the optimiser's state is loaded (a load
    brings the saved groups' foreach and fused back), numpy's tanh stands in for each tanh of the
    policy's networks while the lever is on, with torch's gradient (central differences), and
    everything is as before after it."""
    import types

    import torch

    module = _benchmark("bench_learner.py")
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Tanh(), torch.nn.Linear(4, 2), torch.nn.Tanh())
    policy = types.SimpleNamespace(mlp_extractor=torch.nn.Module(), optimizer=torch.optim.Adam(net.parameters()))
    policy.mlp_extractor.net = net
    model = types.SimpleNamespace(policy=policy)
    saved = policy.optimizer.state_dict()
    tanhs = [net[1], net[3]]
    with module._Lever(model, "all", 2) as on:
        assert on.update_threads == 2
        policy.optimizer.load_state_dict(saved)
        on.set_groups()
        assert all(g["fused"] is True and g["foreach"] is None for g in policy.optimizer.param_groups)
        assert not any(isinstance(m, torch.nn.Tanh) for m in net)
        x = torch.linspace(-3, 3, 12, dtype=torch.float64).reshape(4, 3)
        fast = net[1]
        y = fast(x.clone().requires_grad_())
        assert torch.allclose(y, torch.tanh(x), atol=1e-15)
        xg = x.clone().requires_grad_()
        fast(xg).sum().backward()
        h = 1e-6
        numeric = (torch.tanh(x + h) - torch.tanh(x - h)) / (2 * h)
        assert torch.allclose(xg.grad, numeric, atol=1e-8)
    assert [net[1], net[3]] == tanhs
    with module._Lever(model, "foreach", 2) as on:
        assert on.update_threads is None
        policy.optimizer.load_state_dict(saved)
        on.set_groups()
        assert all(g["foreach"] is True and g["fused"] is None for g in policy.optimizer.param_groups)
    with module._Lever(model, "none", 2) as on:
        on.set_groups()
        assert all(g["foreach"] is None and g["fused"] is None for g in policy.optimizer.param_groups)
    keys = set(policy.mlp_extractor.state_dict())
    with module._Lever(model, "compile", 2):
        assert policy.mlp_extractor._compiled_call_impl is not None and set(policy.mlp_extractor.state_dict()) == keys
    assert policy.mlp_extractor._compiled_call_impl is None


def _soak_batched():
    return _benchmark("soak_batched.py")


def test_a_short_soak_of_the_batched_envs_threads_finds_every_step_equal_to_one_threads():
    """benchmarks/soak_batched.py, short: the batched env and the SB3 adapter on 2 threads, with
    hostile actions and episodes that end every few dozen steps, equal step by step to one thread
    (and to DummyVecEnv)."""
    lines = []
    total = _soak_batched().soak(60, copies=3, threads=2, hang_s=120.0, log=lines.append)
    assert len(lines) == 6
    assert total["differ"] == 0 and total["steps"] == 6 * 60 * 3 and total["ends"] >= 10


def test_the_batched_soak_counts_a_side_that_differs(monkeypatch):
    """The soak's comparison sees a difference: the threaded side made with another reward scale."""
    import gymnasium as gym

    module = _soak_batched()
    make_vec = gym.make_vec

    def other_scale(env_id, n_threads=None, **kw):
        if n_threads != 1:
            kw["position_scale_mm"] = 16.0
        return make_vec(env_id, n_threads=n_threads, **kw)

    monkeypatch.setattr(module.gym, "make_vec", other_scale)
    dog = module.Watchdog(120.0)
    try:
        r = module.soak_vector("cspr_gym/Ellipse-v0", {}, 5, 2, 2, 0, dog)
    finally:
        dog.close()
    assert r["differ"] == 5


def test_the_batched_soaks_watchdog_ends_a_hung_process_and_names_where():
    import pathlib
    import subprocess
    import sys

    path = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "soak_batched.py"
    code = (f"import importlib.util, time; spec = importlib.util.spec_from_file_location('s', {str(path)!r}); "
            "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m); "
            "d = m.Watchdog(1.0); d.tick('case x step 7'); time.sleep(30)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 3
    assert "HANG: no step ended in 1 s, at case x step 7" in out.stdout


def test_the_ceilings_waiting_threads_raise_a_loads_error_and_do_not_hang():
    """bench_cores.WaitingThreads (bench_env.py's ceiling): loads run together on threads that wait
    for them; a load that raises is raised in the caller, and the threads still end."""
    module = _benchmark("bench_cores.py")
    ran = []

    def bad(n):
        raise RuntimeError(f"load failed at {n}")

    waiting = module.WaitingThreads([ran.append, ran.append])
    spans = waiting.run([0, 1], 3)
    assert ran == [3, 3] and len(spans) == 2 and all(t0 <= t1 for t0, t1 in spans)
    waiting.close()
    waiting = module.WaitingThreads([ran.append, bad])
    with pytest.raises(RuntimeError, match="load failed at 5"):
        waiting.ratio(5)
    waiting.close()
    assert not any(t.is_alive() for t in waiting._threads)


def test_why_a_pipelined_collector_would_be_another_learner():
    """bench_train's reason that a collector stepping half of the envs while the learner serves the
    other half cannot keep PPO's bits: VecNormalize normalises env 0 with statistics that env 1's
    observation moved (checked here by hand from its formula), and torch's draw of the policy's
    noise for 4 x 6 actions at once is not two draws of 2 x 6 (both of 2 x 6 one row at a time are)."""
    import torch

    bench = _benchmark("bench_train.py")
    assert bench.pipelining_changes_the_bits(4, 6) == (True, True)
    assert bench.pipelining_changes_the_bits(2, 6) == (True, False)  # 12 draws: torch's one-at-a-time path
    # VecNormalize's statistics by hand (Chan's parallel update of mean 0, var 1, count 1e-4 by the
    # batch), and env 0's normalised observation from them: env 1's observation moves it
    def env0(batch):
        n, c0 = len(batch), 1e-4
        delta = batch.mean(0)
        mean = delta * n / (c0 + n)
        var = (c0 + batch.var(0) * n + delta ** 2 * c0 * n / (c0 + n)) / (c0 + n)
        return np.clip((batch[0] - mean) / np.sqrt(var + 1e-8), -10, 10)

    x = np.array([[1.0, 2.0], [3.0, -1.0]])
    y = x.copy()
    y[1] += 1.0
    assert np.all(env0(x) != env0(y)) and np.array_equal(x[0], y[0])
    torch.manual_seed(0)
    a = torch.normal(torch.zeros(2, 6), torch.ones(2, 6))
    torch.manual_seed(0)
    b = torch.cat([torch.normal(torch.zeros(1, 6), torch.ones(1, 6)) for _ in range(2)])
    assert torch.equal(a, b)


def test_the_lagged_collector_acts_with_the_weights_from_before_the_update_beside_it():
    """bench_train.lagged_rollouts, the collector that overlaps the next rollout with the update: the
    log-probabilities each rollout stored are those of its actions under the learner's weights from
    before the update that ran beside it (a policy lag of one rollout), recomputed here by a policy of
    its own, and not those after that update; the model ends with the learner's policy."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    bench = _benchmark("bench_train.py")
    from stable_baselines3.common.env_util import make_vec_env

    model = PPO("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2, seed=0), n_steps=128, batch_size=64, n_epochs=2,
                learning_rate=1e-3, seed=0, device="cpu", policy_kwargs={"net_arch": {"pi": [32, 32], "vf": [32, 32]}})
    model.set_logger(Logger(None, []))
    learner = model.policy
    record = []
    assert bench.lagged_rollouts(model, 3, record) > 0
    assert len(record) == 3 and model.policy is learner
    probe = model.policy_class(model.observation_space, model.action_space, model.lr_schedule, **model.policy_kwargs)
    probe.set_training_mode(False)
    for data, before, after in record:
        obs = torch.as_tensor(data["observations"].reshape(-1, 3))
        actions = torch.as_tensor(data["actions"].reshape(-1, 1))
        stored = data["log_probs"].reshape(-1)
        logp = {}
        for name, weights in (("before", before), ("after", after)):
            probe.load_state_dict(weights)
            with torch.no_grad():
                logp[name] = probe.evaluate_actions(obs, actions)[1].numpy()
        assert np.allclose(logp["before"], stored, rtol=0, atol=1e-5), np.abs(logp["before"] - stored).max()
        assert np.abs(logp["after"] - stored).max() > 1e-3
    for k, v in learner.state_dict().items():
        assert torch.equal(v, record[-1][2][k])


@pytest.mark.parametrize("ent_coef", [0.0, 0.01])
def test_the_branches_lever_gives_ppos_update_bit_for_bit(ent_coef):
    """bench_learner.branch_train (the actor's and the critic's forward and backward passes at
    once, on two threads) ends with the weights and Adam's state that SB3's PPO.train gives from
    the same start and minibatch order, bit for bit; and it refuses a PPO it does not compute."""
    import copy
    from concurrent.futures import ThreadPoolExecutor

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    module = _benchmark("bench_learner.py")
    model = PPO("MlpPolicy", "Pendulum-v1", n_steps=256, batch_size=64, n_epochs=2, ent_coef=ent_coef, seed=0,
                device="cpu", policy_kwargs={"net_arch": {"pi": [32, 32], "vf": [32, 32]}})
    model.set_logger(Logger(None, []))
    model.learn(256)  # a rollout in the buffer
    start = (copy.deepcopy(model.policy.state_dict()), copy.deepcopy(model.policy.optimizer.state_dict()))
    ends = []
    with ThreadPoolExecutor(1) as pool:
        for update in (model.train, lambda: module.branch_train(model, pool)):
            model.policy.load_state_dict(start[0])
            model.policy.optimizer.load_state_dict(copy.deepcopy(start[1]))
            before = torch.cat([p.detach().flatten() for p in model.policy.parameters()])
            np.random.seed(0)  # the minibatch order
            update()
            adam = model.policy.optimizer.state_dict()["state"]
            ends.append((torch.cat([p.detach().flatten() for p in model.policy.parameters()]),
                         torch.cat([s[k].flatten() for s in adam.values() for k in ("exp_avg", "exp_avg_sq")])))
        assert not torch.equal(ends[0][0], before)  # it learned
        assert torch.equal(ends[0][0], ends[1][0]) and torch.equal(ends[0][1], ends[1][1])
        model.clip_range_vf = lambda _: 0.2
        with pytest.raises(ValueError, match="only PPO without clip_range_vf and target_kl"):
            module.branch_train(model, pool)
        apart = PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64, device="cpu",
                    policy_kwargs={"share_features_extractor": False})
        with pytest.raises(ValueError, match="features extractor has parameters, or pi and vf have one each"):
            module.branch_train(apart, pool)


def test_the_process_lagged_learner_makes_ppos_update_of_the_rollout_it_is_sent(tmp_path, monkeypatch):
    """bench_train.process_lagged_rollouts, its update in a process of its own: the weights it
    sends back after the first rollout are, bit for bit, PPO.train's in this process from the
    same weights, Adam state and numpy seed on the rollout it was sent; each rollout was filled
    with the weights from before the update beside it, and the model ends with the last update's."""
    import copy
    import pathlib

    import torch
    from conftest import TINY

    monkeypatch.syspath_prepend(str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_train as bench  # by name: the learner process imports it

    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    model, venv = bench._build(str(cfg), "dummy", seed=3)
    model.learn(256)  # Adam has moments to send
    start = (copy.deepcopy(model.policy.state_dict()), copy.deepcopy(model.policy.optimizer.state_dict()))
    record = []
    assert bench.process_lagged_rollouts(model, 2, str(cfg), 3, record=record) > 0
    venv.close()
    assert len(record) == 2
    for k, v in start[0].items():  # the first rollout: filled with the starting weights
        assert torch.equal(record[0][1][k], v)
    for k, v in record[0][2].items():  # the second: with the first update's, not the second's
        assert torch.equal(record[1][1][k], v)
    assert any(not torch.equal(record[1][2][k], v) for k, v in record[0][2].items())
    for k, v in model.policy.state_dict().items():
        assert torch.equal(v, record[1][2][k])
    here, here_env = bench._build(str(cfg), "dummy", seed=3)  # as the learner process built its own
    here_env.close()
    here.policy.load_state_dict(start[0])
    here.policy.optimizer.load_state_dict(start[1])
    buffer = here.rollout_buffer
    for name, value in record[0][0].items():
        getattr(buffer, name)[...] = value
    buffer.full, buffer.pos = True, buffer.buffer_size
    here.train()
    for k, v in here.policy.state_dict().items():
        assert torch.equal(v, record[0][2][k]), k
