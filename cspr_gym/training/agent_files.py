"""Agent folders that are safe to open: no pickles, every file's SHA-256 checked.

An agent folder holds
    model.zip         SB3's PPO archive: weights (torch, weights_only) and a JSON of settings
    vecnormalize.npz  the observation (and return) normalisation statistics, plain arrays
    config.yaml       the training config
    agent.json        the manifest: file names, their SHA-256, the training record
SB3's archive stores a few settings (spaces, schedules, the policy class) as cloudpickle; they
are never unpickled here: `load_model` supplies each from the config and the env instead. A
folder from an older cspr_gym with vecnormalize.pkl is refused; `cspr convert-agent DIR
--trust-pickle` converts one you trust (its pickle is loaded once, by that explicit command).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pathlib
import shutil
import tempfile
import zipfile
from dataclasses import dataclass

import numpy as np

from cspr_gym.core.atomic import OLD_PREFIX, TEMP_PREFIX, atomic_json, atomic_write
from cspr_gym.core.files import check_bare_name, check_regular_file, load_npz, read_json, zip_declared_bytes

MANIFEST = "agent.json"
MAX_OBS_DIM = 100_000  # entries of an observation (the envs' have 45 to 250)
MAX_JSON_SETTINGS = 16 << 20  # the JSON settings inside SB3's archive
MAX_MODEL_BYTES = 2 << 30  # SB3's archive, uncompressed (the shipped ones are under 1 MB)
AGENT_FILES = {"model": "model.zip", "vecnormalize": "vecnormalize.npz", "config": "config.yaml"}


@dataclass
class NormStats:
    """VecNormalize's state as plain arrays: what normalises the observations (and returns)."""

    norm_obs: bool
    norm_reward: bool
    clip_obs: float
    clip_reward: float
    gamma: float
    epsilon: float
    obs_mean: np.ndarray
    obs_var: np.ndarray
    obs_count: float
    ret_mean: float
    ret_var: float
    ret_count: float

    @classmethod
    def of(cls, vecnorm) -> NormStats:
        """The statistics of a VecNormalize (one that normalises no observation has none: SB3
        then makes no obs_rms, and the identity's statistics are recorded)."""
        obs_rms = getattr(vecnorm, "obs_rms", None)
        shape = vecnorm.observation_space.shape
        return cls(norm_obs=bool(vecnorm.norm_obs), norm_reward=bool(vecnorm.norm_reward),
                   clip_obs=float(vecnorm.clip_obs), clip_reward=float(vecnorm.clip_reward),
                   gamma=float(vecnorm.gamma), epsilon=float(vecnorm.epsilon),
                   obs_mean=np.zeros(shape) if obs_rms is None else np.array(obs_rms.mean, float),
                   obs_var=np.ones(shape) if obs_rms is None else np.array(obs_rms.var, float),
                   obs_count=0.0 if obs_rms is None else float(obs_rms.count),
                   ret_mean=float(np.asarray(vecnorm.ret_rms.mean)),
                   ret_var=float(np.asarray(vecnorm.ret_rms.var)), ret_count=float(vecnorm.ret_rms.count))

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        """As VecNormalize.normalize_obs: (obs - mean) / sqrt(var + epsilon), clipped."""
        if not self.norm_obs:
            return obs
        return np.clip((obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon), -self.clip_obs, self.clip_obs)

    def wrap(self, venv, training: bool = True):
        """A VecNormalize around venv that goes on from these statistics."""
        from stable_baselines3.common.vec_env import VecNormalize

        vn = VecNormalize(venv, training=training, norm_obs=self.norm_obs, norm_reward=self.norm_reward,
                          clip_obs=self.clip_obs, clip_reward=self.clip_reward, gamma=self.gamma,
                          epsilon=self.epsilon)
        if vn.obs_rms.mean.shape != self.obs_mean.shape:
            raise ValueError(f"normalisation statistics are for observations of shape {self.obs_mean.shape}; "
                             f"this env gives {vn.obs_rms.mean.shape}")
        vn.obs_rms.mean, vn.obs_rms.var, vn.obs_rms.count = self.obs_mean.copy(), self.obs_var.copy(), self.obs_count
        vn.ret_rms.mean, vn.ret_rms.var, vn.ret_rms.count = self.ret_mean, self.ret_var, self.ret_count
        return vn

    def save(self, path: pathlib.Path) -> None:
        """Atomically, as an npz of plain arrays."""
        arrays = {k: np.asarray(v) for k, v in self.__dict__.items()}

        def write(f):
            np.savez(f, **arrays)
        atomic_write(str(path), write, binary=True)

    @classmethod
    def load(cls, path: pathlib.Path, obs_dim: int | None = None) -> NormStats:
        """From an npz written by save(), its arrays checked from their headers (names, shapes,
        dtypes; obs_dim, where given, the observation's length) before any is read; a damaged
        file is refused, naming it."""
        scalar = ((), "bfiu")
        vector = ((obs_dim if obs_dim is not None else "n",), "fiu")
        spec = {k: scalar for k in ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon",
                                    "obs_count", "ret_mean", "ret_var", "ret_count")}
        spec.update(obs_mean=vector, obs_var=vector)
        try:
            v = load_npz(path, "normalisation file", spec, max_dim=MAX_OBS_DIM)
        except FileNotFoundError:
            raise
        except ValueError as e:
            raise ValueError(f"{e} (not one of cspr_gym's normalisation files, or damaged)") from None
        return cls(norm_obs=bool(v["norm_obs"]), norm_reward=bool(v["norm_reward"]),
                   clip_obs=float(v["clip_obs"]), clip_reward=float(v["clip_reward"]), gamma=float(v["gamma"]),
                   epsilon=float(v["epsilon"]), obs_mean=np.array(v["obs_mean"], float),
                   obs_var=np.array(v["obs_var"], float), obs_count=float(v["obs_count"]),
                   ret_mean=float(v["ret_mean"]), ret_var=float(v["ret_var"]), ret_count=float(v["ret_count"]))


def sha256(path: pathlib.Path) -> str:
    """Hex SHA-256 of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_model(model, path: pathlib.Path) -> None:
    """SB3's archive of the model, written atomically."""
    buf = io.BytesIO()
    model.save(buf)
    atomic_write(str(path), lambda f: f.write(buf.getvalue()), binary=True)


def save_agent(model, stats: NormStats, folder: pathlib.Path, config_text: str, info: dict) -> None:
    """The agent files, each written in full under a staging name, then renamed into place, then
    the manifest with their SHA-256: a save that fails leaves the previous agent as it was (a
    kill between the renames leaves files the manifest's hashes refuse, never a silent mix)."""
    folder.mkdir(parents=True, exist_ok=True)
    staged = {name: folder / f"{TEMP_PREFIX}staged-{name}" for name in AGENT_FILES.values()}
    try:
        save_model(model, staged[AGENT_FILES["model"]])
        stats.save(staged[AGENT_FILES["vecnormalize"]])
        atomic_write(str(staged[AGENT_FILES["config"]]), lambda f: f.write(config_text))
    except BaseException:
        for path in staged.values():
            path.unlink(missing_ok=True)
        raise
    for name, path in staged.items():
        os.replace(path, folder / name)
    write_manifest(folder, info)


def staging_folder(dest: pathlib.Path) -> pathlib.Path:
    """A new, empty folder beside dest to build its replacement in (a name of its own, made
    here, so no folder of the user's is ever reused or removed)."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    return pathlib.Path(tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{dest.name}-", dir=dest.parent))


def replace_folder(staged: pathlib.Path, dest: pathlib.Path) -> None:
    """Put the complete folder `staged` at dest: dest (if any) is renamed aside to
    .cspr-old-NAME-*, staged renamed into place, the old one removed. A kill between the two
    renames leaves no dest and both beside it: recover_folder(dest) then keeps the newer if it
    is complete."""
    if dest.exists():
        old = pathlib.Path(tempfile.mkdtemp(prefix=f"{OLD_PREFIX}{dest.name}-", dir=dest.parent))
        old.rmdir()
        dest.rename(old)
        staged.rename(dest)
        shutil.rmtree(old, ignore_errors=True)
    else:
        staged.rename(dest)


def _own_leftovers(dest: pathlib.Path, prefix: str) -> list[pathlib.Path]:
    """The folders beside dest that replace_folder or staging_folder made for dest (their own
    prefix and dest's name, real folders, not links), oldest name first."""
    if not dest.parent.is_dir():
        return []
    return sorted(p for p in dest.parent.glob(f"{prefix}{dest.name}-*") if p.is_dir() and not p.is_symlink())


def recover_folder(dest: pathlib.Path) -> None:
    """Finish or undo a replace_folder a kill cut short: with dest missing, the staged folder if
    its manifest verifies, else the old one, goes back to dest; the other leftovers (only the
    folders made for dest, by their own names) are removed."""
    staged, old = _own_leftovers(dest, TEMP_PREFIX), _own_leftovers(dest, OLD_PREFIX)
    if not dest.exists():
        for candidate in staged + old:
            try:
                read_manifest(candidate)
            except (OSError, ValueError):
                continue
            candidate.rename(dest)
            break
    for leftover in staged + old:
        if leftover.exists():
            shutil.rmtree(leftover, ignore_errors=True)


def write_manifest(folder: pathlib.Path, info: dict) -> None:
    """agent.json: the agent files, their SHA-256 and the record `info`."""
    hashes = {name: sha256(folder / name) for name in AGENT_FILES.values()}
    atomic_json({**AGENT_FILES, "sha256": hashes, **info}, folder / MANIFEST)


def check_file_name(folder: pathlib.Path, key: str, name: str) -> None:
    """An agent folder names its own files, never a path: no folder part, no '..', no absolute
    path, no link, a regular file (a manifest pointing elsewhere would load a file the folder
    does not hold; a FIFO would block)."""
    where = f"{str(folder / MANIFEST)!r}: {key!r}"
    check_bare_name(name, where, AGENT_FILES[key])
    if (folder / name).is_symlink():
        raise ValueError(f"{where} names {name!r}, a link; an agent folder holds its own files, not links to others")
    if (folder / name).exists():
        try:
            check_regular_file(folder / name, "the file")
        except ValueError as e:
            raise ValueError(f"{where} names {name!r}, and {e}") from None


def read_manifest(folder: pathlib.Path) -> dict:
    """The manifest of an agent folder, its files present and their SHA-256 as recorded."""
    if not folder.is_dir():
        raise FileNotFoundError(f"agent folder {str(folder)!r} does not exist")
    manifest = folder / MANIFEST
    if not manifest.is_file():
        raise FileNotFoundError(f"agent folder {str(folder)!r} has no {MANIFEST} (not an agent, or its save was cut "
                                "short)")
    meta = read_json(manifest, "agent manifest", allow_link=False)
    if not isinstance(meta, dict):
        raise ValueError(f"{str(manifest)!r} must hold a JSON object; got {type(meta).__name__}")
    if str(meta.get("vecnormalize", "")).endswith(".pkl"):
        raise ValueError(f"agent folder {str(folder)!r} stores its normalisation as a pickle "
                         f"({meta['vecnormalize']}), which runs code when loaded; if you trust who sent it, "
                         f"convert it once with: cspr convert-agent {folder} --trust-pickle")
    for key in AGENT_FILES:
        if not isinstance(meta.get(key), str):
            raise ValueError(f"{str(manifest)!r} lacks the file name {key!r}")
        check_file_name(folder, key, meta[key])
        if not (folder / meta[key]).is_file():
            raise FileNotFoundError(f"agent folder {str(folder)!r} lacks {meta[key]!r} named in {MANIFEST}")
    hashes = meta.get("sha256")
    if not isinstance(hashes, dict):
        raise ValueError(f"{str(manifest)!r} records no SHA-256 of the agent files: refusing to load them")
    for key in AGENT_FILES:
        name = meta[key]
        if hashes.get(name) != sha256(folder / name):
            raise ValueError(f"agent file {str(folder / name)!r} does not match the SHA-256 recorded in {MANIFEST}: "
                             "it was changed or damaged after the agent was saved")
    return meta


def archive_settings(path: pathlib.Path) -> dict:
    """The JSON settings in SB3's archive, as stored (cloudpickled entries left as they are)."""
    zip_declared_bytes(path, "model file", MAX_MODEL_BYTES)
    try:
        with zipfile.ZipFile(path) as z:
            if z.getinfo("data").file_size > MAX_JSON_SETTINGS:
                raise ValueError(f"its settings declare {z.getinfo('data').file_size:,} bytes")
            settings = json.loads(z.read("data"))
    except (OSError, KeyError, ValueError, RecursionError, zipfile.BadZipFile) as e:
        raise ValueError(f"model file {str(path)!r} is damaged or not an SB3 archive: {e}") from None
    if not isinstance(settings, dict):
        raise ValueError(f"model file {str(path)!r}: its settings are not a JSON object")
    return settings


def _target_entropy(value, action_space) -> float:
    """An off-policy learner's target entropy: the config's, or "auto", minus the action's size (SB3's rule)."""
    return float(-np.prod(action_space.shape)) if value == "auto" else float(value)


def load_model(path: pathlib.Path, observation_space, action_space, cfg: dict, env=None):
    """The config's model (its learner: PPO, RecurrentPPO, SAC, TQC) from SB3's archive without
    unpickling anything in it: every cloudpickled setting is supplied from the config (`cfg`,
    load_config's) and the env's spaces instead. An off-policy model comes with an empty replay
    buffer (a checkpoint's is load_replay_buffer's)."""
    from stable_baselines3.common.buffers import ReplayBuffer
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
    from stable_baselines3.common.utils import FloatSchedule

    from cspr_gym.training.algorithms import learner_classes

    zoo = cfg["zoo"]
    algo, policy_class = learner_classes(cfg)
    data = archive_settings(path)
    freq = zoo.get("train_freq", 1)
    freq = freq if isinstance(freq, (list, tuple)) else (freq, "step")
    supplied = {"policy_class": policy_class, "observation_space": observation_space,
                "action_space": action_space,
                "lr_schedule": FloatSchedule(float(data.get("learning_rate", zoo.get("learning_rate", 3e-4)))),
                "clip_range": FloatSchedule(float(zoo.get("clip_range", 0.2))),
                "policy_kwargs": zoo.get("policy_kwargs") or {},
                "replay_buffer_class": ReplayBuffer,
                "train_freq": TrainFreq(int(freq[0]), TrainFrequencyUnit(freq[1])),
                "target_entropy": _target_entropy(zoo.get("target_entropy", "auto"), action_space)}
    custom = {}
    for key, value in data.items():
        if isinstance(value, dict) and ":serialized:" in value:
            custom[key] = supplied.get(key)  # None for state that learn() rebuilds (_last_obs, buffers)
    try:
        return algo.load(str(path), env=env, device="cpu", custom_objects=custom)
    except Exception as e:  # noqa: BLE001 (an UnpicklingError of weights_only, a torch error: all a refusal)
        kind = "holds a pickle that weights_only refuses to run" if type(e).__name__ == "UnpicklingError" else \
            "cannot be loaded for this config"
        raise ValueError(f"model file {str(path)!r} {kind}: {type(e).__name__}: {str(e)[:300]}") from None
