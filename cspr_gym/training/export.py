"""`cspr export-policy`: an agent's deterministic policy as ONNX, for a real-time controller.

The graph takes the env's float32 observation (batch, N) and returns the float32 action
(batch, 6) in [-1, 1]: the observation normalisation (VecNormalize's mean, variance, epsilon and
clip) and the action clip are inside it, so a controller needs onnxruntime (or any ONNX
runtime) and nothing of Python's RL stack. The JSON sidecar says what the numbers mean:
observation layout with units, action scale, control rate, env id, trajectory and its
parameters, base controller, and the SHA-256 of the source model.
"""

from __future__ import annotations

import json
import pathlib
import warnings

import numpy as np

from cspr_gym.core.atomic import TEMP_PREFIX, atomic_write
from cspr_gym.core.outputs import check_output_file, json_with
from cspr_gym.training.agent_files import sha256
from cspr_gym.training.agents import load_agent, resolve_agent_dir
from cspr_gym.training.algorithms import algorithm_of

OPSET = 17


def _deterministic_actor(model, stats):
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    policy = model.policy
    if type(policy) is not ActorCriticPolicy or policy.use_sde:
        raise ValueError(f"policy type {type(policy).__name__} cannot be exported: only SB3's feed-forward "
                         "ActorCriticPolicy (MlpPolicy, Gaussian actions, no gSDE) is supported")

    class Actor(torch.nn.Module):
        """normalise -> features -> actor MLP -> mean action -> clip, as predict(deterministic=True)."""

        def __init__(self):
            super().__init__()
            self.features = policy.pi_features_extractor
            self.mlp = policy.mlp_extractor
            self.action_net = policy.action_net
            norm = stats.norm_obs
            mean = stats.obs_mean if norm else np.zeros_like(stats.obs_mean)
            inv = 1.0 / np.sqrt(stats.obs_var + stats.epsilon) if norm else np.ones_like(stats.obs_mean)
            self.register_buffer("mean", torch.tensor(mean, dtype=torch.float32))
            self.register_buffer("inv_std", torch.tensor(inv, dtype=torch.float32))
            self.clip = float(stats.clip_obs) if norm else float("inf")

        def forward(self, observation):
            x = torch.clamp((observation - self.mean) * self.inv_std, -self.clip, self.clip)
            latent = self.mlp.forward_actor(self.features(x))
            return torch.clamp(self.action_net(latent), -1.0, 1.0)

    return Actor().eval()


def sidecar(agent_dir: pathlib.Path, cfg: dict, meta: dict) -> dict:
    """What the ONNX file's inputs and outputs mean, from the agent's env."""
    import gymnasium as gym

    import cspr_gym  # noqa: F401

    env = gym.make(cfg["env_id"], **(cfg["zoo"].get("env_kwargs") or {})).unwrapped
    traj = env.reference.trajectory
    layout, index = [], 0
    for name, n, unit, bound, meaning in env.observation_layout:
        layout.append({"name": name, "indices": [index, index + n - 1], "unit": unit, "bound": bound,
                       "meaning": meaning})
        index += n
    out = {
        "format": f"cspr_gym policy, ONNX opset {OPSET}",
        "input": {"name": "observation", "dtype": "float32", "shape": ["batch", index]},
        "output": {"name": "action", "dtype": "float32", "shape": ["batch", 6], "range": [-1.0, 1.0]},
        "observation_layout": layout,
        "action": ("cable-length set-point correction per cable = action x residual_scale x action_scale_mm, "
                   "ramped over the step" if env.base is None else
                   "cable-length set-point correction per cable = clip(base correction + action x residual_scale, "
                   "-1, 1) x action_scale_mm, ramped over the step; the base correction is the base controller's, "
                   "observed as its observation entries"),
        "action_scale_mm": env.action_scale * 1000.0,
        "residual_scale": env.residual_scale,
        "control_rate_hz": 1.0 / env.dt,
        "drive_rate_hz": env.drive_steps / env.dt,
        "env_id": cfg["env_id"],
        "env_kwargs": cfg["zoo"].get("env_kwargs") or {},
        "trajectory": traj.name,
        "trajectory_parameters": {k: v for k, v in traj.parameters().items()},
        "transition_periods": env.reference.n_periods,
        "base_controller": env.base_controller_name,
        "source_model_sha256": sha256(agent_dir / meta["model"]),
        "source_agent": str(agent_dir),
    }
    env.close()
    return out


def export_policy(agent_dir: str | pathlib.Path, out: str | pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """Write the agent's policy to `out` (.onnx) and its sidecar beside it (.json); both atomic."""
    import torch

    out = pathlib.Path(out)
    if out.suffix != ".onnx":
        raise ValueError(f"--out must name an .onnx file; got {str(out)!r}")
    side = out.with_suffix(".json")
    # an .onnx already there is replaced only if its sidecar records it (this command wrote both);
    # the sidecar's name is never another command's file (--out AGENT/agent.onnx would name agent.json)
    check_output_file(side, "--out's sidecar", own=lambda p: json_with(p, ("onnx_sha256", "observation_layout")))
    check_output_file(out, "--out", own=lambda p: side.is_file() and json_with(side, ("onnx_sha256",))
                      and json.loads(side.read_text())["onnx_sha256"] == sha256(p))
    folder = resolve_agent_dir(agent_dir)
    model, stats, cfg, meta = load_agent(folder)
    algo = algorithm_of(cfg)
    if not algo.exportable:
        why = ("a recurrent policy also needs its LSTM state in and out" if algo.zoo_algo == "ppo_lstm" else
               f"{algo.cls}'s actor squashes its Gaussian through tanh, which this exporter does not write")
        raise ValueError(f"policy type {type(model.policy).__name__} ({cfg['zoo']['policy']}, {algo.cls}) cannot be "
                         f"exported: the ONNX graph here is a function of the observation alone, and {why}; only "
                         "SB3's feed-forward ActorCriticPolicy (PPO's MlpPolicy, Gaussian actions, no gSDE) is "
                         "supported")
    actor = _deterministic_actor(model, stats)
    example = torch.zeros(1, stats.obs_mean.shape[0])
    tmp = out.with_name(f"{TEMP_PREFIX}{out.name}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
            torch.onnx.export(actor, (example,), str(tmp), input_names=["observation"], output_names=["action"],
                              opset_version=OPSET, dynamic_axes={"observation": {0: "batch"}, "action": {0: "batch"}},
                              dynamo=False)
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    info = sidecar(folder, cfg, meta)
    info["onnx_sha256"] = sha256(out)
    atomic_write(str(side), lambda f: json.dump(info, f, indent=2))
    return out, side
