"""Off-policy learners (SAC, sb3-contrib's TQC; `cspr: algo: sac` in a config) through everything
`cspr train` does: train with validation and checkpoints whose replay buffer is a plain npz,
resume with that buffer, ship, load without unpickling, evaluate; SAC's actions checked against
its actor written out by hand in numpy; the export refuses them by name; bad settings refused."""

import json

import gymnasium as gym
import numpy as np
import pytest
from conftest import train_config

from cspr_gym.control.observation import OBS_DIM, observation_slice
from cspr_gym.evaluation.evaluate import evaluate
from cspr_gym.training.agents import deterministic_policy, load_agent, observation_space_for, ship_agent
from cspr_gym.training.config import ConfigError, learner_kwargs, load_config
from cspr_gym.training.runs import load_replay_buffer
from cspr_gym.training.train import train

SAC = """cspr_gym/Ellipse-v0:
  n_timesteps: 512
  policy: MlpPolicy
  n_envs: 2
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(log_std_init=-3, net_arch=[16])"
  buffer_size: 2000
  learning_starts: 64
  batch_size: 32
  env_kwargs:
    periods: 1
cspr:
  algo: sac
  eval_freq: 256
  eval_episodes: 1
  checkpoint_freq: 256
"""


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    return train_config(tmp_path_factory, SAC, "sac")


def test_sac_run_checkpoints_its_replay_buffer_and_resumes_with_it(sac_run):
    cfg, out = sac_run
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["num_timesteps"] == 512 and state["replay_buffer"] == "replay_buffer_512.npz"
    with np.load(out / "checkpoint" / state["replay_buffer"], allow_pickle=False) as d:
        saved = {k: d[k] for k in d.files}
    assert saved["observations"].shape == (1000, 2, OBS_DIM)  # buffer_size over the 2 envs, the observation
    assert int(saved["pos"]) == 256 and not bool(saved["full"])  # 512 steps = 256 steps of 2 envs
    # the buffer holds the env's own observations, not the normalised ones: cos^2 + sin^2 of the phase is 1
    phase = saved["observations"][:256, :, observation_slice("phase")]
    np.testing.assert_allclose(np.square(phase).sum(-1), 1.0, atol=1e-5)
    assert not saved["observations"][256:].any()
    # a resume goes on with the buffer (the same arrays at the checkpoint's position), then adds to it
    model, _, loaded_cfg, _ = load_agent(out)
    load_replay_buffer(model, out / "checkpoint" / state["replay_buffer"], state["num_timesteps"])
    np.testing.assert_array_equal(model.replay_buffer.observations, saved["observations"])
    np.testing.assert_array_equal(model.replay_buffer.actions, saved["actions"])
    assert model.replay_buffer.pos == 256
    train(str(cfg), resume=str(out), timesteps=768, progress_bar=False)
    with np.load(out / "eval" / "evaluations.npz") as d:
        assert list(d["timesteps"]) == [256, 512, 768] and list(d["segment"]) == [0, 0, 1]
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    with np.load(out / "checkpoint" / state["replay_buffer"], allow_pickle=False) as d:
        assert int(d["pos"]) == 384
        np.testing.assert_array_equal(d["observations"][:256], saved["observations"][:256])  # kept, not refilled
    assert sorted(p.name for p in (out / "checkpoint").glob("replay_buffer_*")) == ["replay_buffer_768.npz"]


def test_a_replay_buffer_of_another_shape_or_position_is_refused_naming_the_file(sac_run, tmp_path):
    _, out = sac_run
    model, *_ = load_agent(out)
    bad = tmp_path / "replay_buffer_0.npz"
    fields = {k: np.zeros((10, 2, 3)) for k in ("observations", "next_observations", "actions", "rewards", "dones",
                                                 "timeouts")}
    np.savez(bad, pos=0, full=False, **fields)
    with pytest.raises(ValueError, match=r"replay buffer '.*replay_buffer_0.npz': array 'observations' has shape "
                                         r"\(10, 2, 3\)"):
        load_replay_buffer(model, bad, 0)
    fields = {k: getattr(model.replay_buffer, k) for k in fields}  # the right shapes, a position past the end
    np.savez(bad, pos=5000, full=False, **fields)
    with pytest.raises(ValueError, match=r"replay buffer '.*replay_buffer_0.npz': position 5000 is outside "
                                         r"\[0, 1000\)"):
        load_replay_buffer(model, bad, 0)
    np.savez(bad, pos=np.array([1, 2]), full=False, **fields)  # a position of the wrong shape: no traceback
    with pytest.raises(ValueError, match=r"array 'pos' has shape \(2,\) .* expected shape \(\)"):
        load_replay_buffer(model, bad, 0)
    np.savez(bad, pos=10, full=False, **fields)  # 20 transitions of 2 envs, for a checkpoint at step 512
    with pytest.raises(ValueError, match=r"holds 20 transitions \(position 10 of 2 env\(s\)\); its checkpoint is at "
                                         r"step 512: the buffer is not this checkpoint's"):
        load_replay_buffer(model, bad, 512)


def test_a_replay_buffer_whose_header_declares_a_huge_array_is_refused_before_allocating(sac_run, tmp_path):
    """A 2 kB npz whose .npy header declares 1.6 TiB: refused from the header, nothing allocated."""
    import zipfile

    _, out = sac_run
    model, *_ = load_agent(out)
    bad = tmp_path / "replay_buffer_0.npz"
    header = {"descr": "<f4", "fortran_order": False, "shape": (400_000_000_000, 2, 1)}
    with zipfile.ZipFile(bad, "w") as z:
        with z.open("observations.npy", "w") as f:
            np.lib.format.write_array_header_1_0(f, header)
            f.write(b"\0" * 64)
    assert bad.stat().st_size < 2048
    with pytest.raises(ValueError, match=r"arrays declare more than 8,589,934,592 bytes \(array 'observations'"):
        load_replay_buffer(model, bad, 0)


def test_checkpoints_during_training_hold_exactly_the_transitions_of_their_step_count(tmp_path, monkeypatch):
    """SB3 calls on_step before storing the step's transition: a checkpoint waits for the rollout's
    end, so each one's buffer holds one transition per env and step, as its state says."""
    import cspr_gym.training.callbacks as callbacks

    seen = []
    real = callbacks.save_checkpoint

    def spy(model, vecnorm, folder, total, wall, **kw):
        seen.append((int(model.num_timesteps), int(model.replay_buffer.pos) * model.replay_buffer.n_envs))
        real(model, vecnorm, folder, total, wall, **kw)

    monkeypatch.setattr(callbacks, "save_checkpoint", spy)
    cfg = tmp_path / "sac.yaml"
    cfg.write_text(SAC.replace("n_timesteps: 512", "n_timesteps: 192").replace("checkpoint_freq: 256",
                                                                                "checkpoint_freq: 64")
                   .replace("eval_freq: 256", "eval_freq: 1000"))
    train(str(cfg), out=str(tmp_path / "run"), progress_bar=False)
    assert [s for s, _ in seen] == [64, 128, 192] and all(steps == held for steps, held in seen), seen


@pytest.mark.parametrize("where", ["validation", "before_on_step"])
def test_an_interrupted_off_policy_run_checkpoints_a_buffer_it_can_resume_with(tmp_path, monkeypatch, where):
    """SB3 counts a step, runs the callbacks, then stores the step's transition. A Ctrl-C inside
    the validation at step 256 (the callbacks' slowest part): the checkpoint is at 256 with that
    step's transition stored as SB3 would have, and the evaluation due; a Ctrl-C after a step's
    count and before its callbacks (at 300): the count given back to 298. Either way the resume
    loads the buffer (its check: one transition per env and step) and finishes the run."""
    import cspr_gym.training.callbacks as callbacks
    from cspr_gym.training.algorithms import ActingPolicy
    from cspr_gym.training.runs import read_evaluations

    if where == "validation":
        real = callbacks.validation_episodes

        def cut(env, n, seed, policy_step, normalised_reward):
            if isinstance(policy_step, ActingPolicy):
                raise KeyboardInterrupt
            return real(env, n, seed, policy_step, normalised_reward)

        monkeypatch.setattr(callbacks, "validation_episodes", cut)
        at, due = 256, True
    else:
        real_update = callbacks.UnstoredStep.update_locals

        def update(self, locals_):
            if self.model.num_timesteps == 300:
                raise KeyboardInterrupt
            real_update(self, locals_)

        monkeypatch.setattr(callbacks.UnstoredStep, "update_locals", update)
        at, due = 298, False
    cfg = tmp_path / "sac.yaml"
    cfg.write_text(SAC)
    out = train(str(cfg), out=str(tmp_path / "run"), progress_bar=False)
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["num_timesteps"] == at and state["validation_due"] is due
    with np.load(out / "checkpoint" / state["replay_buffer"], allow_pickle=False) as d:
        assert int(d["pos"]) * 2 == at and not bool(d["full"])
        if where == "validation":  # the stored transition holds the env's own observation (phase on the circle)
            phase = d["observations"][at // 2 - 1, :, observation_slice("phase")]
            np.testing.assert_allclose(np.square(phase).sum(-1), 1.0, atol=1e-5)
    monkeypatch.undo()
    train(str(cfg), resume=str(out), progress_bar=False)
    meta = json.loads((out / "agent.json").read_text())
    assert meta["num_timesteps"] >= 512 and not meta["interrupted"]
    steps = read_evaluations(out)["timesteps"].tolist()
    assert steps[0] == 256 and len(steps) == len(set(steps))  # the cut evaluation made once, on resume


def _sac_by_hand(model, stats, obs):
    """SAC's deterministic action from its weights: normalise, the actor's ReLU MLP, the mean, tanh."""
    sd = {k: v.detach().numpy().astype(np.float64) for k, v in model.policy.state_dict().items()}
    x = np.clip((obs - stats.obs_mean) / np.sqrt(stats.obs_var + stats.epsilon), -stats.clip_obs, stats.clip_obs)
    h = np.maximum(0.0, sd["actor.latent_pi.0.weight"] @ x + sd["actor.latent_pi.0.bias"])
    return np.tanh(sd["actor.mu.weight"] @ h + sd["actor.mu.bias"])


def test_sac_agent_acts_as_its_actor_by_hand_ships_evaluates_and_refuses_export(sac_run, tmp_path):
    from cspr_gym.training.export import export_policy

    _, out = sac_run
    agent = ship_agent(out, tmp_path / "agent")
    model, stats, cfg, _ = load_agent(agent)
    assert type(model).__name__ == "SAC" and cfg["cspr"]["algo"] == "sac"
    policy = deterministic_policy(model, stats)
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, plant_seeds="test")
    obs, _ = env.reset(seed=0)
    for _ in range(40):
        act = policy(obs)
        np.testing.assert_allclose(act, _sac_by_hand(model, stats, obs), atol=1e-5)
        obs, *_ = env.step(act)
    assert np.abs(act).max() > 1e-3
    rep = evaluate(str(agent), episodes=1, controllers=["feedforward", "policy"])
    assert rep["policy"]["rms_position_mm"] > 0
    with pytest.raises(ValueError, match="SACPolicy.*MlpPolicy, SAC.*tanh"):
        export_policy(str(agent), str(tmp_path / "p.onnx"))
    assert not (tmp_path / "p.onnx").exists()


def test_tqc_trains_checkpoints_and_loads(tmp_path_factory):
    pytest.importorskip("sb3_contrib")
    text = SAC.replace("algo: sac", "algo: tqc").replace("n_timesteps: 512", "n_timesteps: 256").replace(
        "batch_size: 32", "batch_size: 32\n  top_quantiles_to_drop_per_net: 1")
    _, out = train_config(tmp_path_factory, text, "tqc")
    model, stats, cfg, _ = load_agent(out)
    assert type(model).__name__ == "TQC" and model.top_quantiles_to_drop_per_net == 1
    assert json.loads((out / "checkpoint" / "state.json").read_text())["replay_buffer"] == "replay_buffer_256.npz"
    obs = gym.make("cspr_gym/Ellipse-v0", periods=1).reset(seed=0)[0]
    assert deterministic_policy(model, stats)(obs).shape == (6,)
    assert observation_space_for(cfg["zoo"])[0].shape == obs.shape


@pytest.mark.parametrize("change, message", [
    (("algo: sac", "algo: ddpg"), r"cspr.algo must be one of \['ppo', 'ppo_lstm', 'sac', 'tqc'\].*got 'ddpg'"),
    (("policy: MlpPolicy", "policy: MlpLstmPolicy"), r"cspr.algo 'sac' takes policy 'MlpPolicy'; got 'MlpLstmPolicy'"),
    (("batch_size: 32", "batch_size: 32\n  n_epochs: 4"), r"unknown config key\(s\) \['n_epochs'\] in "
                                                          r"'cspr_gym/Ellipse-v0' for SAC \(cspr.algo 'sac'\)"),
    (("batch_size: 32", "batch_size: 32\n  ent_coef: autox"), r"ent_coef must be a number > 0, 'auto' or 'auto_x'"),
    (("batch_size: 32", "batch_size: 32\n  ent_coef: auto_0"), r"ent_coef must be .*got 'auto_0'"),
    (("batch_size: 32", "batch_size: 32\n  train_freq: [4, hour]"), r"train_freq\[1\] must be one of"),
    (("batch_size: 32", "batch_size: 32\n  gradient_steps: 0"), r"gradient_steps must be -1 .* or a whole number"),
    (("batch_size: 32", "batch_size: 32\n  tau: 0"), r"tau must be"),
    (("batch_size: 32", "batch_size: 32\n  top_quantiles_to_drop_per_net: 2"),
     r"unknown config key\(s\) \['top_quantiles_to_drop_per_net'\].*for SAC"),
])
def test_bad_off_policy_settings_are_refused_by_name(tmp_path, change, message):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(SAC.replace(*change))
    with pytest.raises(ConfigError, match=message):
        load_config(cfg)


def test_off_policy_settings_that_are_allowed_load(tmp_path):
    cfg = tmp_path / "ok.yaml"
    cfg.write_text(SAC.replace("batch_size: 32", "batch_size: 32\n  ent_coef: auto_0.1\n  train_freq: [1, episode]\n"
                                                 "  gradient_steps: -1\n  target_entropy: -3.0"))
    zoo = load_config(cfg)["zoo"]
    assert zoo["ent_coef"] == "auto_0.1" and zoo["train_freq"] == [1, "episode"]
    assert learner_kwargs(zoo)["train_freq"] == (1, "episode")  # the tuple SB3 takes, as RL Zoo makes it
    ppo = tmp_path / "ppo.yaml"
    ppo.write_text(SAC.replace("  algo: sac\n", "").replace("  buffer_size: 2000\n  learning_starts: 64\n", ""))
    assert load_config(ppo)["cspr"]["algo"] == "ppo"  # a config without algo: its policy's default


@pytest.mark.parametrize("name, message", [
    (None, r"names no replay buffer, and this run's learner is off-policy"),  # a dropped buffer
    *[(name, r"'replay_buffer' is .*; a checkpoint at step (\d+) names its own file 'replay_buffer_\1.npz' "
             r"\(never a path\)") for name in ("../../replay_buffer_512.npz", "/tmp/replay_buffer_512.npz",
                                                "replay_buffer_0.npz")],
])
def test_a_resume_refuses_a_dropped_replay_buffer_or_one_named_by_a_path(sac_run, tmp_path, name, message):
    import shutil

    _, out = sac_run
    run = tmp_path / "run"
    shutil.copytree(out, run)
    state_path = run / "checkpoint" / "state.json"
    state = json.loads(state_path.read_text())
    state_path.write_text(json.dumps({**state, "replay_buffer": name}))
    with pytest.raises(ValueError, match=message):
        train(str(run / "config.yaml"), resume=str(run), progress_bar=False)
