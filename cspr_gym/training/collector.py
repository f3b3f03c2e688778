"""PPO's rollout collector with less Python per env step, equal to SB3's collect_rollouts bit for bit
(`cspr: collector: lean`, the default; `sb3` is SB3's own).

Beside PPO's update, SB3's collect_rollouts is the serial part of a run on the batched env: Python
around small arrays, once per step of the vectorised env: the policy's forward through nn.Module calls and a
torch.distributions.Normal (its argument checks, its log_prob), VecNormalize's running statistics
through np.mean and np.var, and the rollout buffer's copies. LeanPPO's collector does the same
arithmetic in the same order with fewer calls:

- the policy: the same torch ops on the same tensors (F.linear, the activation, exp, the
  Gaussian's one normal_() draw for the batch, its log-density as Normal.log_prob writes it),
  without the modules' dispatch or a distribution object. A NaN mean, or a scale that is not
  positive and finite, goes to the policy's own forward: Normal's checks decide, and an
  error is torch's own;
- VecNormalize.step_wait's arithmetic after the wrapped env's step: RunningMeanStd.update
  with np.mean's and np.var's ufunc calls (the same sums, the same divisions by the count),
  the observation's normalisation and clip, the returns' statistics, the terminal
  observations' normalisation;
- the buffer's row written in place (RolloutBuffer.add without its copies).

The rest is SB3's own code: the callbacks (with the locals SB3's collector gives them),
Monitor's episode records (_update_info_buffer), the value bootstrap of a truncated
episode, the returns and advantages. Where the model or its env is of a kind this does not
cover (lean_reason names why: a policy other than an MLP actor-critic with a diagonal Gaussian,
gSDE, a dict observation, an env not wrapped by VecNormalize, ...), it is SB3's collect_rollouts.
tests/test_collector.py checks the weights, normalisation and rollouts of whole runs against
SB3's, on the dummy and the batched env.
"""

from __future__ import annotations

import math

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import PPO

_ACTIVATIONS = {th.nn.Tanh: th.tanh, th.nn.ReLU: th.relu}
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))  # as Normal.log_prob writes its constant


def _layers(net) -> list | None:
    """[(weight, bias, activation or None), ...] of an nn.Sequential of Linear layers each
    followed by at most one activation of _ACTIVATIONS; None for any other network."""
    if not isinstance(net, th.nn.Sequential):
        return None
    out = []
    for m in net:
        if type(m) is th.nn.Linear:
            out.append([m.weight, m.bias, None])
        elif type(m) in _ACTIVATIONS and out and out[-1][2] is None:
            out[-1][2] = _ACTIVATIONS[type(m)]
        else:
            return None
    return [tuple(x) for x in out]


def _run(layers, x):
    for w, b, act in layers:
        x = F.linear(x, w, b)
        if act is not None:
            x = act(x)
    return x


def lean_reason(model) -> str | None:
    """Why LeanPPO's collector cannot stand in for SB3's on this model (None: it can)."""
    from stable_baselines3.common.distributions import DiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor, MlpExtractor
    from stable_baselines3.common.vec_env import VecNormalize

    p = model.policy
    if type(p) is not ActorCriticPolicy:
        return f"the policy is a {type(p).__name__}, not SB3's ActorCriticPolicy (MlpPolicy)"
    if model.use_sde or type(p.action_dist) is not DiagGaussianDistribution or p.squash_output:
        return "the policy's actions are not an unsquashed diagonal Gaussian"
    if not p.share_features_extractor or type(p.features_extractor) is not FlattenExtractor:
        return "the policy's features are not SB3's FlattenExtractor, shared"
    if not isinstance(model.observation_space, spaces.Box) or not isinstance(model.action_space, spaces.Box):
        return "the observation or action space is not a Box"
    if model.observation_space.dtype != np.float32 or len(model.observation_space.shape) != 1:
        return "the observation is not a float32 vector"
    if type(p.mlp_extractor) is not MlpExtractor or any(
            _layers(n) is None for n in (p.mlp_extractor.policy_net, p.mlp_extractor.value_net)):
        return "the MLP is not Linear layers with Tanh or ReLU"
    if type(p.action_net) is not th.nn.Linear or type(p.value_net) is not th.nn.Linear:
        return "the action or value head is not one Linear layer"
    env = model.env
    if type(env) is not VecNormalize or isinstance(getattr(env, "obs_rms", None), dict):
        return "the env is not one VecNormalize (of an array observation) around the vectorised env"
    return None


class _Forward:
    """ActorCriticPolicy.forward(obs) under no_grad, bit for bit: (actions, values, log_probs), for
    a batch of n_envs observations. Made once a rollout: the layers' tensors are the ones the
    optimiser updates in place, and what depends on log_std alone (the Gaussian's scale, as
    DiagGaussianDistribution makes it for a batch, its square and log) is the same at every step
    of a rollout, so it is made here, once."""

    def __init__(self, policy, n_envs: int):
        mlp = policy.mlp_extractor
        self.policy = policy
        self.pi, self.vf = _layers(mlp.policy_net), _layers(mlp.value_net)
        self.action = (policy.action_net.weight, policy.action_net.bias)
        self.value = (policy.value_net.weight, policy.value_net.bias)
        self.shape = (-1, *policy.action_space.shape)
        with th.no_grad():
            log_std = policy.log_std
            self.std = th.ones((n_envs, log_std.shape[0]), dtype=log_std.dtype) * log_std.exp()  # proba_distribution
            self.two_var, self.log_scale = 2 * self.std**2, self.std.log()  # Normal.log_prob's
            self.valid = bool(((self.std > 0) & th.isfinite(self.std)).all())  # Normal's check of its scale

    def __call__(self, obs):
        x = obs.float()  # preprocess_obs of a Box; FlattenExtractor's flatten of a (n, d) batch is itself
        latent_pi, latent_vf = _run(self.pi, x), _run(self.vf, x)
        values = F.linear(latent_vf, *self.value)
        mean = F.linear(latent_pi, *self.action)
        if not self.valid or mean.shape != self.std.shape or np.isnan(mean.numpy()).any():
            return self.policy(obs)  # Normal's argument checks decide (and name what they refuse)
        actions = mean + th.empty(mean.shape, dtype=mean.dtype).normal_() * self.std  # Normal.rsample
        log_prob = (-((actions - mean) ** 2) / self.two_var - self.log_scale - _LOG_SQRT_2PI).sum(dim=1)
        return actions.reshape(self.shape), values, log_prob


def _rms_update(rms, arr: np.ndarray) -> None:
    """RunningMeanStd.update(arr): np.mean's and np.var's ufunc calls along axis 0 (numpy 2's
    _methods._mean and _var: the sums, the divisions by the count as an intp), then its own
    update_from_moments with the same arguments."""
    n = np.intp(arr.shape[0])
    mean = np.add.reduce(arr, axis=0, keepdims=True)
    np.true_divide(mean, n, out=mean, casting="unsafe")
    x = np.subtract(arr, mean)
    np.square(x, out=x)
    var = np.add.reduce(x, axis=0)
    if isinstance(var, np.ndarray):
        var = np.true_divide(var, n, out=var, casting="unsafe")
    else:  # a batch of scalars: np.var's numpy scalar
        var = var.dtype.type(var / n)
    rms.update_from_moments(mean.reshape(arr.shape[1:])[()], var, arr.shape[0])


def _normalized(vn, obs: np.ndarray) -> np.ndarray:
    """VecNormalize.normalize_obs of an array observation, without its deepcopy of the batch."""
    if not vn.norm_obs:
        return obs.copy()
    return vn._normalize_obs(obs, vn.obs_rms).astype(np.float32)


def _normalize_step(vn, obs, rewards, dones, infos):
    """What VecNormalize.step_wait makes of the wrapped env's step_wait, with its statistics updated."""
    vn.old_obs, vn.old_reward = obs, rewards
    if vn.training and vn.norm_obs:
        _rms_update(vn.obs_rms, obs)
    obs = _normalized(vn, obs)
    if vn.training:
        vn.returns = vn.returns * vn.gamma + rewards
        _rms_update(vn.ret_rms, vn.returns)
    rewards = vn.normalize_reward(rewards)
    if dones.any():
        for idx in np.flatnonzero(dones):
            if "terminal_observation" in infos[idx]:
                infos[idx]["terminal_observation"] = vn.normalize_obs(infos[idx]["terminal_observation"])
    vn.returns[dones] = 0
    return obs, rewards, dones, infos


class LeanCollector:
    """The collector of this module (its docstring) for an on-policy learner of SB3's, in place of
    OnPolicyAlgorithm.collect_rollouts where lean_reason allows; SB3's own where it does not (said
    once, on the first rollout)."""

    _lean_said = False

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_lean_said"]

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        """A rollout into `rollout_buffer` as OnPolicyAlgorithm.collect_rollouts fills it (False:
        a callback stopped it)."""
        from stable_baselines3.common.buffers import RolloutBuffer

        reason = ("it collects from an env other than its own" if env is not self.env else
                  "its rollout buffer's add() is not SB3's RolloutBuffer.add"
                  if type(rollout_buffer).add is not RolloutBuffer.add else lean_reason(self))
        if reason is not None:
            if not self._lean_said:
                print(f"collector: SB3's own ({reason})", flush=True)
                self._lean_said = True
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        n_steps = 0
        rollout_buffer.reset()
        callback.on_rollout_start()
        policy, inner, num_envs = self.policy, env.venv, env.num_envs
        forward = _Forward(policy, num_envs)
        low, high = self.action_space.low, self.action_space.high
        b = rollout_buffer
        act_shape = (b.n_envs, b.action_dim)
        while n_steps < n_rollout_steps:
            with th.no_grad():
                obs_tensor = th.as_tensor(self._last_obs)
                actions, values, log_probs = forward(obs_tensor)
            actions = actions.numpy()
            clipped_actions = np.clip(actions, low, high)
            inner.step_async(clipped_actions)
            new_obs, rewards, dones, infos = _normalize_step(env, *inner.step_wait())
            self.num_timesteps += num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            for idx, done in enumerate(dones):  # a truncated episode's value bootstrap, SB3's code
                if (
                    done
                    and infos[idx].get("terminal_observation") is not None
                    and infos[idx].get("TimeLimit.truncated", False)
                ):
                    terminal_obs = policy.obs_to_tensor(infos[idx]["terminal_observation"])[0]
                    with th.no_grad():
                        terminal_value = policy.predict_values(terminal_obs)[0]
                    rewards[idx] += self.gamma * terminal_value
            pos = b.pos  # RolloutBuffer.add, in place
            b.observations[pos] = self._last_obs
            b.actions[pos] = actions.reshape(act_shape)
            b.rewards[pos] = rewards
            b.episode_starts[pos] = self._last_episode_starts
            b.values[pos] = values.numpy().ravel()
            b.log_probs[pos] = log_probs.numpy()
            b.pos += 1
            if b.pos == b.buffer_size:
                b.full = True
            self._last_obs = new_obs
            self._last_episode_starts = dones
        with th.no_grad():
            values = policy.predict_values(th.as_tensor(new_obs))
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True


class LeanPPO(LeanCollector, PPO):
    """SB3's PPO with LeanCollector's rollouts (`cspr: collector: lean`)."""
