"""A recurrent policy (sb3-contrib's RecurrentPPO, `policy: MlpLstmPolicy`) through everything
`cspr train` does: train with validation and checkpoints, resume, ship, load without unpickling,
evaluate with its state carried through each episode and reset between episodes; its actions
checked against the LSTM written out by hand in numpy from its weights; the ONNX export refuses
it by name."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

from conftest import train_config  # noqa: E402

from cspr_gym.evaluation.evaluate import evaluate  # noqa: E402
from cspr_gym.evaluation.scoreboard import run_episode  # noqa: E402
from cspr_gym.training.agents import deterministic_policy, load_agent, ship_agent  # noqa: E402
from cspr_gym.training.config import ConfigError, load_config  # noqa: E402
from cspr_gym.training.train import train  # noqa: E402

LSTM = """cspr_gym/Ellipse-v0:
  n_timesteps: 512
  policy: MlpLstmPolicy
  n_envs: 2
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[16], vf=[16]), lstm_hidden_size=8)"
  n_steps: 128
  batch_size: 128
  n_epochs: 1
  env_kwargs:
    periods: 1
cspr:
  eval_freq: 256
  eval_episodes: 1
  checkpoint_freq: 256
"""


@pytest.fixture(scope="module")
def lstm_run(tmp_path_factory):
    return train_config(tmp_path_factory, LSTM, "lstm")


def _by_hand(model, vecnorm, observations):
    """The deterministic actions of the recurrent actor over one episode, from its weights:
    normalise, the LSTM cell (torch's gate order i, f, g, o) from a zero state, the actor's tanh
    MLP, the mean, the clip."""
    sd = {k: v.detach().numpy().astype(np.float64) for k, v in model.policy.state_dict().items()}
    hidden = sd["lstm_actor.weight_hh_l0"].shape[1]
    h, c, out = np.zeros(hidden), np.zeros(hidden), []
    sig = lambda x: 1.0 / (1.0 + np.exp(-x))  # noqa: E731
    for obs in observations:
        x = np.clip((obs - vecnorm.obs_mean) / np.sqrt(vecnorm.obs_var + vecnorm.epsilon), -vecnorm.clip_obs,
                    vecnorm.clip_obs)
        z = sd["lstm_actor.weight_ih_l0"] @ x + sd["lstm_actor.bias_ih_l0"] + sd["lstm_actor.weight_hh_l0"] @ h \
            + sd["lstm_actor.bias_hh_l0"]
        i, f, g, o = np.split(z, 4)
        c = sig(f) * c + sig(i) * np.tanh(g)
        h = sig(o) * np.tanh(c)
        y = np.tanh(sd["mlp_extractor.policy_net.0.weight"] @ h + sd["mlp_extractor.policy_net.0.bias"])
        out.append(np.clip(sd["action_net.weight"] @ y + sd["action_net.bias"], -1.0, 1.0))
    return np.array(out)


def test_recurrent_run_trains_validates_checkpoints_and_resumes(lstm_run):
    cfg, out = lstm_run
    for name in ("model.zip", "vecnormalize.npz", "agent.json", "checkpoint/state.json", "eval/evaluations.npz",
                 "best/agent.json"):
        assert (out / name).is_file(), name
    with np.load(out / "eval" / "evaluations.npz") as d:
        assert list(d["timesteps"]) == [256, 512]
    train(str(cfg), resume=str(out), timesteps=768, progress_bar=False)
    meta = json.loads((out / "agent.json").read_text())
    assert meta["num_timesteps"] == 768 and not meta["interrupted"]
    with np.load(out / "eval" / "evaluations.npz") as d:
        assert list(d["timesteps"]) == [256, 512, 768] and list(d["segment"]) == [0, 0, 1]


def test_recurrent_policy_carries_its_state_and_matches_the_lstm_by_hand(lstm_run):
    _, out = lstm_run
    model, vecnorm, cfg, _ = load_agent(out)
    assert type(model).__name__ == "RecurrentPPO"
    policy = deterministic_policy(model, vecnorm)
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, plant_seeds="test").unwrapped

    def episode():
        policy.reset()
        obs, _ = env.reset(seed=0, options={"plant_seed": 2_000_000})
        seen, acts, errors, done = [], [], [], False
        while not done:
            seen.append(obs)
            acts.append(policy(obs))
            obs, _, term, trunc, info = env.step(acts[-1])
            errors.append(info["position_error_mm"])
            done = term or trunc
        return np.array(seen), np.array(acts), math.sqrt(np.mean(np.square(errors)))

    seen, acts, rms = episode()
    assert len(acts) > 50
    np.testing.assert_allclose(acts, _by_hand(model, vecnorm, seen), atol=2e-5)
    # memory: the same observation after different histories gives different actions
    policy.reset()
    first = policy(seen[0])
    policy.reset()
    for obs in seen[:30]:
        policy(obs)
    assert np.abs(policy(seen[0]) - first).max() > 1e-6
    # reset starts afresh: the episode repeats exactly
    _, acts2, _ = episode()
    np.testing.assert_array_equal(acts2, acts)
    # evaluate scores the same episode; its second episode starts from a fresh state too
    rep = evaluate(str(out), episodes=2, controllers=["feedforward", "policy"])
    assert rep["plant_seeds"][0] == 2_000_000
    assert rep["policy"]["per_episode_rms_position_mm"][0] == pytest.approx(rms, rel=1e-12)
    policy.reset()
    fresh = run_episode(env, policy, rep["plant_seeds"][1], 1)
    for _ in range(40):  # leave a state behind: run_episode must reset it
        policy(seen[-1])
    again = run_episode(env, policy, rep["plant_seeds"][1], 1)
    np.testing.assert_array_equal(again["position_error_mm"], fresh["position_error_mm"])
    assert rep["policy"]["per_episode_rms_position_mm"][1] == pytest.approx(
        math.sqrt(np.mean(fresh["position_error_mm"] ** 2)), rel=1e-12)


def test_recurrent_agent_ships_and_its_export_is_refused_by_name(lstm_run, tmp_path):
    from cspr_gym.training.export import export_policy

    _, out = lstm_run
    agent = ship_agent(out, tmp_path / "agent")
    with pytest.raises(ValueError, match="RecurrentActorCriticPolicy.*MlpLstmPolicy.*LSTM state"):
        export_policy(str(agent), str(tmp_path / "p.onnx"))
    assert not (tmp_path / "p.onnx").exists()


def test_unknown_policy_is_refused_naming_the_choices(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(LSTM.replace("MlpLstmPolicy", "CnnLstmPolicy"))
    with pytest.raises(ConfigError, match=r"policy must be one of \['MlpLstmPolicy', 'MlpPolicy'\].*CnnLstmPolicy"):
        load_config(cfg)


def test_a_learner_whose_package_is_missing_is_named_with_its_install_command():
    from cspr_gym.training.algorithms import Algorithm

    algo = Algorithm("x", "MlpPolicy", "no_such_module_here", "X", "no_such_module_here", "P", frozenset(),
                     exportable=False, package="no-such-package")
    with pytest.raises(ImportError, match="learner 'x' of this config needs no-such-package .*install it with pip "
                                          "install no-such-package"):
        algo.load()
