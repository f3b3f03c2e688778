"""Run folders, as `cspr train` writes them: the vectorised envs a run steps, its checkpoints,
its validation record and learning curve, and its clock. The trainer (train.py), its callbacks
(callbacks.py), `cspr ship` (agents.py) and the sweeps read and write runs through this module.

Run folder:
    config.yaml             the config, as given
    run.json                the seed of the run (a --seed override included), kept by every resume
    progress.json           steps and active wall time over every segment (rewritten each rollout)
    checkpoint/             state.json naming the newest complete model/normalisation pair (and
                            an off-policy learner's replay buffer, replay_buffer_STEPS.npz)
    eval/evaluations.npz    every validation evaluation of every segment
    best/                   the best validation model of the whole run (an agent folder)
    tb/                     TensorBoard logs
    agent files             the last model (model.zip, vecnormalize.npz, agent.json)
"""

from __future__ import annotations

import os
import pathlib
import platform
import time
import zipfile

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from cspr_gym.core.atomic import atomic_write
from cspr_gym.envs.vector import Stepper, default_threads
from cspr_gym.training.agent_files import NormStats, atomic_json, save_model

PROGRESS = "progress.json"
RUN = "run.json"  # what the command line gave the first segment (its seed), which config.yaml does not hold


EVALUATIONS = ("eval", "evaluations.npz")


VALIDATION_NOISE_SEED = 10_000  # the validation episodes' seed offset: the same plants at every evaluation


RUN_MARKERS = ("run.json", "checkpoint", "eval", "tb", PROGRESS)  # what only a training run's folder holds


def machine() -> str:
    """The machine a run was made on, for its record."""
    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, " \
           f"Python {platform.python_version()}"


def make_env(env_id: str, n_envs: int, env_kwargs: dict, seed: int, vec_env: str = "dummy",
             plant_seeds: str = "train"):
    """n_envs envs of env_id drawing plants from a seed set, vectorised by SB3."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    kwargs = {**env_kwargs, "plant_seeds": plant_seeds}
    if env_kwargs.get("trajectory_distribution") is not None:  # drawn trajectories from the same set as plants
        kwargs["trajectory_seeds"] = plant_seeds
    cls = {"subproc": SubprocVecEnv, "batched": ThreadedVecEnv}.get(vec_env, DummyVecEnv)
    # "cspr_gym:<id>" imports cspr_gym (registering the ids) in every worker process
    return make_vec_env(f"cspr_gym:{env_id}", n_envs=n_envs, seed=seed, env_kwargs=kwargs, vec_env_cls=cls)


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


def load_replay_buffer(model, path: pathlib.Path) -> None:
    """A checkpoint's replay buffer into model.replay_buffer (made by the model for this config:
    the same shapes, or the file is refused, naming it)."""
    buffer = model.replay_buffer
    try:
        with np.load(path, allow_pickle=False) as d:
            for name in REPLAY_BUFFER_FIELDS:
                if d[name].shape != getattr(buffer, name).shape:
                    raise ValueError(f"{name} has shape {d[name].shape}; this config's buffer holds "
                                     f"{getattr(buffer, name).shape}")
                getattr(buffer, name)[...] = d[name]
            pos, full = int(d["pos"]), bool(d["full"])
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise ValueError(f"replay buffer {str(path)!r} is damaged or not this run's: {e}") from None
    if not 0 <= pos < buffer.buffer_size:
        raise ValueError(f"replay buffer {str(path)!r}: position {pos} is outside [0, {buffer.buffer_size})")
    buffer.pos, buffer.full = pos, full


def save_checkpoint(model, vecnorm, folder: pathlib.Path, total_timesteps: int, wall_time_s: float) -> None:
    """Files named by step count (an off-policy learner's replay buffer too), then state.json
    pointing at them: a kill at any moment leaves state.json naming a complete set."""
    folder.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    save_model(model, folder / f"model_{steps}.zip")
    NormStats.of(vecnorm).save(folder / f"vecnormalize_{steps}.npz")
    state = {"num_timesteps": steps, "total_timesteps": int(total_timesteps), "wall_time_s": wall_time_s,
             "model": f"model_{steps}.zip", "vecnormalize": f"vecnormalize_{steps}.npz"}
    if getattr(model, "replay_buffer", None) is not None:
        save_replay_buffer(model.replay_buffer, folder / f"replay_buffer_{steps}.npz")
        state["replay_buffer"] = f"replay_buffer_{steps}.npz"
    atomic_json(state, folder / "state.json")
    for old in [*folder.glob("model_*.zip"), *folder.glob("vecnormalize_*.npz"), *folder.glob("replay_buffer_*.npz")]:
        if not old.name.endswith(f"_{steps}{old.suffix}"):
            old.unlink(missing_ok=True)


def read_evaluations(run: pathlib.Path) -> dict:
    """Every validation evaluation of a run so far, as arrays ({} before the first)."""
    path = run.joinpath(*EVALUATIONS)
    if not path.is_file():
        return {}
    try:
        with np.load(path, allow_pickle=False) as d:
            record = {k: d[k] for k in d.files}
    except (OSError, ValueError) as e:
        raise ValueError(f"validation record {str(path)!r} is damaged: {e}") from None
    if "timesteps" not in record or "results" not in record:
        raise ValueError(f"validation record {str(path)!r} lacks timesteps or results")
    n = len(record["timesteps"])
    # a record of an older cspr_gym (or SB3's EvalCallback) lacks these: one segment, unknown values
    record.setdefault("segment", np.zeros(n, np.int64))
    for key in ("wall_time_s", "rms_position_mm", "ratio_rms_position"):
        record.setdefault(key, np.full(n, np.nan))
    record.setdefault("ratio_rms_position_episodes", np.full(np.shape(record["results"]), np.nan))
    return record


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


def is_run_folder(folder: pathlib.Path) -> bool:
    """Whether folder is a training run's (cspr train wrote it)."""
    return any((folder / m).exists() for m in RUN_MARKERS)


class ThreadedVecEnv(DummyVecEnv):
    """SB3's DummyVecEnv with its envs stepped by threads over the cores (`vec_env: batched`):
    each env's step, and its reset when its episode ends, exactly as DummyVecEnv does them."""

    def __init__(self, env_fns, n_threads: int | None = None):
        super().__init__(env_fns)
        self._stepper = Stepper(self.num_envs, n_threads or default_threads(self.num_envs))

    def step_wait(self):
        """Every env's step (and its reset at an episode's end), by the threads."""
        def one(i):
            obs, self.buf_rews[i], terminated, truncated, self.buf_infos[i] = self.envs[i].step(self.actions[i])
            self.buf_dones[i] = terminated or truncated
            self.buf_infos[i]["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[i]:
                self.buf_infos[i]["terminal_observation"] = obs
                obs, self.reset_infos[i] = self.envs[i].reset()
            self._save_obs(i, obs)

        self._stepper.run(one)
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), self.buf_infos.copy()

    def close(self):
        """Close the envs and end the threads."""
        self._stepper.close()
        super().close()
