"""Run folders, as `cspr train` writes them: the vectorised envs a run steps, its checkpoints,
its validation record and learning curve, and its clock. The trainer (train.py), its callbacks
(callbacks.py), `cspr ship` (agents.py) and the sweeps read and write runs through this module.

Run folder:
    config.yaml             the config, as given
    run.json                the seed of the run (a --seed override included), kept by every resume
    progress.json           steps and active wall time over every segment (rewritten each rollout)
    checkpoint/             state.json naming the newest complete model/normalisation pair (and
                            an off-policy learner's replay buffer, replay_buffer_STEPS.npz), and
                            whether an interrupt cut the evaluation at its step short (validation_due)
    eval/evaluations.npz    every validation evaluation of every segment
    best/                   the best validation model of the whole run (an agent folder)
    tb/                     TensorBoard logs
    agent files             the last model (model.zip, vecnormalize.npz, agent.json)
"""

from __future__ import annotations

import math
import os
import pathlib
import platform
import time

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from cspr_gym.core.atomic import TEMP_PREFIX, atomic_json, atomic_write
from cspr_gym.core.files import check_named_file, load_npz, read_json
from cspr_gym.core.outputs import RUN_MARKERS
from cspr_gym.envs.tracking import R_REWARD, R_TRUNCATED, ROW, CsprTrackingEnv
from cspr_gym.envs.vector import (
    HeldArguments,
    Stepper,
    advance_copies,
    check_actions,
    check_batch_memory,
    default_threads,
)
from cspr_gym.training.agent_files import NormStats, save_model

PROGRESS = "progress.json"
RUN = "run.json"  # what the command line gave the first segment (its seed), which config.yaml does not hold


EVALUATIONS = ("eval", "evaluations.npz")


VALIDATION_NOISE_SEED = 10_000  # the validation episodes' seed offset: the same plants at every evaluation


# RUN_MARKERS (what only a training run's folder holds) is core/outputs.py's, the writing rule's


def machine() -> str:
    """The machine a run was made on, for its record."""
    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, " \
           f"Python {platform.python_version()}"


RECORDED_PACKAGES = ("cspr_gym", "numpy", "numba", "mujoco", "gymnasium", "torch", "stable_baselines3", "sb3_contrib")


def versions() -> dict:
    """What a run's bits depend on besides its config and seed, for its record: the installed
    versions of RECORDED_PACKAGES (None for one not installed) and, where cspr_gym runs from a git
    checkout, its commit and whether tracked files differ from it ("cspr_gym_commit",
    "cspr_gym_modified"; None where git cannot tell within 5 s). The env's last bits have changed
    between cspr_gym commits (10868ce, a compiled step), and a training run diverges from such a
    difference: the same config and seed on another commit or library is another run."""
    import subprocess
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in RECORDED_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    root = pathlib.Path(__file__).resolve().parents[2]  # the folder cspr_gym/ is in

    def git(*args):
        try:
            r = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=5)
        except (OSError, subprocess.SubprocessError):
            return None
        return r.stdout.strip() if r.returncode == 0 else None

    out["cspr_gym_commit"], out["cspr_gym_modified"] = None, None
    if (root / ".git").exists():  # a checkout (an installed copy's folder is site-packages)
        out["cspr_gym_commit"] = git("rev-parse", "HEAD")
        status = git("status", "--porcelain", "--untracked-files=no", "--", "cspr_gym", "models", "pyproject.toml")
        out["cspr_gym_modified"] = None if status is None else bool(status)
    return out


def make_env(env_id: str, n_envs: int, env_kwargs: dict, seed: int, vec_env: str = "dummy",
             plant_seeds: str = "train", n_threads: int | None = None):
    """n_envs envs of env_id drawing plants from a seed set, vectorised by SB3, refused before they
    are made if they would not fit the machine's memory (vector.check_batch_memory). n_threads:
    the batched env's threads, at most one per env (None: one per core this process may use)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    kwargs = {**env_kwargs, "plant_seeds": plant_seeds}
    if env_kwargs.get("trajectory_distribution") is not None:  # drawn trajectories from the same set as plants
        kwargs["trajectory_seeds"] = plant_seeds
    if n_envs > 1:  # the copies' memory, checked on one before any of them is made
        probe = gym.make(env_id, **kwargs).unwrapped
        try:
            check_batch_memory(n_envs, probe, "n_envs")
        finally:
            probe.close()
    cls = {"subproc": SubprocVecEnv, "batched": ThreadedVecEnv}.get(vec_env, DummyVecEnv)
    # "cspr_gym:<id>" imports cspr_gym (registering the ids) in every worker process
    extra = {"vec_env_kwargs": {"n_threads": min(n_threads, n_envs)}} if vec_env == "batched" and n_threads else {}
    return make_vec_env(f"cspr_gym:{env_id}", n_envs=n_envs, seed=seed, env_kwargs=kwargs, vec_env_cls=cls, **extra)


class Clock:
    """Active wall time of a run: the earlier segments' plus this one's."""

    def __init__(self, before_s: float = 0.0):
        self.before_s = float(before_s)
        self.t0 = time.time()

    def __call__(self) -> float:
        return self.before_s + time.time() - self.t0


REPLAY_BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def save_replay_buffer(buffer, path: pathlib.Path) -> None:
    """An off-policy learner's replay buffer as an npz of plain arrays (SB3's own save is a
    pickle, which a resume would have to unpickle), written atomically."""
    arrays = {name: getattr(buffer, name) for name in REPLAY_BUFFER_FIELDS}
    arrays.update(pos=np.asarray(buffer.pos), full=np.asarray(buffer.full))
    atomic_write(str(path), lambda f: np.savez(f, **arrays), binary=True)


def load_replay_buffer(model, path: pathlib.Path, num_timesteps: int) -> None:
    """A checkpoint's replay buffer into model.replay_buffer (made by the model for this config):
    each array's shape and dtype checked from its header before any is read, the position and
    the full flag against the buffer and against the checkpoint's step count (a buffer holds
    one transition per env and step); a file that does not fit is refused, naming it."""
    buffer = model.replay_buffer
    spec = {name: (getattr(buffer, name).shape, "fiub") for name in REPLAY_BUFFER_FIELDS}
    spec.update(pos=((), "iu"), full=((), "b"))
    d = load_npz(path, "replay buffer", spec)
    pos, full = int(d["pos"]), bool(d["full"])
    if not 0 <= pos < buffer.buffer_size:
        raise ValueError(f"replay buffer {str(path)!r}: position {pos} is outside [0, {buffer.buffer_size})")
    held = buffer.buffer_size if full else pos
    if (full and num_timesteps < buffer.buffer_size * buffer.n_envs) or (not full and pos * buffer.n_envs
                                                                         != num_timesteps):
        raise ValueError(f"replay buffer {str(path)!r} holds {held * buffer.n_envs} transitions "
                         f"({'full' if full else f'position {pos}'} of {buffer.n_envs} env(s)); its checkpoint is at "
                         f"step {num_timesteps}: the buffer is not this checkpoint's")
    for name in REPLAY_BUFFER_FIELDS:
        getattr(buffer, name)[...] = d[name]
    buffer.pos, buffer.full = pos, full


# what a checkpoint's state.json names, by step count: the one list of its files
CHECKPOINT_FILES = {"model": "model_{steps}.zip", "vecnormalize": "vecnormalize_{steps}.npz",
                    "replay_buffer": "replay_buffer_{steps}.npz", "pending_rollout": "pending_rollout_{steps}.npz"}


def read_checkpoint_state(folder: pathlib.Path, off_policy: bool, lagged: bool = False) -> dict | None:
    """checkpoint/state.json, checked: a JSON object of whole step counts and a wall time, naming
    the files of its step count (CHECKPOINT_FILES: bare names of regular files in the checkpoint
    folder, never a path or a link), a replay buffer exactly for an off-policy learner, a pending
    rollout only for a lagged one (policy_lag 1: the rollout its learner had, lagged.py). None
    where there is no state.json (a run killed before its first checkpoint)."""
    from cspr_gym.core.errors import short_repr

    path = folder / "state.json"
    if not os.path.lexists(path):
        return None
    state = read_json(path, "checkpoint state")
    where = f"checkpoint state {str(path)!r}"
    if not isinstance(state, dict):
        raise ValueError(f"{where} must hold a JSON object; got {type(state).__name__}")
    for key in ("num_timesteps", "total_timesteps"):
        v = state.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= 10**12:
            raise ValueError(f"{where}: {key!r} must be a whole number of steps; got {short_repr(v)}")
    wall = state.get("wall_time_s")
    if not isinstance(wall, (int, float)) or isinstance(wall, bool) or not math.isfinite(wall) or wall < 0:
        raise ValueError(f"{where}: 'wall_time_s' must be a number of seconds >= 0; got {short_repr(wall)}")
    segment = state.get("segment", 0)
    if not isinstance(segment, int) or isinstance(segment, bool) or not 0 <= segment <= 10**6:
        raise ValueError(f"{where}: 'segment' must be a whole number in [0, 1000000] (absent: 0); got "
                         f"{short_repr(segment)}")
    if not isinstance(state.get("validation_due", False), bool):
        raise ValueError(f"{where}: 'validation_due' must be true or false (absent: false); got "
                         f"{short_repr(state.get('validation_due'))}")
    keys = ["model", "vecnormalize"] + (["replay_buffer"] if off_policy else [])
    if off_policy and not state.get("replay_buffer"):
        raise ValueError(f"{where} names no replay buffer, and this run's learner is off-policy: resuming would "
                         "start from an empty buffer; restore the checkpoint's replay_buffer_STEPS.npz (or start a "
                         "new run)")
    if not off_policy and state.get("replay_buffer") is not None:
        raise ValueError(f"{where} names a replay buffer, and this run's learner (on-policy) keeps none")
    if state.get("pending_rollout") is not None:
        if not lagged:
            raise ValueError(f"{where} names a pending rollout (a run with cspr.policy_lag 1), and this run's "
                             "config has policy_lag 0: resume it with its own config.yaml")
        keys.append("pending_rollout")
    for key in keys:
        expected = CHECKPOINT_FILES[key].format(steps=state["num_timesteps"])
        if state.get(key) != expected:
            raise ValueError(f"{where}: {key!r} is {short_repr(state.get(key))}; a checkpoint at step "
                             f"{state['num_timesteps']} names its own file {expected!r} (never a path)")
        check_named_file(folder, expected, f"checkpoint file ({key})", expected)
    return state


def save_checkpoint(model, vecnorm, folder: pathlib.Path, total_timesteps: int, wall_time_s: float,
                    validation_due: bool = False, segment: int = 0) -> None:
    """Files named by step count (an off-policy learner's replay buffer too), then state.json
    pointing at them: a kill at any moment leaves state.json naming a complete set.
    validation_due: the evaluation at this step was cut short (a Ctrl-C or SIGTERM in it); the
    resumed run makes it first. segment: which segment of the run saved it (0: the first; a
    resumed run is the next, run_segment)."""
    folder.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    save_model(model, folder / f"model_{steps}.zip")
    NormStats.of(vecnorm).save(folder / f"vecnormalize_{steps}.npz")
    state = {"num_timesteps": steps, "total_timesteps": int(total_timesteps), "wall_time_s": wall_time_s,
             "model": f"model_{steps}.zip", "vecnormalize": f"vecnormalize_{steps}.npz",
             "validation_due": bool(validation_due), "segment": int(segment)}
    if getattr(model, "replay_buffer", None) is not None:
        save_replay_buffer(model.replay_buffer, folder / f"replay_buffer_{steps}.npz")
        state["replay_buffer"] = f"replay_buffer_{steps}.npz"
    if getattr(model, "pending_rollout", None) is not None:  # a lagged learner's rollout not yet in its weights
        from cspr_gym.training.lagged import save_pending_rollout

        save_pending_rollout(model, folder / CHECKPOINT_FILES["pending_rollout"].format(steps=steps))
        state["pending_rollout"] = CHECKPOINT_FILES["pending_rollout"].format(steps=steps)
    atomic_json(state, folder / "state.json")
    named = {state[key] for key in CHECKPOINT_FILES if state.get(key)}
    for pattern in CHECKPOINT_FILES.values():  # the files of earlier checkpoints (of this step too, unnamed now)
        for old in folder.glob(pattern.format(steps="*")):
            if old.name not in named:
                old.unlink(missing_ok=True)


def run_segment(run: pathlib.Path, state: dict | None) -> int:
    """Which segment of the run this one is (0: a new run; a resumed one, the one after the last
    that saved a checkpoint or recorded an evaluation): a segment whose evaluations were all cut
    short, or that made none, still counts, by its checkpoint (before 2026-12-22 the number came
    from the record alone, and the next segment took its number); one killed after an evaluation
    and before its checkpoint counts by its evaluations."""
    saved = int(state.get("segment", 0)) + 1 if state is not None else 0
    recorded = read_evaluations(run).get("segment")
    return max(saved, int(max(recorded)) + 1 if recorded is not None and len(recorded) else 0)


def read_evaluations(run: pathlib.Path) -> dict:
    """Every validation evaluation of a run so far, as arrays ({} before the first)."""
    path = run.joinpath(*EVALUATIONS)
    if not os.path.lexists(path):
        return {}
    row, per_episode = (("n",), "fiu"), (("n", "m"), "fiu")
    spec = {"timesteps": row, "results": per_episode, "ep_lengths": per_episode, "segment": row,
            "wall_time_s": row, "rms_position_mm": row, "ratio_rms_position": row,
            "ratio_rms_position_episodes": per_episode, "successes": per_episode}
    record = load_npz(path, "validation record", spec, optional=tuple(k for k in spec if k not in (
        "timesteps", "results")), max_dim=10**6)
    n = len(record["timesteps"])
    # a record of an older cspr_gym (or SB3's EvalCallback) lacks these: one segment, unknown values
    record.setdefault("segment", np.zeros(n, np.int64))
    for key in ("wall_time_s", "rms_position_mm", "ratio_rms_position"):
        record.setdefault(key, np.full(n, np.nan))
    record.setdefault("ratio_rms_position_episodes", np.full(np.shape(record["results"]), np.nan))
    return record


def final_history(steps) -> np.ndarray:
    """Indices of a record's evaluations on the run's final history, in record order: a resumed
    segment may evaluate a step again, and the last evaluation of each step counts."""
    steps = np.asarray(steps)
    _, last_from_end = np.unique(steps[::-1], return_index=True)  # each step's last row, counted from the end
    return np.sort(len(steps) - 1 - last_from_end)


def write_learning_curve(run_dir: pathlib.Path, agent_dir: pathlib.Path) -> None:
    """The validation curve as learning_curve.csv: against steps and active wall time."""
    d = read_evaluations(pathlib.Path(run_dir))
    if not d:
        return
    rows = ["timesteps,segment,wall_time_s,validation_mean_reward,validation_std_reward,validation_rms_position_mm,"
            "validation_ratio_rms_position"]
    for i in range(len(d["timesteps"])):
        r = d["results"][i]
        rows.append(f"{int(d['timesteps'][i])},{int(d['segment'][i])},{float(d['wall_time_s'][i]):.1f},"
                    f"{float(np.mean(r)):.6g},"
                    f"{float(np.std(r)):.6g},{float(d['rms_position_mm'][i]):.6g},"
                    f"{float(d['ratio_rms_position'][i]):.6g}")
    atomic_write(str(pathlib.Path(agent_dir) / "learning_curve.csv"), lambda f: f.write("\n".join(rows) + "\n"))


def remove_own_temporaries(run: pathlib.Path) -> None:
    """Remove the temporary files a kill left in a run: only files whose name cspr_gym gives its
    temporaries (TEMP_PREFIX), only in the folders the run writes files into (the run, checkpoint/,
    eval/), never a link or a folder; a file of the user's anywhere else in the run stays."""
    for folder in (run, run / "checkpoint", run.joinpath(*EVALUATIONS[:-1])):
        if not folder.is_dir() or folder.is_symlink():
            continue
        for entry in folder.iterdir():
            if entry.name.startswith(TEMP_PREFIX) and entry.is_file() and not entry.is_symlink():
                entry.unlink(missing_ok=True)


def is_run_folder(folder: pathlib.Path) -> bool:
    """Whether folder is a training run's (cspr train wrote it)."""
    return any((folder / m).exists() for m in RUN_MARKERS)


def monitor_step(monitor, reward: float, done: bool, info: dict) -> None:
    """What SB3's Monitor.step records of a step that did not pass through it (the batched
    step calls the env's own step directly): its rewards, and at an episode's end its record,
    in info['episode'] as Monitor puts it (tests/test_vector.py checks the two agree)."""
    monitor.rewards.append(float(reward))
    if done:
        monitor.needs_reset = True
        ep_rew, ep_len = sum(monitor.rewards), len(monitor.rewards)
        ep_info = {"r": round(ep_rew, 6), "l": ep_len, "t": round(time.time() - monitor.t_start, 6)}
        for key in monitor.info_keywords:
            ep_info[key] = info[key]
        monitor.episode_returns.append(ep_rew)
        monitor.episode_lengths.append(ep_len)
        monitor.episode_times.append(time.time() - monitor.t_start)
        ep_info.update(monitor.current_reset_info)
        if monitor.results_writer:
            monitor.results_writer.write_row(ep_info)
        info["episode"] = ep_info
    monitor.total_steps += 1


def threaded_of(venv):
    """The ThreadedVecEnv under a run's wrappers (VecNormalize), or None (dummy, subproc)."""
    while not isinstance(venv, ThreadedVecEnv) and hasattr(venv, "venv"):
        venv = venv.venv
    return venv if isinstance(venv, ThreadedVecEnv) else None


class ThreadedVecEnv(DummyVecEnv):
    """SB3's DummyVecEnv with its envs stepped by threads over the cores (`vec_env: batched`),
    with the same results (tests/test_vector.py).

    Each env's first step goes through its wrappers (SB3's Monitor, Gymnasium's order and
    passive checks); after that each thread steps the envs it takes in one compiled call
    without the GIL (cspr_gym.envs.vector.advance_copies: each env as CsprTrackingEnv.advance
    would, its observation noise drawn from its own generator, its observation into the batch's
    buffer, its numbers into a row), with the actions checked once for the batch, the workers
    in their compiled loop (Stepper.run_compiled: no worker takes the GIL); then the calling
    thread makes the info dicts SB3 takes of those envs (Monitor's record kept by
    monitor_step) and resets the envs whose episodes ended. An env that is not a cspr_gym
    tracking env under those wrappers is stepped through its wrappers, by the threads, as
    DummyVecEnv steps it."""

    _KNOWN_WRAPPERS = ("Monitor", "OrderEnforcing", "PassiveEnvChecker")

    def __init__(self, env_fns, n_threads: int | None = None):
        super().__init__(env_fns)
        self._stepper = Stepper(self.num_envs, n_threads or default_threads(self.num_envs))
        self._copies = [e.unwrapped for e in self.envs]
        self._monitors = [self._monitor(e) for e in self.envs]
        self._direct = self.keys == [None] and all(
            isinstance(c, CsprTrackingEnv) and m is not None for c, m in zip(self._copies, self._monitors))
        self._stepped_once = np.zeros(self.num_envs, np.bool_)  # its first step went through the wrappers
        self._rows = np.zeros((self.num_envs, ROW))
        self._noise = np.zeros((self.num_envs, 18))
        self._held = HeldArguments(self._copies)
        self._claimed = np.zeros(self.num_envs, np.int64)  # which thread stepped each env (advance_copies)
        self._codes = np.zeros(self.num_envs, np.int64)
        self._actions = np.zeros((self.num_envs, 6))  # the step's checked actions, where the workers read them
        self._all_once = False  # every env's first step has gone through its wrappers

    def _monitor(self, env):
        """The env's Monitor if its wrappers are only the known ones (else None)."""
        monitor = None
        while env is not env.unwrapped:
            name = type(env).__name__
            if name not in self._KNOWN_WRAPPERS:
                return None
            if name == "Monitor":
                monitor = env
            env = env.env
        return monitor

    def step_wait(self):
        """Every env's step (and its reset when its episode ends), by the threads."""
        if not self._direct:
            self._stepper.run(self._step_through_wrappers)
            return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), list(self.buf_infos)
        actions = check_actions(self.actions, self.num_envs, out=self._actions)
        for i, c in enumerate(self._copies):
            if c._episode_over is not None:
                raise RuntimeError(f"env {i}: step() called {c._episode_over}; call reset()")
        once = self._stepped_once
        buf, rows, codes, claimed = self.buf_obs[None], self._rows, self._codes, self._claimed
        held, orders = self._held.current(), self._stepper.orders
        self._all_once = self._all_once or bool(once.all())
        if self._all_once:  # the common step: the whole batch compiled, the Python of its envs after it
            claimed[:] = 0
            self._stepper.run_compiled(claimed, held, actions, buf, rows, self._noise, codes)
        else:  # an env's first step goes through its wrappers instead, on its group's thread
            claimed[:] = np.where(once, 0, -1)
            firsts = [[i for i in group if not once[i]] for group in self._stepper.groups]

            def share(k):
                for i in firsts[k]:
                    self._step_through_wrappers(i)
                advance_copies(orders[k], claimed, k + 1, held, actions, buf, rows, self._noise, codes)

            self._stepper.run_shares(share)
        for i in np.flatnonzero(claimed > 0):  # the envs stepped in the compiled calls
            c = self._copies[i]
            reason = c.after_advance(int(codes[i]), rows[i])
            terminated, truncated = reason is not None, bool(rows[i, R_TRUNCATED])
            info = c.step_info(rows[i], reason)
            monitor_step(self._monitors[i], float(rows[i, R_REWARD]), terminated or truncated, info)
            self._finish(i, buf[i], float(rows[i, R_REWARD]), terminated, truncated, info)
        # every info is the step's own dict (none is reused by the next step): a list of them
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), list(self.buf_infos)

    def _obs_from_buf(self):
        """The batch's observations, a copy (as DummyVecEnv's deepcopy of its buffer gives them,
        for an observation space that is one array, at a fraction of its cost)."""
        return self.buf_obs[None].copy() if self.keys == [None] else super()._obs_from_buf()

    def _step_through_wrappers(self, i: int) -> None:
        """Env i's step through its wrappers, as DummyVecEnv steps it."""
        obs, reward, terminated, truncated, info = self.envs[i].step(self.actions[i])
        self._stepped_once[i] = True
        self._finish(i, obs, reward, terminated, truncated, info)

    def _finish(self, i: int, obs, reward: float, terminated: bool, truncated: bool, info: dict) -> None:
        """What DummyVecEnv keeps of env i's step, and its reset when its episode ended."""
        self.buf_rews[i], self.buf_infos[i] = reward, info
        self.buf_dones[i] = terminated or truncated
        info["TimeLimit.truncated"] = truncated and not terminated
        if self.buf_dones[i]:
            info["terminal_observation"] = np.array(obs)
            obs, self.reset_infos[i] = self.envs[i].reset()
        self._save_obs(i, obs)

    def close(self):
        """Close the envs and end the threads."""
        self._stepper.close()
        super().close()
