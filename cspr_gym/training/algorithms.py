"""The learners `cspr train` knows, keyed by RL Zoo's `--algo` (the config's `cspr: algo`), and
a policy that acts with one of their models, memory included.

    algo      policy          learner
    ppo       MlpPolicy       PPO (stable-baselines3), the default for MlpPolicy
    ppo_lstm  MlpLstmPolicy   RecurrentPPO (sb3-contrib): an LSTM before the actor's and critic's
                              MLPs, the default for MlpLstmPolicy
    sac       MlpPolicy       SAC (stable-baselines3), off-policy: its replay buffer goes into
                              every checkpoint, so a resumed run goes on with it
    tqc       MlpPolicy       TQC (sb3-contrib), SAC with truncated quantile critics

One place to add a learner: its entry here (the class, its policy class, the constructor
arguments a config may give it, whether it exports, whether it keeps a replay buffer); the
config check, the trainer, the loader, the validation callback and every evaluation go through
it. The ONNX export covers the policies whose entry says `exportable`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# constructor arguments a config's env block may give each kind of learner (RL Zoo's names)
ON_POLICY_KEYS = frozenset({"learning_rate", "n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range",
                            "clip_range_vf", "normalize_advantage", "ent_coef", "vf_coef", "max_grad_norm", "use_sde",
                            "sde_sample_freq", "target_kl", "stats_window_size"})
OFF_POLICY_KEYS = frozenset({"learning_rate", "buffer_size", "learning_starts", "batch_size", "tau", "gamma",
                             "train_freq", "gradient_steps", "ent_coef", "target_update_interval", "target_entropy",
                             "use_sde", "sde_sample_freq", "use_sde_at_warmup", "stats_window_size"})


@dataclass(frozen=True)
class Algorithm:
    """A learner: where its classes live, and what the rest of cspr_gym must know of it."""

    zoo_algo: str       # RL Zoo's --algo for the same config (the config's cspr: algo)
    policy: str         # the config's policy name (RL Zoo's)
    module: str         # where the class lives
    cls: str
    policy_module: str
    policy_cls: str
    keys: frozenset     # the constructor arguments a config may give it
    exportable: bool    # `cspr export-policy` writes its ONNX
    package: str        # what to pip install where the module is missing
    off_policy: bool = False  # keeps a replay buffer (saved with each checkpoint)

    def load(self):
        """(algorithm class, policy class); a missing package is named."""
        import importlib

        try:
            algo = getattr(importlib.import_module(self.module), self.cls)
            policy = getattr(importlib.import_module(self.policy_module), self.policy_cls)
        except ImportError as e:
            raise ImportError(f"the learner {self.zoo_algo!r} of this config needs {self.package} ({e}); install it "
                              f"with pip install {self.package}") from None
        return algo, policy


ALGORITHMS = {
    "ppo": Algorithm("ppo", "MlpPolicy", "stable_baselines3", "PPO", "stable_baselines3.common.policies",
                     "ActorCriticPolicy", ON_POLICY_KEYS, exportable=True, package="stable-baselines3"),
    "ppo_lstm": Algorithm("ppo_lstm", "MlpLstmPolicy", "sb3_contrib", "RecurrentPPO",
                          "sb3_contrib.common.recurrent.policies", "RecurrentActorCriticPolicy", ON_POLICY_KEYS,
                          exportable=False, package="sb3-contrib"),
    "sac": Algorithm("sac", "MlpPolicy", "stable_baselines3", "SAC", "stable_baselines3.sac.policies", "SACPolicy",
                     OFF_POLICY_KEYS, exportable=False, package="stable-baselines3", off_policy=True),
    "tqc": Algorithm("tqc", "MlpPolicy", "sb3_contrib", "TQC", "sb3_contrib.tqc.policies", "TQCPolicy",
                     OFF_POLICY_KEYS | {"top_quantiles_to_drop_per_net"}, exportable=False, package="sb3-contrib",
                     off_policy=True),
}
DEFAULT_ALGO = {"MlpPolicy": "ppo", "MlpLstmPolicy": "ppo_lstm"}  # a config without cspr: algo
LEARNER_KEYS = frozenset().union(*(a.keys for a in ALGORITHMS.values()))  # what any learner's config may give
POLICIES = sorted(DEFAULT_ALGO)


def algorithm_of(cfg: dict) -> Algorithm:
    """The learner of a loaded config (its `cspr: algo`, checked and filled in by load_config)."""
    return ALGORITHMS[cfg["cspr"]["algo"]]


def learner_classes(cfg: dict):
    """(algorithm class, policy class) that a loaded config trains and loads with: its algo's, or
    with `cspr: policy_lag: 1` (PPO only, load_config checks) LaggedPPO, PPO with each update
    beside the next rollout (lagged.py), DecoupledLaggedPPO with `lag_correction: decoupled`; and
    for PPO with `cspr: collector: lean` (its default), the same learner with collector.py's
    rollouts, SB3's bit for bit (LeanPPO, LeanLaggedPPO, LeanDecoupledLaggedPPO)."""
    algo, policy = algorithm_of(cfg).load()
    lean = cfg["cspr"].get("collector") == "lean"
    if cfg["cspr"].get("policy_lag", 0):
        from cspr_gym.training import lagged

        decoupled = cfg["cspr"].get("lag_correction") == "decoupled"
        algo = {(False, False): lagged.LaggedPPO, (True, False): lagged.DecoupledLaggedPPO,
                (False, True): lagged.LeanLaggedPPO, (True, True): lagged.LeanDecoupledLaggedPPO}[(decoupled, lean)]
    elif lean:
        from cspr_gym.training.collector import LeanPPO

        algo = LeanPPO
    return algo, policy


class ActingPolicy:
    """obs -> action of a model as it acts when evaluated: the Gaussian's mean of the
    (normalised) observation, clipped to the action space. A recurrent model's state goes from
    one call to the next and starts again at reset() (run_episode and the validation callback
    call it at every episode's start). Takes one observation (obs_dim,) or a batch of one
    (1, obs_dim) and answers in the same form."""

    def __init__(self, model, normalize=None):
        self.model = model
        self.normalize = normalize
        self.recurrent = getattr(model.policy, "lstm_actor", None) is not None  # its predict() takes a state
        self.reset()

    def reset(self) -> None:
        """A new episode: a recurrent state starts from zero at the next call."""
        self._state = None
        self._start = np.ones((1,), dtype=bool)

    def __call__(self, obs):
        obs = np.asarray(obs, np.float32)
        batch = obs[None] if obs.ndim == 1 else obs
        if self.normalize is not None:
            batch = self.normalize(batch)
        if self.recurrent:
            action, self._state = self.model.predict(batch, state=self._state, episode_start=self._start,
                                                     deterministic=True)
            self._start = np.zeros((1,), dtype=bool)
        else:
            action, _ = self.model.predict(batch, deterministic=True)
        action = np.clip(action, -1.0, 1.0).astype(np.float32)
        return action[0] if obs.ndim == 1 else action
