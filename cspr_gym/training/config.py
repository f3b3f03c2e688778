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
      init_from: agents/ellipse       # optional: start from this agent's weights and statistics

`rl_zoo3.train --algo ppo --env cspr_gym/Ellipse-v0 --gym-packages cspr_gym -conf FILE` reads
the env block as it is.
"""

from __future__ import annotations

import copy
import pathlib

import yaml

from cspr_gym.core.errors import check_bool, check_choice, check_int, check_range

ZOO_KEYS = {"n_timesteps", "policy", "n_envs", "normalize", "policy_kwargs", "env_kwargs"}
PPO_KEYS = {"learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range",
            "clip_range_vf", "normalize_advantage", "ent_coef", "vf_coef", "max_grad_norm", "use_sde",
            "sde_sample_freq", "target_kl", "stats_window_size"}
CSPR_KEYS = {"vec_env", "seed", "eval_freq", "eval_episodes", "checkpoint_freq", "torch_threads", "init_from"}
CSPR_DEFAULTS = {"vec_env": "dummy", "seed": 0, "eval_freq": 20000, "eval_episodes": 4,
                 "checkpoint_freq": 50000, "torch_threads": 1, "init_from": None}
NORMALIZE_KEYS = {"norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon"}


def _positive(low_open=True):
    return lambda k, v: check_range(k, v, low=0.0, low_open=low_open)


def _optional(rule):
    return lambda k, v: None if v is None else rule(k, v)


# what each hyperparameter may be; each rule raises a ValueError naming the key and the value
RULES = {
    "n_envs": lambda k, v: check_int(k, v, low=1),
    "learning_rate": _positive(low_open=False),  # 0 freezes the network (a check of fine-tuning)
    "n_steps": lambda k, v: check_int(k, v, low=2),
    "batch_size": lambda k, v: check_int(k, v, low=2),
    "n_epochs": lambda k, v: check_int(k, v, low=1),
    "gamma": lambda k, v: check_range(k, v, low=0.0, high=1.0),
    "gae_lambda": lambda k, v: check_range(k, v, low=0.0, high=1.0),
    "clip_range": _positive(),
    "clip_range_vf": _optional(_positive()),
    "normalize_advantage": check_bool,
    "ent_coef": _positive(low_open=False),
    "vf_coef": _positive(low_open=False),
    "max_grad_norm": _positive(),
    "use_sde": check_bool,
    "sde_sample_freq": lambda k, v: check_int(k, v, low=-1),
    "target_kl": _optional(_positive()),
    "stats_window_size": lambda k, v: check_int(k, v, low=1),
    "vec_env": lambda k, v: check_choice(k, v, ("dummy", "subproc")),
    "seed": lambda k, v: check_int(k, v, low=0),
    "eval_freq": lambda k, v: check_int(k, v, low=1),
    "eval_episodes": lambda k, v: check_int(k, v, low=1),
    "checkpoint_freq": lambda k, v: check_int(k, v, low=1),
    "torch_threads": lambda k, v: check_int(k, v, low=1),
}


class ConfigError(ValueError):
    """A training config that is refused: names the file, the key and the value."""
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


def _check_env_kwargs(env_id: str, env_kwargs, where: str, build: bool) -> None:
    import inspect

    from cspr_gym.envs.tracking import CsprTrackingEnv

    if not isinstance(env_kwargs, dict):
        raise ConfigError(f"{where}: env_kwargs must be a mapping of env keywords; got {env_kwargs!r}")
    allowed = set(inspect.signature(CsprTrackingEnv.__init__).parameters) - {"self", "plant_seeds", "render_mode"}
    unknown = sorted(set(env_kwargs) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown env_kwargs key(s) {unknown}; allowed: {sorted(allowed)}")
    if build:  # the values, by the env's own checks, before any worker process is started
        import gymnasium as gym

        try:
            gym.make(env_id, **env_kwargs).close()
        except ValueError as e:
            raise ConfigError(f"{where}: env_kwargs: {e}") from None


def load_config(path: str | pathlib.Path, check_env: bool = False) -> dict:
    """Read and validate a config; return {"env_id", "zoo" (the env block), "cspr", "text"}.
    check_env: also build the env once with its env_kwargs, so bad values fail here."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"config file {str(path)!r} is not UTF-8 text: {e}") from None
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
    if cspr["init_from"] is not None and not isinstance(cspr["init_from"], str):
        raise ConfigError(f"cspr.init_from must be an agent folder path; got {cspr['init_from']!r}")
    zoo = copy.deepcopy(zoo)
    for key in ("policy_kwargs", "normalize"):
        if key in zoo:
            zoo[key] = _eval_zoo_string(key, zoo[key])
    n = zoo["n_timesteps"]
    if not (isinstance(n, (int, float)) and not isinstance(n, bool) and float(n).is_integer() and n >= 1):
        raise ConfigError(f"config file {str(path)!r}: n_timesteps must be a whole number >= 1; got {n!r}")
    zoo["n_timesteps"] = int(n)
    for block, values in ((env_id, zoo), ("cspr", cspr)):
        for key, value in values.items():
            if key in RULES:
                try:
                    RULES[key](key, value)
                except ValueError as e:
                    raise ConfigError(f"config file {str(path)!r}, block {block!r}: {e}") from None
    if "policy_kwargs" in zoo and not isinstance(zoo["policy_kwargs"], dict):
        raise ConfigError(f"config file {str(path)!r}: policy_kwargs must be a dict; got {zoo['policy_kwargs']!r}")
    norm = zoo.get("normalize", False)
    if isinstance(norm, dict):
        bad = sorted(set(norm) - NORMALIZE_KEYS)
        if bad:
            raise ConfigError(f"config file {str(path)!r}: unknown normalize key(s) {bad}; allowed: "
                              f"{sorted(NORMALIZE_KEYS)}")
    elif not isinstance(norm, bool):
        raise ConfigError(f"config file {str(path)!r}: normalize must be true, false or dict(...); got {norm!r}")
    _check_env_kwargs(env_id, zoo.get("env_kwargs") or {}, f"config file {str(path)!r}", check_env)
    return {"env_id": env_id, "zoo": zoo, "cspr": cspr, "text": text}
