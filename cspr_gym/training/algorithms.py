"""The learners `cspr train` knows, keyed by the config's `policy` (RL Zoo's names), and a policy
that acts with one of their models, memory included.

    policy: MlpPolicy      PPO (stable-baselines3)            RL Zoo: --algo ppo
    policy: MlpLstmPolicy  RecurrentPPO (sb3-contrib): an LSTM RL Zoo: --algo ppo_lstm
                           before the actor's and critic's MLPs

One place to add a learner: its entry here (the class, its policy class, whether it exports);
the trainer, the loader, the validation callback and every evaluation go
through it. The ONNX export covers the policies whose entry says `exportable`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Algorithm:
    """A learner: where its classes live, and what the rest of cspr_gym must know of it."""

    zoo_algo: str       # RL Zoo's --algo for the same config
    module: str         # where the class lives
    cls: str
    policy_module: str
    policy_cls: str
    exportable: bool    # `cspr export` writes its ONNX
    package: str        # what to pip install where the module is missing

    def load(self):
        """(algorithm class, policy class); a missing package is named."""
        import importlib

        try:
            algo = getattr(importlib.import_module(self.module), self.cls)
            policy = getattr(importlib.import_module(self.policy_module), self.policy_cls)
        except ImportError as e:
            raise ImportError(f"the policy of this config needs {self.package} ({e}); install it with "
                              f"pip install {self.package}") from None
        return algo, policy


ALGORITHMS = {
    "MlpPolicy": Algorithm("ppo", "stable_baselines3", "PPO", "stable_baselines3.common.policies",
                           "ActorCriticPolicy", exportable=True, package="stable-baselines3"),
    "MlpLstmPolicy": Algorithm("ppo_lstm", "sb3_contrib", "RecurrentPPO", "sb3_contrib.common.recurrent.policies",
                               "RecurrentActorCriticPolicy", exportable=False,
                               package="sb3-contrib"),
}


def algorithm_of(zoo: dict) -> Algorithm:
    """The learner of a config's env block (its `policy`, checked by load_config)."""
    return ALGORITHMS[zoo["policy"]]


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
