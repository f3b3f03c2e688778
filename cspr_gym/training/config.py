"""Training configs in RL Zoo's hyperparameter format, plus a `cspr` block of our own.

    cspr_gym/Ellipse-v0:            # one block keyed by env id, as in rl_zoo3/hyperparams/ppo.yml
      n_timesteps: 1.0e6
      policy: MlpPolicy
      n_envs: 4
      normalize: "dict(norm_obs=True, norm_reward=False)"
      policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
      n_steps: 1024                 # ... any other PPO constructor argument
      env_kwargs: {periods: 3}
    cspr:                           # ignored by RL Zoo
      vec_env: dummy                # or subproc
      seed: 0
      eval_freq: 20000              # env steps between validation evaluations
      eval_episodes: 4
      checkpoint_freq: 50000
      init_from: agents/ellipse_base  # optional: start from this agent's weights and statistics

`rl_zoo3.train --algo ppo --env cspr_gym/Ellipse-v0 --gym-packages cspr_gym -conf FILE` reads
the env block as it is.
"""

from __future__ import annotations

import copy
import pathlib

import yaml

ZOO_KEYS = {"n_timesteps", "policy", "n_envs", "normalize", "policy_kwargs", "env_kwargs", "normalize_kwargs"}
PPO_KEYS = {"learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range",
            "clip_range_vf", "normalize_advantage", "ent_coef", "vf_coef", "max_grad_norm", "use_sde",
            "sde_sample_freq", "target_kl", "stats_window_size"}
CSPR_KEYS = {"vec_env", "seed", "eval_freq", "eval_episodes", "checkpoint_freq", "torch_threads", "init_from"}
CSPR_DEFAULTS = {"vec_env": "dummy", "seed": 0, "eval_freq": 20000, "eval_episodes": 4,
                 "checkpoint_freq": 50000, "torch_threads": 1, "init_from": None}


class ConfigError(ValueError):
    pass


def _eval_zoo_string(key: str, value):
    """RL Zoo writes policy_kwargs and normalize as Python strings, e.g. "dict(norm_obs=True)"."""
    if not isinstance(value, str):
        return value
    import torch.nn as nn

    try:
        return eval(value, {"__builtins__": {}}, {"dict": dict, "nn": nn, "True": True, "False": False})  # noqa: S307
    except Exception as e:
        raise ConfigError(f"config key {key!r}: cannot read {value!r}: {e}") from None


def load_config(path: str | pathlib.Path) -> dict:
    """Read and validate a config; return {"env_id", "zoo" (the env block), "cspr", "text"}."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    text = path.read_text()
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"config file {str(path)!r} is not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(path)!r} must map an env id to its hyperparameters")
    env_ids = [k for k in data if k != "cspr"]
    if len(env_ids) != 1:
        raise ConfigError(f"config file {str(path)!r} must hold exactly one env-id block; found {env_ids}")
    env_id = env_ids[0]
    import cspr_gym

    known_ids = set(cspr_gym.ENV_IDS) | {cspr_gym.GENERAL_ENV_ID}
    if env_id not in known_ids:
        raise ConfigError(f"config env id {env_id!r} is not a cspr_gym id; choose one of {sorted(known_ids)}")
    zoo = data[env_id]
    if not isinstance(zoo, dict):
        raise ConfigError(f"config block {env_id!r} must be a mapping of hyperparameters")
    unknown = set(zoo) - ZOO_KEYS - PPO_KEYS
    if unknown:
        raise ConfigError(f"unknown config key(s) {sorted(unknown)} in {env_id!r}; allowed: "
                          f"{sorted(ZOO_KEYS | PPO_KEYS)}")
    for key in ("n_timesteps", "policy"):
        if key not in zoo:
            raise ConfigError(f"config block {env_id!r} lacks the required key {key!r}")
    if zoo["policy"] != "MlpPolicy":
        raise ConfigError(f"policy must be 'MlpPolicy' (the observation is a vector); got {zoo['policy']!r}")
    cspr = dict(CSPR_DEFAULTS)
    extra = data.get("cspr") or {}
    if not isinstance(extra, dict):
        raise ConfigError("config block 'cspr' must be a mapping")
    unknown = set(extra) - CSPR_KEYS
    if unknown:
        raise ConfigError(f"unknown config key(s) {sorted(unknown)} in 'cspr'; allowed: {sorted(CSPR_KEYS)}")
    cspr.update(extra)
    if cspr["vec_env"] not in ("dummy", "subproc"):
        raise ConfigError(f"cspr.vec_env must be 'dummy' or 'subproc'; got {cspr['vec_env']!r}")
    if cspr["init_from"] is not None and not isinstance(cspr["init_from"], str):
        raise ConfigError(f"cspr.init_from must be an agent folder path; got {cspr['init_from']!r}")
    zoo = copy.deepcopy(zoo)
    for key in ("policy_kwargs", "normalize"):
        if key in zoo:
            zoo[key] = _eval_zoo_string(key, zoo[key])
    try:
        zoo["n_timesteps"] = int(float(zoo["n_timesteps"]))
    except (TypeError, ValueError):
        raise ConfigError(f"n_timesteps must be a number; got {zoo['n_timesteps']!r}") from None
    if zoo["n_timesteps"] < 1:
        raise ConfigError(f"n_timesteps must be >= 1; got {zoo['n_timesteps']}")
    return {"env_id": env_id, "zoo": zoo, "cspr": cspr, "text": text}
