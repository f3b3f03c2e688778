"""ONNX export: parity with SB3's deterministic predict, the same closed-loop episode, refusals."""

import json

import gymnasium as gym
import numpy as np
import pytest

import cspr_gym  # noqa: F401
from cspr_gym.cli import main
from cspr_gym.evaluation.evaluate import evaluate
from cspr_gym.evaluation.scoreboard import held_out_plant_seeds
from cspr_gym.training.agents import load_agent
from cspr_gym.training.export import export_policy

ort = pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("onnx") / "policy.onnx"
    assert main(["export-policy", "agents/combined", "--out", str(out)]) == 0
    return out


def _session(path):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), opts)


def test_onnx_equals_sb3_predict_on_recorded_observations(exported):
    """The observations of two episodes of the policy itself (1,720): the ONNX action equals SB3's
    predict(deterministic=True) (clipped to the action space, as the evaluation acts) to 1e-5."""
    model, stats, cfg, _ = load_agent("agents/combined")
    env = gym.make(cfg["env_id"], **cfg["zoo"]["env_kwargs"]).unwrapped
    observations = []
    for plant in (2_000_001, 2_000_002):
        obs, _ = env.reset(seed=0, options={"plant_seed": plant})
        done = False
        while not done:
            observations.append(obs)
            action, _ = model.predict(stats.normalize_obs(obs[None]), deterministic=True)
            obs, _, term, trunc, _ = env.step(np.clip(action[0], -1, 1).astype(np.float32))
            done = term or trunc
    batch = np.array(observations, np.float32)
    assert len(batch) >= 1000
    reference, _ = model.predict(stats.normalize_obs(batch), deterministic=True)
    onnx_action = _session(exported).run(None, {"observation": batch})[0]
    assert onnx_action.dtype == np.float32 and onnx_action.shape == (len(batch), 6)
    np.testing.assert_allclose(onnx_action, np.clip(reference, -1, 1), atol=1e-5, rtol=0)
    assert np.all(np.abs(onnx_action) <= 1.0)


def test_closed_loop_with_onnx_alone_matches_cspr_evaluate(exported):
    """An episode driven by onnxruntime alone (cspr_gym only as the env) has the RMS position
    error that `cspr evaluate` reports for the policy on that plant, to 1e-3 relative."""
    side = json.loads(exported.with_suffix(".json").read_text())
    sess = _session(exported)
    env = gym.make(side["env_id"], **side["env_kwargs"]).unwrapped
    plant = held_out_plant_seeds(1, 0)[0]
    obs, _ = env.reset(seed=0, options={"plant_seed": plant})
    errors, done = [], False
    while not done:
        action = sess.run(None, {"observation": obs[None]})[0][0]
        obs, _, term, trunc, info = env.step(action)
        errors.append(info["position_error_mm"])
        done = term or trunc
    rms = float(np.sqrt(np.mean(np.square(errors))))
    rep = evaluate("agents/combined", episodes=1, controllers=["policy"])
    assert rms == pytest.approx(rep["policy"]["per_episode_rms_position_mm"][0], rel=1e-3)


def test_sidecar_says_what_the_numbers_mean(exported):
    side = json.loads(exported.with_suffix(".json").read_text())
    # the shipped combined agent is a residual on the task-space PI: 39 entries and the base's correction
    assert side["input"]["shape"] == ["batch", 45] and side["output"]["range"] == [-1.0, 1.0]
    assert [e["name"] for e in side["observation_layout"]][:2] == ["position_error", "orientation_error"]
    assert side["observation_layout"][0]["unit"] == "mm" and side["observation_layout"][-2]["indices"] == [33, 38]
    assert side["observation_layout"][-1]["name"] == "base_correction"
    assert side["observation_layout"][-1]["indices"] == [39, 44]
    assert side["action_scale_mm"] == 10.0 and side["control_rate_hz"] == 50.0
    assert side["trajectory"] == "combined" and side["base_controller"] == "task_pi"
    meta = json.loads(open("agents/combined/agent.json").read())
    assert side["source_model_sha256"] == meta["sha256"]["model.zip"]


def test_unsupported_policies_and_outputs_are_refused(tmp_path):
    from stable_baselines3 import PPO

    from cspr_gym.training.export import _deterministic_actor

    env = gym.make("cspr_gym/Ellipse-v0", periods=1).unwrapped
    sde = PPO("MlpPolicy", env, use_sde=True, n_steps=64, device="cpu")
    _, stats, _, _ = load_agent("agents/ellipse")
    with pytest.raises(ValueError, match="cannot be exported"):
        _deterministic_actor(sde, stats)
    with pytest.raises(ValueError, match=r"--out must name an .onnx file"):
        export_policy("agents/ellipse", tmp_path / "policy.txt")
