"""Training, saving, loading, evaluating and resuming; shipped agents; bad input."""

import json
import math
import pathlib

import gymnasium as gym
import numpy as np
import pytest
from conftest import TINY, train_config, train_until

from cspr_gym.evaluation.evaluate import evaluate
from cspr_gym.training import train as train_mod
from cspr_gym.training.agent_files import save_agent
from cspr_gym.training.agents import deterministic_policy, load_agent
from cspr_gym.training.config import ConfigError, load_config
from cspr_gym.training.runs import read_evaluations
from cspr_gym.training.train import train

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    return train_config(tmp_path_factory, TINY, "tiny")


def test_train_save_load_evaluate(tiny_run):
    _, out = tiny_run
    for name in ("model.zip", "vecnormalize.npz", "config.yaml", "agent.json", "checkpoint/state.json",
                 "progress.json", "eval/evaluations.npz", "best/agent.json"):
        assert (out / name).is_file(), name
    meta = json.loads((out / "agent.json").read_text())
    assert meta["num_timesteps"] == 1024 and meta["env_steps_per_s"] > 0 and not meta["interrupted"]
    model, vecnorm, cfg, _ = load_agent(out)
    assert cfg["env_id"] == "cspr_gym/Ellipse-v0" and vecnorm.norm_obs
    rep = evaluate(str(out), episodes=1)
    for side in ("baseline", "policy"):
        for key in ("rms_position_mm", "max_position_mm", "rms_orientation_deg", "tension_min_N",
                    "tension_max_N", "slack_time_s"):
            assert np.isfinite(rep[side][key])
    # the same episode run here by hand: the first test plant, noise seed 0, the policy and a zero action
    assert rep["plant_seeds"] == [2_000_000]
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, plant_seeds="test").unwrapped
    policy = deterministic_policy(model, vecnorm)

    def rms(act):
        obs, _ = env.reset(seed=0, options={"plant_seed": 2_000_000})
        errors, done = [], False
        while not done:
            obs, _, term, trunc, info = env.step(act(obs))
            errors.append(info["position_error_mm"])
            done = term or trunc
        return math.sqrt(np.mean(np.square(errors)))

    base, pol = rms(lambda obs: np.zeros(6, np.float32)), rms(policy)
    assert rep["baseline"]["rms_position_mm"] == pytest.approx(base, rel=1e-12)
    assert rep["policy"]["rms_position_mm"] == pytest.approx(pol, rel=1e-12)
    assert rep["ratio_rms_position"] == pytest.approx(pol / base, rel=1e-12)


def test_resume_continues_from_the_checkpoint(tiny_run):
    cfg, out = tiny_run
    train(str(cfg), timesteps=1536, resume=str(out), progress_bar=False)
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["num_timesteps"] == 1536
    assert json.loads((out / "agent.json").read_text())["num_timesteps"] == 1536


def test_ctrl_c_saves_a_resumable_checkpoint(tmp_path, monkeypatch):
    from stable_baselines3.common.callbacks import BaseCallback

    class Interrupt(BaseCallback):
        def _on_step(self):
            if self.num_timesteps >= 300:
                raise KeyboardInterrupt
            return True

    orig = train_mod._callbacks
    monkeypatch.setattr(train_mod, "_callbacks", lambda *a, **k: orig(*a, **k) + [Interrupt()])
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out = train(str(cfg), out=str(tmp_path / "run"), progress_bar=False)
    meta = json.loads((out / "agent.json").read_text())
    assert meta["interrupted"] and 300 <= meta["num_timesteps"] < 1024
    assert json.loads((out / "checkpoint" / "state.json").read_text())["segment"] == 0
    monkeypatch.setattr(train_mod, "_callbacks", orig)
    train(str(cfg), resume=str(out), progress_bar=False)
    steps = json.loads((out / "agent.json").read_text())["num_timesteps"]
    assert 1024 <= steps < 1024 + 256  # PPO stops at the end of a rollout of n_steps = 256
    # the first segment made no evaluation (stopped before step 512): the resumed one is still the
    # second, by its checkpoint (the record alone numbered it 0)
    from cspr_gym.training.runs import read_evaluations

    segments = read_evaluations(out)["segment"].tolist()
    assert segments and set(segments) == {1}
    assert json.loads((out / "checkpoint" / "state.json").read_text())["segment"] == 1


def test_a_signal_during_the_update_stops_the_run_when_the_update_ends(tmp_path, monkeypatch):
    """A SIGINT that comes during PPO's update (sent from inside it, after the first of its two
    gradient steps) stops the run when the update ends: the saved weights and optimiser state
    are those of a run stopped right after that whole update (by a KeyboardInterrupt at the next
    rollout's start), where a stop at the signal saved them updated halfway."""
    import os
    import signal

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAtTheNextRollout(BaseCallback):
        def _on_step(self):
            return True

        def _on_rollout_start(self):
            if self.num_timesteps >= 256:
                raise KeyboardInterrupt

    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    orig = train_mod._callbacks
    monkeypatch.setattr(train_mod, "_callbacks", lambda *a, **k: orig(*a, **k) + [StopAtTheNextRollout()])
    whole = train(str(cfg), out=str(tmp_path / "whole"), progress_bar=False)
    monkeypatch.setattr(train_mod, "_callbacks", orig)
    real_step, steps = torch.optim.Adam.step, []

    def step(self, *a, **k):
        out = real_step(self, *a, **k)
        steps.append(1)
        if len(steps) == 1:
            os.kill(os.getpid(), signal.SIGINT)
        return out

    monkeypatch.setattr(torch.optim.Adam, "step", step)
    cut = train(str(cfg), out=str(tmp_path / "cut"), progress_bar=False)
    assert len(steps) == 2  # the update went on to its second gradient step
    for run in (whole, cut):
        meta = json.loads((run / "agent.json").read_text())
        assert meta["interrupted"] == "SIGINT" and meta["num_timesteps"] == 256, run.name
    a, b = (PPO.load(run / "model.zip", device="cpu") for run in (whole, cut))
    pa, pb = a.policy.state_dict(), b.policy.state_dict()
    assert pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)
    oa, ob = a.policy.optimizer.state_dict()["state"], b.policy.optimizer.state_dict()["state"]
    assert oa.keys() == ob.keys() and all(torch.equal(oa[k]["exp_avg"], ob[k]["exp_avg"]) for k in oa)


@pytest.mark.parametrize("cut_at", [512, 1024])  # mid-run, and the run's last step
def test_an_evaluation_cut_short_is_made_on_resume(tmp_path, monkeypatch, cut_at):
    """A Ctrl-C (Ray's cancel and SIGTERM raise the same KeyboardInterrupt) inside the evaluation
    at a step: the checkpoint at that step says the evaluation is due, and the resumed run makes
    it first, so the record holds every step of the grid once (the CI failure of stop 38: a
    sweep's trial resumed at 512 without its evaluation at 512)."""
    from cspr_gym.training import callbacks
    from cspr_gym.training.algorithms import ActingPolicy
    from cspr_gym.training.runs import read_evaluations

    real, begun = callbacks.validation_episodes, []

    def cut(env, n, seed, policy_step, normalised_reward):
        if isinstance(policy_step, ActingPolicy):  # the model's evaluation, not the baseline's
            begun.append(int(policy_step.model.num_timesteps))
            if begun == list(range(512, cut_at + 1, 512)):
                raise KeyboardInterrupt
        return real(env, n, seed, policy_step, normalised_reward)

    monkeypatch.setattr(callbacks, "validation_episodes", cut)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out = train(str(cfg), out=str(tmp_path / "run"), progress_bar=False)
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["num_timesteps"] == cut_at and state["validation_due"] is True
    assert json.loads((out / "agent.json").read_text())["interrupted"] == "SIGINT"
    assert read_evaluations(out).get("timesteps", np.array([])).tolist() == list(range(512, cut_at, 512))
    train(str(cfg), resume=str(out), progress_bar=False)
    rec = read_evaluations(out)
    assert rec["timesteps"].tolist() == [512, 1024]
    assert len(set(rec["segment"].tolist())) == (2 if cut_at > 512 else 1)  # both made on resume where cut at 512
    assert begun == [512, 512, 1024] if cut_at == 512 else [512, 1024, 1024]
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["num_timesteps"] == 1024 and state["validation_due"] is False
    assert not json.loads((out / "agent.json").read_text())["interrupted"]


def test_a_batched_run_steps_on_the_threads_it_is_given(tmp_path):
    """train(env_threads=...) (what a sweep's trial passes: the CPUs Ray gave it) sets the batched
    env's threads, recorded in agent.json; a bad value is refused by name before anything is written."""
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY.replace("n_envs: 1", "n_envs: 2").replace("n_timesteps: 1024", "n_timesteps: 512")
                   .replace("checkpoint_freq: 512", "checkpoint_freq: 512\n  vec_env: batched"))
    out = train(str(cfg), out=str(tmp_path / "run"), progress_bar=False, env_threads=1)
    meta = json.loads((out / "agent.json").read_text())
    assert meta["vec_env"] == "batched" and meta["vec_env_threads"] == 1 and meta["n_envs"] == 2
    with pytest.raises(ValueError, match="env_threads"):
        train(str(cfg), out=str(tmp_path / "run2"), progress_bar=False, env_threads=0)
    assert not (tmp_path / "run2").exists()


def test_sigterm_saves_a_resumable_checkpoint(tmp_path):
    import os
    import signal

    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY.replace("n_timesteps: 1024", "n_timesteps: 1000000"))
    out = tmp_path / "run"
    proc, lines = train_until(cfg, out, "validation at step 512:")  # the first validation, at step 512
    os.kill(proc.pid, signal.SIGTERM)
    text, _ = proc.communicate(timeout=120)
    text = "".join(lines) + text
    assert proc.returncode == 128 + signal.SIGTERM, text  # 143: `cspr train ... && cspr ship ...` does not ship
    meta = json.loads((out / "agent.json").read_text())
    assert meta["interrupted"] == "SIGTERM" and meta["num_timesteps"] >= 512
    assert "--resume" in text


class _LikeTorchsZipWriter:
    """A writer whose clean-up, after an exception inside it, raises its own error in its place,
    as torch's zip writer does when stopped halfway ("unexpected pos")."""

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        if kind is not None:
            raise RuntimeError("unexpected pos: a writer stopped halfway")


@pytest.mark.parametrize("module, name", [("cspr_gym.training.runs", "save_model"),  # the checkpoint
                                          ("cspr_gym.training.callbacks", "save_agent"),  # a validation's best/
                                          ("cspr_gym.training.callbacks", "atomic_write")])  # its row of the record
def test_a_sigterm_during_a_write_of_the_run_stops_it_once_the_write_is_whole(tmp_path, monkeypatch, module, name):
    import importlib
    import os
    import signal

    target = importlib.import_module(module)
    real, calls = getattr(target, name), []

    def write_when_a_sigterm_comes(*args, **kwargs):
        if calls:  # the run's own save after learn, with the signal handler gone: as it is
            return real(*args, **kwargs)
        calls.append(name)
        with _LikeTorchsZipWriter():
            os.kill(os.getpid(), signal.SIGTERM)  # the handler runs at the next bytecode, inside the write
            return real(*args, **kwargs)

    monkeypatch.setattr(target, name, write_when_a_sigterm_comes)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out = train(str(cfg), out=str(tmp_path / "run"), progress_bar=False)
    assert calls == [name]
    meta = json.loads((out / "agent.json").read_text())
    assert meta["interrupted"] == "SIGTERM" and meta["num_timesteps"] == 512  # the step of the first write
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["num_timesteps"] == 512 and state["validation_due"] is False  # the validation's row is on disk
    assert read_evaluations(out)["timesteps"].tolist() == [512]


def test_a_save_cut_short_leaves_the_previous_agent_whole(tiny_run, monkeypatch):
    _, out = tiny_run
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    model, vecnorm, cfg, _ = load_agent(out)

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError, match="disk full"):
        save_agent(model, vecnorm, out, cfg["text"], {})
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert set(after) == set(before)  # no temporary file left behind
    assert after["vecnormalize.npz"] == before["vecnormalize.npz"] and after["agent.json"] == before["agent.json"]
    load_agent(out)  # the manifest's hashes still match the files


def test_missing_config_and_agent_files(tmp_path, tiny_run):
    with pytest.raises(ConfigError, match="config file .*nope.yaml' does not exist"):
        load_config(tmp_path / "nope.yaml")
    with pytest.raises(FileNotFoundError, match="agent folder .* does not exist"):
        load_agent(tmp_path / "no_agent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="has no agent.json"):
        load_agent(tmp_path / "empty")
    _, out = tiny_run
    broken = tmp_path / "broken"
    broken.mkdir()
    for name in ("agent.json", "config.yaml", "vecnormalize.npz"):
        (broken / name).write_bytes((out / name).read_bytes())
    with pytest.raises(FileNotFoundError, match="lacks 'model.zip' named in agent.json"):
        load_agent(broken)
    with pytest.raises(FileNotFoundError, match="no checkpoint/state.json to resume from"):
        train("unused.yaml", resume=str(tmp_path / "empty"), progress_bar=False)


def test_agent_for_another_observation_space_is_refused(tmp_path, tiny_run):
    import gymnasium as gym
    from stable_baselines3 import PPO

    class Other(gym.Env):
        observation_space = gym.spaces.Box(-1, 1, (10,), np.float32)
        action_space = gym.spaces.Box(-1, 1, (6,), np.float32)

    _, out = tiny_run
    other = tmp_path / "other"
    other.mkdir()
    for name in ("config.yaml", "vecnormalize.npz"):
        (other / name).write_bytes((out / name).read_bytes())
    PPO("MlpPolicy", Other(), n_steps=64, device="cpu").save(other / "model.zip")
    from cspr_gym.training.agent_files import write_manifest

    write_manifest(other, {})
    msg = r"was trained for observations of shape \(10,\); this cspr_gym's env on base 'feedforward' gives \(39,\)"
    with pytest.raises(ValueError, match=msg):
        load_agent(tmp_path / "other")


TORQUE_LIMIT_N = 0.04 / 0.015  # what the weakest drum can pull: torque limit 0.04 N m / radius 0.015 m


@pytest.mark.parametrize("name", ["ellipse", "combined"])
def test_shipped_agents_load_and_beat_the_baseline(name):
    """On one held-out test plant the policy's RMS error is below the baseline's, and its cable
    tensions stay within what the weakest drum can pull."""
    rep = evaluate(str(ROOT / "agents" / name), episodes=1, seed=7)
    assert rep["ratio_rms_position"] < 1.0
    assert rep["policy"]["tension_max_N"] < TORQUE_LIMIT_N


@pytest.mark.parametrize("name", ["ellipse", "combined"])
def test_shipped_agents_meet_the_target_and_their_report(name):
    """On the first 10 of the README's 50 held-out test plants: RMS position error at most 0.5x
    the feedforward baseline's and below the repetitive controller's, no more slack time than
    the baseline, tensions within the drums' limit; and the agent's report.json (the README's
    50-plant table, every controller) holds the same per-plant figures for those 10. Within 1%:
    the figures are deterministic here, but another CPU may round the network differently."""
    rep = evaluate(str(ROOT / "agents" / name), episodes=10, seed=0,
                   controllers=["feedforward", "repetitive", "policy"])
    assert rep["ratio_rms_position"] <= 0.5
    assert rep["policy"]["rms_position_mm"] < rep["controllers"]["repetitive"]["rms_position_mm"]
    assert rep["policy"]["slack_time_s"] <= rep["baseline"]["slack_time_s"]
    assert rep["policy"]["tension_max_N"] < TORQUE_LIMIT_N
    saved = json.loads((ROOT / "agents" / name / "report.json").read_text())
    assert saved["episodes"] == 50 and saved["plant_seeds"][:10] == rep["plant_seeds"]
    assert set(saved["controllers"]) == {"feedforward", "task_pi", "repetitive", "ilc", "policy"}
    for side in ("feedforward", "repetitive", "policy"):
        for key in ("per_episode_rms_position_mm", "per_episode_slack_time_s"):
            np.testing.assert_allclose(rep["controllers"][side][key], saved["controllers"][side][key][:10],
                                       rtol=0.01, atol=1e-9, err_msg=f"{side} {key}")


def test_a_runs_record_names_the_versions_its_bits_depend_on(tiny_run, tmp_path):
    """agent.json's versions: the installed packages (as each package says of itself) and, where
    cspr_gym runs from a git checkout, its commit (as .git's own files name it); cspr ship copies
    them and cspr evaluate reports them."""
    import mujoco
    import numba
    import stable_baselines3
    import torch

    import cspr_gym
    from cspr_gym.training.agents import ship_agent

    _, out = tiny_run
    v = json.loads((out / "agent.json").read_text())["versions"]
    assert (v["numpy"], v["numba"], v["mujoco"], v["gymnasium"], v["torch"], v["stable_baselines3"]) == (
        np.__version__, numba.__version__, mujoco.__version__, gym.__version__, torch.__version__,
        stable_baselines3.__version__)
    root = pathlib.Path(cspr_gym.__file__).resolve().parents[1]
    git = root / ".git"
    if git.is_dir():  # a checkout: HEAD names a ref, or is detached
        head = (git / "HEAD").read_text().strip()
        if head.startswith("ref: "):
            ref = head[5:]
            loose = git / ref
            head = loose.read_text().strip() if loose.is_file() else next(
                line.split()[0] for line in (git / "packed-refs").read_text().splitlines() if line.endswith(" " + ref))
        assert v["cspr_gym_commit"] == head and isinstance(v["cspr_gym_modified"], bool)
    elif not git.exists():  # an installed copy: no commit to name
        assert v["cspr_gym_commit"] is None and v["cspr_gym_modified"] is None
    shipped = ship_agent(out, tmp_path / "agent")
    assert json.loads((shipped / "agent.json").read_text())["versions"] == v
    assert evaluate(str(shipped), episodes=1)["agent"]["versions"] == v


def test_ship_copies_the_best_model_with_its_record(tiny_run, tmp_path):
    from cspr_gym.training.agents import ship_agent

    _, out = tiny_run
    agent = ship_agent(out, tmp_path / "agent")
    meta = json.loads((agent / "agent.json").read_text())
    assert meta["num_timesteps"] <= meta["run_num_timesteps"] and meta["machine"]
    assert (agent / "learning_curve.csv").read_text().startswith("timesteps,segment,wall_time_s,validation_mean_reward")
    assert (agent / "plots" / "learning_curve.png").stat().st_size > 10_000
    assert not any(p.name.startswith(".cspr-tmp-") for p in agent.parent.iterdir())
    load_agent(agent)
    with pytest.raises(FileNotFoundError, match="not a finished run"):
        ship_agent(tmp_path, tmp_path / "x")


def test_init_from_starts_from_the_agents_weights_and_statistics(tiny_run, tmp_path):
    """Fine-tuning with a zero learning rate leaves the initial agent's network as it was, and
    the normalisation continues from its statistics; the run records where it started."""
    import torch

    _, out = tiny_run
    cfg = tmp_path / "ft.yaml"
    cfg.write_text(TINY.replace("n_epochs: 1", "n_epochs: 1\n  learning_rate: 0.0").replace(
        "checkpoint_freq: 512", f"checkpoint_freq: 512\n  init_from: {out}"))
    run = train(str(cfg), timesteps=256, out=str(tmp_path / "ft"), progress_bar=False)
    parent, parent_norm, _, parent_meta = load_agent(out)
    child, child_norm, _, meta = load_agent(run)
    for (name, a), (_, b) in zip(parent.policy.state_dict().items(), child.policy.state_dict().items()):
        assert torch.equal(a, b), name
    assert child_norm.obs_count == pytest.approx(parent_norm.obs_count + 257)  # the reset and 256 steps
    assert meta["init_from"]["agent"] == str(out)
    assert meta["init_from"]["num_timesteps"] == parent_meta["num_timesteps"]
    with pytest.raises(ValueError, match="pass one of them"):
        train(str(cfg), resume=str(run), init_from=str(out), progress_bar=False)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        train(str(cfg), timesteps=256, out=str(tmp_path / "ft2"), init_from=str(tmp_path / "nowhere"),
              progress_bar=False)
    wide = tmp_path / "wide.yaml"
    wide.write_text(cfg.read_text().replace("pi=[16], vf=[16]", "pi=[32], vf=[32]"))
    with pytest.raises(ValueError, match="its network does not match this config's policy_kwargs"):
        train(str(wide), timesteps=256, out=str(tmp_path / "ft3"), progress_bar=False)


@pytest.mark.parametrize("agent, config", [("ellipse", "ellipse"), ("combined", "combined")])
def test_shipped_agents_were_trained_with_the_committed_configs(agent, config):
    """The config an agent was trained with is the committed one (comments aside; the seed is
    the one its sweep trial wrote in)."""
    import yaml

    used = yaml.safe_load((ROOT / "agents" / agent / "config.yaml").read_text())
    committed = yaml.safe_load((ROOT / "configs" / f"{config}.yaml").read_text())
    seed = json.loads((ROOT / "agents" / agent / "agent.json").read_text())["seed"]
    assert used["cspr"].pop("seed", 0) == seed
    committed["cspr"].pop("seed")
    assert used == committed


def test_evaluate_on_validation_plants_and_with_env_overrides(tiny_run):
    _, out = tiny_run
    rep = evaluate(str(out), episodes=1, plant_set="validation", env_overrides={"residual_tension_floor_N": 0.1})
    assert rep["plant_set"] == "validation" and rep["plant_seeds"] == [1_000_000]
    assert rep["env_overrides"] == {"residual_tension_floor_N": 0.1}
    for side in ("baseline", "policy"):
        assert 0.0 <= rep[side]["slack_time_transition_s"] <= rep[side]["slack_time_s"]
    with pytest.raises(ValueError, match="plant set must be 'test' or 'validation'.*got 'train'"):
        evaluate(str(out), episodes=1, plant_set="train")


def test_ship_refuses_a_damaged_run_and_writes_nothing(tiny_run, tmp_path):
    import shutil

    from cspr_gym.training.agents import ship_agent

    _, out = tiny_run
    run = tmp_path / "run"
    shutil.copytree(out, run)
    (run / "eval" / "evaluations.npz").write_bytes(b"not an npz")
    with pytest.raises(ValueError, match="validation record .*evaluations.npz' is damaged"):
        ship_agent(run, tmp_path / "agent")
    assert not (tmp_path / "agent").exists() and not list(tmp_path.glob(".cspr-tmp-*"))


def test_a_resumed_run_keeps_the_seed_it_was_started_with(tmp_path):
    """A --seed override is not in config.yaml: run.json keeps it, so a resume makes the same
    training and validation plants; a different --seed on resume is refused."""
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    run = train(str(cfg), timesteps=512, seed=3, out=str(tmp_path / "run"), progress_bar=False)
    train(str(cfg), timesteps=1024, resume=str(run), progress_bar=False)
    assert json.loads((run / "agent.json").read_text())["seed"] == 3
    assert json.loads((run / "run.json").read_text())["seed"] == 3
    with pytest.raises(ValueError, match="--seed 4: the run .* was started with seed 3"):
        train(str(cfg), timesteps=1536, seed=4, resume=str(run), progress_bar=False)


def test_cspr_ship_takes_the_best_validation_model(tiny_run, tmp_path, capsys):
    """`cspr ship RUN AGENT`: the model of the best mean validation reward in the run's record
    (found here from eval/evaluations.npz), its learning curve, and a folder `cspr evaluate`
    loads; shipping again is refused without --force and replaces the folder whole with it."""
    from cspr_gym.cli import main

    _, out = tiny_run
    agent = tmp_path / "agent"
    assert main(["ship", str(out), str(agent)]) == 0
    before = {p.name: p.read_bytes() for p in agent.iterdir() if p.is_file()}
    assert main(["ship", str(out), str(agent)]) == 2
    assert "already holds an agent; pass --force" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in agent.iterdir() if p.is_file()} == before
    assert main(["ship", str(out), str(agent), "--force"]) == 0
    record = np.load(out / "eval" / "evaluations.npz")
    best_step = int(record["timesteps"][int(np.argmax(record["results"].mean(axis=1)))])
    meta = json.loads((agent / "agent.json").read_text())
    assert meta["num_timesteps"] == best_step
    assert meta["run_num_timesteps"] == json.loads((out / "agent.json").read_text())["num_timesteps"]
    assert (agent / "model.zip").read_bytes() == (out / "best" / "model.zip").read_bytes()
    rows = (agent / "learning_curve.csv").read_text().splitlines()
    assert len(rows) == 1 + len(record["timesteps"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["agent"]  # no temporary or old folder left
    load_agent(agent)


def test_saved_statistics_normalise_as_sb3s_vecnormalize(tiny_run):
    """The agent's statistics (npz, no pickle) normalise an observation as SB3's VecNormalize
    holding the same statistics does."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    _, out = tiny_run
    _, stats, _, _ = load_agent(out)
    venv = stats.wrap(DummyVecEnv([lambda: gym.make("cspr_gym/Ellipse-v0", periods=1)]), training=False)
    obs = np.random.default_rng(0).normal(0.0, 30.0, (16, stats.obs_mean.shape[0])).astype(np.float32)
    np.testing.assert_allclose(stats.normalize_obs(obs), venv.normalize_obs(obs), rtol=1e-6, atol=1e-6)
    assert np.abs(stats.normalize_obs(obs)).max() == pytest.approx(stats.clip_obs)  # some entries clipped
    venv.close()


def test_final_history_keeps_the_last_evaluation_of_each_step():
    """A run killed after its evaluation at 1536 steps and resumed from its checkpoint at 1024
    evaluates 1536 again: by hand, the final history is 512 and 1024 of the first segment, then
    1536 and 2048 of the second (record rows 0, 1, 3, 4)."""
    from cspr_gym.training.runs import final_history

    assert final_history([512, 1024, 1536, 1536, 2048]).tolist() == [0, 1, 3, 4]
    assert final_history([512, 1024, 1536, 2048, 1536, 2048, 2560]).tolist() == [0, 1, 4, 5, 6]
    assert final_history([]).tolist() == []
    rng = np.random.default_rng(0)
    for _ in range(200):  # against a scan by hand: row i counts where no later row has its step
        steps = rng.integers(0, 20, size=rng.integers(0, 30))
        by_hand = [i for i in range(len(steps)) if not any(steps[j] == steps[i] for j in range(i + 1, len(steps)))]
        assert final_history(steps).tolist() == by_hand
