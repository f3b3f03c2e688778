"""Training configs in RL Zoo's hyperparameter format, plus a `cspr` block of our own.

    cspr_gym/Ellipse-v0:            # one block keyed by env id, as in rl_zoo3/hyperparams/ppo.yml
      n_timesteps: 1.0e6
      policy: MlpPolicy             # PPO; MlpLstmPolicy: RecurrentPPO; or cspr: algo (algorithms.py)
      n_envs: 4
      normalize: "dict(norm_obs=True, norm_reward=False)"
      policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
      n_steps: 1024                 # ... any other constructor argument of the learner
      env_kwargs: {periods: 3}
    cspr:                           # ignored by RL Zoo
      algo: ppo                     # RL Zoo's --algo: ppo, ppo_lstm, sac, tqc (default: the policy's)
      vec_env: dummy                # or subproc, or batched (the envs stepped by threads over the cores)
      seed: 0
      eval_freq: 20000              # env steps between validation evaluations
      eval_episodes: 4
      checkpoint_freq: 50000
      init_from: agents/ellipse       # optional: start from this agent's weights and statistics
      policy_lag: 0                 # 1: PPO's update in a process of its own, beside the next rollout
                                    # (collected with the weights one update old; lagged.py)
      lag_correction: none          # with policy_lag 1, decoupled: PPO's clip about the weights the
                                    # update starts from, each sample weighted pi_prox / pi_behav
      collector: lean               # PPO's rollouts with less Python a step, SB3's bit for bit
                                    # (collector.py; the default for ppo), or sb3: SB3's own

`rl_zoo3.train --algo ppo --env cspr_gym/Ellipse-v0 --gym-packages cspr_gym -conf FILE` reads
the env block as it is (with the config's algo as --algo).
"""

from __future__ import annotations

import ast
import copy
import math
import pathlib

import yaml

from cspr_gym.core.errors import check_bool, check_choice, check_int, check_range, short_repr
from cspr_gym.core.files import MAX_CONFIG_BYTES, read_bounded
from cspr_gym.values import read_yaml

ZOO_KEYS = {"n_timesteps", "policy", "n_envs", "normalize", "policy_kwargs", "env_kwargs"}
CSPR_KEYS = {"algo", "vec_env", "seed", "eval_freq", "eval_episodes", "checkpoint_freq", "torch_threads", "init_from",
             "max_wall_time_s", "policy_lag", "lag_correction", "collector"}
CSPR_DEFAULTS = {"algo": None, "vec_env": "dummy", "seed": 0, "eval_freq": 20000, "eval_episodes": 4,
                 "checkpoint_freq": 50000, "torch_threads": 1, "init_from": None, "max_wall_time_s": None,
                 "policy_lag": 0, "lag_correction": "none", "collector": None}
COLLECTORS = ("lean", "sb3")  # cspr.collector's values (training/collector.py's docstring)
LAG_CORRECTIONS = ("none", "decoupled")  # cspr.lag_correction's values (training/lagged.py's docstring)
NORMALIZE_KEYS = {"norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon"}


def _positive(low_open=True):
    return lambda k, v: check_range(k, v, low=0.0, low_open=low_open)


def _optional(rule):
    return lambda k, v: None if v is None else rule(k, v)


def _train_freq(k, v):
    """SB3's train_freq: a number of steps, or [n, "step" | "episode"]."""
    if isinstance(v, (list, tuple)):
        if len(v) != 2:
            raise ValueError(f"{k} must be a whole number >= 1 or [n, 'step' | 'episode']; got {short_repr(v)}")
        check_int(f"{k}[0]", v[0], low=1)
        check_choice(f"{k}[1]", v[1], ("step", "episode"))
    else:
        check_int(k, v, low=1)


def _gradient_steps(k, v):
    check_int(k, v, low=-1)
    if v == 0:
        raise ValueError(f"{k} must be -1 (as many as env steps) or a whole number >= 1; got 0")


def _entropy_coefficient(k, v):
    """An off-policy learner's ent_coef: a number > 0, "auto" (learned) or "auto_x" (learned from x > 0)."""
    if not isinstance(v, str):
        check_range(k, v, low=0.0, low_open=True)
        return
    if v == "auto":
        return
    try:
        start = float(v[5:]) if v.startswith("auto_") else math.nan
    except ValueError:
        start = math.nan
    if not (math.isfinite(start) and start > 0):
        raise ValueError(f"{k} must be a number > 0, 'auto' or 'auto_x' with x > 0; got {short_repr(v)}")


def _target_entropy(k, v):
    if v != "auto":
        check_range(k, v)


# what each hyperparameter may be; each rule raises a ValueError naming the key and the value
RULES = {
    "n_envs": lambda k, v: check_int(k, v, low=1, high=1024),  # as the batched env's copies (MAX_ENVS)
    "learning_rate": _positive(low_open=False),  # 0 freezes the network (a check of fine-tuning)
    "n_steps": lambda k, v: check_int(k, v, low=2, high=10**6),
    "batch_size": lambda k, v: check_int(k, v, low=2, high=10**6),
    "n_epochs": lambda k, v: check_int(k, v, low=1, high=1000),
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
    "buffer_size": lambda k, v: check_int(k, v, low=1, high=10**8),
    "learning_starts": lambda k, v: check_int(k, v, low=0),
    "tau": lambda k, v: check_range(k, v, low=0.0, high=1.0, low_open=True),
    "train_freq": _train_freq,
    "gradient_steps": _gradient_steps,
    "target_update_interval": lambda k, v: check_int(k, v, low=1),
    "target_entropy": _target_entropy,
    "use_sde_at_warmup": check_bool,
    "top_quantiles_to_drop_per_net": lambda k, v: check_int(k, v, low=0),
    "vec_env": lambda k, v: check_choice(k, v, ("dummy", "subproc", "batched")),
    "seed": lambda k, v: check_int(k, v, low=0, high=2**32 - 1),
    "eval_freq": lambda k, v: check_int(k, v, low=1),
    "eval_episodes": lambda k, v: check_int(k, v, low=1, high=1000),
    "checkpoint_freq": lambda k, v: check_int(k, v, low=1),
    "torch_threads": lambda k, v: check_int(k, v, low=1),
    "max_wall_time_s": _optional(_positive()),
    "policy_lag": lambda k, v: check_int(k, v, low=0, high=1),
    "lag_correction": lambda k, v: check_choice(k, v, LAG_CORRECTIONS),
    "collector": _optional(lambda k, v: check_choice(k, v, COLLECTORS)),  # None: lean for ppo, else sb3
}


def _layers(key, v):
    """A network's hidden layers: a list of 1 to 16 whole numbers in [1, 4096]."""
    if not isinstance(v, (list, tuple)) or not 0 <= len(v) <= 16:
        raise ValueError(f"{key} must be a list of at most 16 layer widths; got {short_repr(v)}")
    for i, w in enumerate(v):
        check_int(f"{key}[{i}]", w, low=1, high=4096)


def _net_arch(key, v):
    if isinstance(v, dict):
        unknown = sorted(map(str, set(v) - {"pi", "vf", "qf"}))
        if unknown:
            raise ValueError(f"{key} as a dict takes pi, vf (and qf); got {short_repr(unknown)}")
        for k, layers in v.items():
            _layers(f"{key}[{k!r}]", layers)
    else:
        _layers(key, v)


def _dict(key, v):
    if not isinstance(v, dict):
        raise ValueError(f"{key} must be a dict of the optimiser's arguments; got {short_repr(v)}")


def _flag(key, v):
    check_bool(key, v)


# what a config's policy_kwargs may hold, each checked here (a bad value would otherwise end in a
# torch traceback when the network is built); activations and optimisers are read_zoo_string's names
POLICY_KWARGS = {
    "net_arch": _net_arch,
    "log_std_init": lambda k, v: check_range(k, v, low=-20.0, high=5.0),
    "lstm_hidden_size": lambda k, v: check_int(k, v, low=1, high=4096),
    "n_lstm_layers": lambda k, v: check_int(k, v, low=1, high=16),
    "n_critics": lambda k, v: check_int(k, v, low=1, high=16),
    "n_quantiles": lambda k, v: check_int(k, v, low=1, high=1000),
    "activation_fn": lambda k, v: None, "optimizer_class": lambda k, v: None,
    "optimizer_kwargs": lambda k, v: _dict(k, v),
    **{k: _flag for k in ("ortho_init", "share_features_extractor", "squash_output", "use_expln", "full_std",
                          "shared_lstm", "enable_critic_lstm", "normalize_images")},
}


def check_policy_kwargs(pk: dict) -> None:
    """Every key of policy_kwargs known and its value allowed (POLICY_KWARGS)."""
    unknown = sorted(map(str, set(pk) - set(POLICY_KWARGS)))
    if unknown:
        raise ValueError(f"unknown policy_kwargs key(s) {short_repr(unknown)}; allowed: {sorted(POLICY_KWARGS)}")
    for key, value in pk.items():
        POLICY_KWARGS[key](f"policy_kwargs {key}", value)


MAX_BUFFER_SHARE = 0.25  # a replay buffer may take at most this share of the machine's memory


def check_buffer_memory(zoo: dict, off_policy: bool) -> None:
    """A learner's buffer against the machine's memory, before it is made: an off-policy
    learner's replay buffer (observations and next observations, float32, actions, rewards,
    dones, timeouts), an on-policy learner's rollout of n_steps x n_envs (observations, actions,
    rewards, returns, values, log-probabilities, advantages)."""
    from cspr_gym.core.files import physical_memory
    from cspr_gym.envs.tracking import config_observation_layout

    size = int(zoo.get("buffer_size", 1_000_000)) if off_policy else \
        int(zoo.get("n_steps", 2048)) * int(zoo.get("n_envs", 1))
    obs_dim = sum(n for _, n, *_ in config_observation_layout(zoo.get("env_kwargs") or {}))
    need = size * ((2 * obs_dim + 6 + 3) if off_policy else (obs_dim + 6 + 6)) * 4
    memory = physical_memory()
    if memory is not None and need > MAX_BUFFER_SHARE * memory:
        what = f"buffer_size {size:,}" if off_policy else f"n_steps x n_envs = {size:,}"
        raise ValueError(f"{what} of observations of {obs_dim} entries needs {need / 2**30:.1f} GiB "
                         f"{'(and as much on disk at every checkpoint)' if off_policy else 'of rollout buffer'}, over "
                         f"{MAX_BUFFER_SHARE:.0%} of this machine's {memory / 2**30:.1f} GiB: give a smaller "
                         f"{'buffer_size' if off_policy else 'n_steps or n_envs'}")


class ConfigError(ValueError):
    """A training config that is refused: names the file, the key and the value."""
    pass


# what RL Zoo's Python strings may name: torch activations and optimisers (nn.X, th.nn.X,
# torch.nn.X, th.optim.X), nothing else; read by read_zoo_string, never evaluated
ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU", "Sigmoid", "Softplus", "Identity", "Mish", "SELU")
OPTIMIZERS = ("Adam", "AdamW", "RMSprop", "SGD")
MAX_ZOO_STRING = 2000  # characters of a policy_kwargs or normalize string


def zoo_names() -> dict:
    """The dotted names a config string may use, and the class each stands for."""
    import torch

    names = {}
    for a in ACTIVATIONS:
        for prefix in ("nn", "th.nn", "torch.nn"):
            names[f"{prefix}.{a}"] = getattr(torch.nn, a)
    for o in OPTIMIZERS:
        for prefix in ("th.optim", "torch.optim"):
            names[f"{prefix}.{o}"] = getattr(torch.optim, o)
    return names


def _dotted(node) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        head = _dotted(node.value)
        return None if head is None else f"{head}.{node.attr}"
    return None


def read_zoo_string(key: str, value):
    """RL Zoo writes policy_kwargs and normalize as Python strings, e.g. "dict(norm_obs=True)".
    Read, never evaluated: numbers, strings, True/False/None, lists, tuples, {...} and dict(k=v),
    and the names of zoo_names(); anything else is refused naming the key and what it met."""
    if not isinstance(value, str):
        return value
    if len(value) > MAX_ZOO_STRING:
        raise ConfigError(f"config key {key!r}: the string is {len(value)} characters; at most {MAX_ZOO_STRING}")
    try:
        tree = ast.parse(value, mode="eval")
    except (SyntaxError, ValueError, RecursionError, MemoryError) as e:
        raise ConfigError(f"config key {key!r}: cannot read {short_repr(value)}: {e}") from None
    names = None

    def build(node, depth=0):
        nonlocal names
        if depth > 20:
            raise ConfigError(f"config key {key!r}: nested deeper than 20 levels")
        if isinstance(node, ast.Constant) and (node.value is None or isinstance(node.value, (bool, int, float, str))):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)) and \
                isinstance(node.operand, ast.Constant) and type(node.operand.value) in (int, float):
            return -node.operand.value if isinstance(node.op, ast.USub) else node.operand.value
        if isinstance(node, (ast.List, ast.Tuple)):
            items = [build(e, depth + 1) for e in node.elts]
            return items if isinstance(node, ast.List) else tuple(items)
        if isinstance(node, ast.Dict) and None not in node.keys:
            return {build(k, depth + 1): build(v, depth + 1) for k, v in zip(node.keys, node.values)}
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" \
                and not node.args and all(kw.arg is not None for kw in node.keywords):
            return {kw.arg: build(kw.value, depth + 1) for kw in node.keywords}
        dotted = _dotted(node)
        if dotted is not None:
            names = zoo_names() if names is None else names
            if dotted in names:
                return names[dotted]
            raise ConfigError(f"config key {key!r}: {dotted!r} is not a name a config may use; allowed: "
                              f"True, False, None, dict and {sorted(names)}")
        raise ConfigError(f"config key {key!r}: {short_repr(ast.unparse(node), 80)} is not allowed in a config string "
                          "(only numbers, strings, True/False/None, lists, tuples, dicts, dict(key=value) and "
                          "the names of torch activations and optimisers)")
    return build(tree.body)


def _check_env_kwargs(env_id: str, env_kwargs, where: str, build: bool) -> None:
    from cspr_gym.envs.keywords import settable_keywords

    if not isinstance(env_kwargs, dict):
        raise ConfigError(f"{where}: env_kwargs must be a mapping of env keywords; got {short_repr(env_kwargs)}")
    allowed = settable_keywords()
    unknown = sorted(map(str, set(env_kwargs) - allowed))
    if unknown:
        raise ConfigError(f"{where}: unknown env_kwargs key(s) {short_repr(unknown)}; allowed: {sorted(allowed)}")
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
    if not path.exists():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        text = read_bounded(path, "config file", MAX_CONFIG_BYTES, allow_link=True).decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"config file {str(path)!r} is not UTF-8 text: {e}") from None
    except ValueError as e:  # a FIFO, a link's target that is not a file, over 1 MB
        raise ConfigError(str(e)) from None
    try:
        data = read_yaml(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"config file {str(path)!r} is not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(path)!r} must map an env id to its hyperparameters")
    env_ids = [k for k in data if k != "cspr"]
    if len(env_ids) != 1:
        raise ConfigError(f"config file {str(path)!r} must hold exactly one env-id block; found {short_repr(env_ids)}")
    env_id = env_ids[0]
    import cspr_gym

    known_ids = set(cspr_gym.ENV_IDS) | set(cspr_gym.ENV_VERSIONS) | {cspr_gym.GENERAL_ENV_ID}
    if env_id not in known_ids:
        raise ConfigError(f"config env id {short_repr(env_id)} is not a cspr_gym id; choose one of {sorted(known_ids)}")
    zoo = data[env_id]
    if not isinstance(zoo, dict):
        raise ConfigError(f"config block {env_id!r} must be a mapping of hyperparameters")
    for key in ("n_timesteps", "policy"):
        if key not in zoo:
            raise ConfigError(f"config block {env_id!r} lacks the required key {key!r}")
    from cspr_gym.training.algorithms import ALGORITHMS, DEFAULT_ALGO, POLICIES

    if not isinstance(zoo["policy"], str) or zoo["policy"] not in POLICIES:
        raise ConfigError(f"config file {str(path)!r}: policy must be one of {POLICIES} (the observation "
                          f"is a vector; MlpLstmPolicy is sb3-contrib's RecurrentPPO); got {short_repr(zoo['policy'])}")
    cspr = dict(CSPR_DEFAULTS)
    extra = data.get("cspr") or {}
    if not isinstance(extra, dict):
        raise ConfigError("config block 'cspr' must be a mapping")
    unknown = set(extra) - CSPR_KEYS
    if unknown:
        raise ConfigError(f"unknown config key(s) {short_repr(sorted(map(str, unknown)))} in 'cspr'; allowed: "
                          f"{sorted(CSPR_KEYS)}")
    cspr.update(extra)
    if cspr["algo"] is None:
        cspr["algo"] = DEFAULT_ALGO[zoo["policy"]]
    if not isinstance(cspr["algo"], str) or cspr["algo"] not in ALGORITHMS:
        raise ConfigError(f"config file {str(path)!r}: cspr.algo must be one of {sorted(ALGORITHMS)} (RL Zoo's "
                          f"--algo); got {short_repr(cspr['algo'])}")
    learner = ALGORITHMS[cspr["algo"]]
    if zoo["policy"] != learner.policy:
        raise ConfigError(f"config file {str(path)!r}: cspr.algo {learner.zoo_algo!r} takes policy "
                          f"{learner.policy!r}; got {short_repr(zoo['policy'])}")
    unknown = set(zoo) - ZOO_KEYS - learner.keys
    if unknown:
        raise ConfigError(f"unknown config key(s) {short_repr(sorted(map(str, unknown)))} in {env_id!r} for "
                          f"{learner.cls} (cspr.algo {learner.zoo_algo!r}); allowed: {sorted(ZOO_KEYS | learner.keys)}")
    if cspr["init_from"] is not None and not isinstance(cspr["init_from"], str):
        raise ConfigError(f"cspr.init_from must be an agent folder path; got {short_repr(cspr['init_from'])}")
    zoo = copy.deepcopy(zoo)
    for key in ("policy_kwargs", "normalize"):
        if key in zoo:
            zoo[key] = read_zoo_string(key, zoo[key])
    n = zoo["n_timesteps"]
    if not (isinstance(n, (int, float)) and not isinstance(n, bool) and math.isfinite(n) and float(n).is_integer()
            and 1 <= n <= 10**10):
        raise ConfigError(f"config file {str(path)!r}: n_timesteps must be a whole number in [1, 1e10]; got "
                          f"{short_repr(n)}")
    zoo["n_timesteps"] = int(n)
    rules = {**RULES, "ent_coef": _entropy_coefficient} if learner.off_policy else RULES
    for block, values in ((env_id, zoo), ("cspr", cspr)):
        for key, value in values.items():
            if key in rules:
                try:
                    rules[key](key, value)
                except ValueError as e:
                    raise ConfigError(f"config file {str(path)!r}, block {block!r}: {e}") from None
    if cspr.get("policy_lag") == 1 and cspr["algo"] != "ppo":
        raise ConfigError(f"config file {str(path)!r}: cspr.policy_lag 1 (the update beside the next rollout, "
                          f"lagged.py) is built for cspr.algo 'ppo'; got algo {cspr['algo']!r}: set policy_lag: 0")
    if cspr["collector"] is None:  # lean where it is built (PPO), SB3's own for the other learners
        cspr["collector"] = "lean" if cspr["algo"] == "ppo" else "sb3"
    if cspr["collector"] == "lean" and cspr["algo"] != "ppo":
        raise ConfigError(f"config file {str(path)!r}: cspr.collector 'lean' (collector.py) is built for "
                          f"cspr.algo 'ppo'; got algo {cspr['algo']!r}: set collector: sb3, or leave it out")
    if cspr.get("lag_correction", "none") != "none" and cspr.get("policy_lag") != 1:
        raise ConfigError(f"config file {str(path)!r}: cspr.lag_correction {cspr['lag_correction']!r} corrects "
                          f"for a policy lag, and policy_lag is {cspr.get('policy_lag', 0)!r}: set policy_lag: 1, "
                          "or lag_correction: none")
    if "policy_kwargs" in zoo and not isinstance(zoo["policy_kwargs"], dict):
        raise ConfigError(f"config file {str(path)!r}: policy_kwargs must be a dict; got "
                          f"{short_repr(zoo['policy_kwargs'])}")
    try:
        check_policy_kwargs(zoo.get("policy_kwargs") or {})
    except ValueError as e:
        raise ConfigError(f"config file {str(path)!r}: {e}") from None
    norm = zoo.get("normalize", False)
    if isinstance(norm, dict):
        bad = sorted(map(str, set(norm) - NORMALIZE_KEYS))
        if bad:
            raise ConfigError(f"config file {str(path)!r}: unknown normalize key(s) {short_repr(bad)}; allowed: "
                              f"{sorted(NORMALIZE_KEYS)}")
    elif not isinstance(norm, bool):
        raise ConfigError(f"config file {str(path)!r}: normalize must be true, false or dict(...); got "
                          f"{short_repr(norm)}")
    _check_env_kwargs(env_id, zoo.get("env_kwargs") or {}, f"config file {str(path)!r}", check_env)
    try:
        check_buffer_memory(zoo, learner.off_policy)
    except ValueError as e:
        raise ConfigError(f"config file {str(path)!r}: {e}") from None
    return {"env_id": env_id, "zoo": zoo, "cspr": cspr, "text": text}


def learner_kwargs(zoo: dict) -> dict:
    """The env block's constructor arguments of its learner (what is not RL Zoo's own key); a
    train_freq [n, unit] as the tuple SB3 takes (as RL Zoo does)."""
    out = {k: v for k, v in zoo.items() if k not in {"n_timesteps", "policy", "n_envs", "normalize", "env_kwargs"}}
    if isinstance(out.get("train_freq"), list):
        out["train_freq"] = tuple(out["train_freq"])
    return out


def normalize_kwargs(zoo: dict) -> dict:
    """VecNormalize's keywords for the config's `normalize` (RL Zoo: true normalises both)."""
    norm = zoo.get("normalize", False)
    if isinstance(norm, dict):
        return norm
    return {"norm_obs": bool(norm), "norm_reward": bool(norm)}
