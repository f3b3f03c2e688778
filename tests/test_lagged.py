"""PPO with a policy lag of one rollout (cspr_gym/training/lagged.py, `cspr: policy_lag: 1`):
the pipeline against an in-process sequence of SB3's own PPO.train, the checkpoint's pending
rollout, signals, and the refusals."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import TINY, train_until
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import Logger

from cspr_gym.training.lagged import (
    ROLLOUT_FIELDS,
    WEIGHT_CAP,
    DecoupledLaggedPPO,
    LaggedPPO,
    decouple,
    decoupled_buffer,
    fill_buffer,
    load_pending_rollout,
    save_pending_rollout,
)

KW = dict(n_steps=64, batch_size=32, n_epochs=2, learning_rate=1e-3, seed=0, device="cpu",
          policy_kwargs={"net_arch": {"pi": [16], "vf": [16]}})


def _model(cls):
    model = cls("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2, seed=0), **KW)
    model.set_logger(Logger(None, []))
    return model


def _states(model):
    return copy.deepcopy(model.policy.state_dict()), copy.deepcopy(model.policy.optimizer.state_dict())


def _same(a, b) -> bool:
    """Two (weights, Adam state) pairs equal bit for bit."""
    if a[0].keys() != b[0].keys() or a[1]["state"].keys() != b[1]["state"].keys():
        return False
    weights = all(torch.equal(a[0][k], b[0][k]) for k in a[0])
    return weights and all(s.keys() == b[1]["state"][i].keys() and all(torch.equal(x, b[1]["state"][i][name])
                                                                      for name, x in s.items())
                           for i, s in a[1]["state"].items())


def _lagged_by_hand(rollouts: int, lag: bool = True, decoupled: bool = False):
    """The lagged order (lagged.py's docstring) in this process, with plain PPO's own collect_rollouts
    and train() on two buffers: R_{k+1} collected with theta_k, then theta_k's update on R_k; after
    the last rollout its update. lag=False: the plain order (each update before the next rollout).
    decoupled: each update on the rollout as lagged.decouple makes it under the weights it starts from."""
    model = _model(PPO)
    total, callback = model._setup_learn(model.n_steps * model.n_envs * rollouts, None)
    callback.on_training_start(locals(), globals())
    if decoupled:
        decoupled_buffer(model)  # as the learner process makes its buffer, once
    buffers = [model.rollout_buffer, copy.deepcopy(model.rollout_buffer)]
    np.random.seed(0)  # as the learner process seeds numpy's generator, which orders the minibatches

    def update(buffer):
        model.rollout_buffer = buffer
        if decoupled:
            decouple(model, buffer)
        model.train()

    pending = None
    for k in range(rollouts):
        buffer = buffers[k % 2]
        model.collect_rollouts(model.env, callback, buffer, n_rollout_steps=model.n_steps)
        model._update_current_progress_remaining(model.num_timesteps, total)
        if not lag:
            update(buffer)
            continue
        if pending is not None:
            update(pending)
        pending = buffer
    if pending is not None:
        update(pending)
    return model


def test_a_lagged_run_is_ppos_own_updates_in_the_lagged_order_bit_for_bit():
    """LaggedPPO.learn (its updates in a learner process) ends with the weights and Adam's state of
    the lagged order made by hand here from SB3's own PPO.train, bit for bit, and not with those of
    the plain order; its update count and its log are PPO's."""
    lagged = _model(LaggedPPO)
    lagged.learn(64 * 2 * 4)
    assert lagged.pending_rollout is None and len(lagged.update_seconds) == 4
    by_hand, plain = _lagged_by_hand(4), _lagged_by_hand(4, lag=False)
    assert _same(_states(lagged), _states(by_hand)) and lagged.policy.optimizer.state_dict()["state"]
    assert not _same(_states(lagged), _states(plain))
    assert lagged._n_updates == by_hand._n_updates == 4 * KW["n_epochs"]


def test_a_niced_learner_runs_at_its_niceness_and_makes_the_same_updates_bit_for_bit():
    """learner_nice: the learner process runs at the collector's niceness plus that (the kernel's
    bound 19 at most), and the run ends with the weights and Adam's state of the lagged order made
    by hand, bit for bit: only when the updates run moves."""
    model = _model(LaggedPPO)
    model.learner_nice = 3
    model._start_learner()
    try:
        got = os.getpriority(os.PRIO_PROCESS, model._learner.pid)
    finally:
        model._stop_learner()
    assert got == min(os.getpriority(os.PRIO_PROCESS, 0) + 3, 19)
    model.learn(64 * 2 * 4)
    assert _same(_states(model), _states(_lagged_by_hand(4)))


@pytest.mark.parametrize("nice, got", [(-1, "got -1"), (20, "got 20"), (1.5, "got 1.5")])
def test_a_learner_niceness_out_of_range_is_refused_before_any_process_starts(nice, got):
    model = _model(LaggedPPO)
    model.learner_nice = nice
    with pytest.raises(ValueError, match=rf"LaggedPPO.learner_nice must be a whole number in \[0, 19\]; {got}"):
        model.learn(64 * 2)
    assert getattr(model, "_learner", None) is None


def test_a_decoupled_run_is_the_lagged_order_with_each_rollout_decoupled_bit_for_bit():
    """DecoupledLaggedPPO.learn ends with the weights and Adam's state of the lagged order made by
    hand, each update on its rollout decoupled under the weights that update starts from, bit for
    bit; not with plain lagged PPO's."""
    model = _model(DecoupledLaggedPPO)
    model.learn(64 * 2 * 4)
    by_hand = _lagged_by_hand(4, decoupled=True)
    assert _same(_states(model), _states(by_hand))
    assert not _same(_states(model), _states(_lagged_by_hand(4)))
    assert model.normalize_advantage  # the collector's model keeps its setting (the learner's moves it to the buffer)


def _gaussian_log_prob(policy, obs, actions):
    """log pi(a | s) of SB3's diagonal Gaussian policy, written out here: the mean from the actor's
    layers, sigma = exp(log_std), and the density's formula (not SB3's distribution classes)."""
    mean = policy.action_net(policy.mlp_extractor.forward_actor(policy.extract_features(obs)))
    log_std = policy.log_std.expand_as(mean)
    z = (actions - mean) / torch.exp(log_std)
    return (-0.5 * z ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(dim=1)


def _into_decoupled_buffer(model):
    """The model's collected rollout moved into the buffer that decoupled_buffer makes, as the
    learner process fills its buffer from the arrays it is sent."""
    arrays = {name: getattr(model.rollout_buffer, name).copy() for name in ROLLOUT_FIELDS}
    buf = decoupled_buffer(model)
    fill_buffer(buf, arrays)
    return buf


def test_a_decoupled_update_is_the_decoupled_ppo_objective_written_out():
    """One minibatch, one epoch: PPO.train on a decoupled rollout moves the weights as one Adam step
    on decoupled PPO's loss written out here (behaviour weights pi_prox / pi_behav, the ratio to
    pi_prox, the value and entropy terms, the gradient's norm clipped) does; the same loss with the
    weights left out (plain PPO about pi_prox) moves them elsewhere (here 1.5e-8 off against 1.4e-3,
    of a 1e-3 step). The weights here lie in 0.30-4.42 (the proximal policy's mean is moved)."""
    import torch.nn.functional as F

    model = _model(PPO)
    model.n_epochs, model.batch_size = 1, 64 * 2  # the rollout is one minibatch: one Adam step
    total, callback = model._setup_learn(64 * 2 * 2, None)
    for _ in range(2):  # the first rollout's update gives Adam moments (its first step is lr * sign(grad))
        model.rollout_buffer.reset()
        model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
        if not model._n_updates:
            model.train()
    buf = _into_decoupled_buffer(model)
    obs = torch.as_tensor(buf.observations.reshape(128, -1))
    actions = torch.as_tensor(buf.actions.reshape(128, -1))
    behav = torch.as_tensor(buf.log_probs.reshape(128).copy())
    adv = torch.as_tensor(buf.advantages.reshape(128).copy())
    returns = torch.as_tensor(buf.returns.reshape(128).copy())
    with torch.no_grad():  # another policy than the behaviour policy: the proximal one
        for p in model.policy.action_net.parameters():
            p.add_(0.3 * torch.randn_like(p))
        prox = _gaussian_log_prob(model.policy, obs, actions)
    start = _states(model)
    stats = decouple(model, buf)
    assert np.allclose(buf.log_probs.reshape(128), prox.numpy(), atol=1e-5)
    weight = torch.exp(prox - behav)
    assert 0 < stats["train/behaviour_weight_max"] == pytest.approx(float(weight.max()), rel=1e-5)
    assert stats["train/behaviour_kl"] == pytest.approx(float((weight - 1 - (prox - behav)).mean()), abs=1e-6)
    assert float(weight.min()) < 0.5 and 2.0 < float(weight.max()) < WEIGHT_CAP  # weights that matter, none left out
    assert stats["train/behaviour_left_out"] == 0.0
    np.random.seed(0)
    model.train()

    def by_hand(weighted: bool):
        ref = _model(PPO)
        ref.policy.load_state_dict(start[0])
        ref.policy.optimizer.load_state_dict(copy.deepcopy(start[1]))  # Adam steps its state in place
        pol = ref.policy
        logp = _gaussian_log_prob(pol, obs, actions)
        a = (adv - adv.mean()) / (adv.std() + 1e-8)
        r = torch.exp(logp - prox)
        w = weight if weighted else torch.ones_like(weight)
        pg = -(w * torch.min(r * a, torch.clamp(r, 0.8, 1.2) * a)).mean()
        values = pol.value_net(pol.mlp_extractor.forward_critic(pol.extract_features(obs))).flatten()
        entropy = (0.5 + 0.5 * np.log(2 * np.pi) + pol.log_std).sum().expand(128)
        loss = pg + ref.ent_coef * -entropy.mean() + ref.vf_coef * F.mse_loss(returns, values)
        pol.optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(pol.parameters(), ref.max_grad_norm)
        pol.optimizer.step()
        return pol.state_dict()

    got = model.policy.state_dict()
    step = max(float((got[k] - start[0][k]).abs().max()) for k in got)  # Adam's step: about lr
    off = {weighted: max(float((got[k] - w[k]).abs().max()) for k in got)
           for weighted, w in ((True, by_hand(True)), (False, by_hand(False)))}
    # float rounding (Adam divides by sqrt of small second moments) against the weights' own effect
    assert off[True] < 0.01 * step and off[False] > 0.1 * step, (step, off)

    assert not _same(_states(model), start)


def test_a_behaviour_weight_above_the_cap_leaves_its_sample_out():
    """pi_prox / pi_behav above WEIGHT_CAP: that sample's weight is 0, and the log says which fraction."""
    model = _model(PPO)
    total, callback = model._setup_learn(64 * 2, None)
    model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
    buf = _into_decoupled_buffer(model)
    buf.log_probs[3, 1] -= np.log(WEIGHT_CAP) + 1.0  # the behaviour policy thought it e*cap times less likely
    stats = decouple(model, buf)
    flat = buf.swap_and_flatten(np.arange(128).reshape(64, 2))  # where sample (3, 1) lies once flattened
    assert buf.weight[flat == 3 * 2 + 1].tolist() == [0.0]
    assert np.all(buf.weight[flat != 3 * 2 + 1] > 0) and stats["train/behaviour_left_out"] == 1 / 128


def test_decouple_refuses_a_buffer_that_cannot_carry_the_weights():
    """A plain rollout buffer would train unweighted and normalised twice over: refused by name."""
    model = _model(PPO)
    with pytest.raises(TypeError, match="decouple needs a buffer that decoupled_buffer made; got a RolloutBuffer"):
        decouple(model, model.rollout_buffer)
    assert model.normalize_advantage


def test_a_pending_rollout_is_learnt_first_and_goes_through_a_checkpoint_file(tmp_path):
    """A checkpoint's pending rollout (the rollout the learner had): saved and read back equal, and
    learnt first by the next learn(), which with no steps left only makes that update: the weights
    of PPO.train on it from the same start, bit for bit."""
    model = _model(LaggedPPO)
    model.learn(64 * 2 * 2)  # Adam has moments
    plain = _model(PPO)
    total, callback = plain._setup_learn(64 * 2, None)
    plain.collect_rollouts(plain.env, callback, plain.rollout_buffer, n_rollout_steps=plain.n_steps)
    arrays = {name: getattr(plain.rollout_buffer, name).copy() for name in ROLLOUT_FIELDS}
    model.pending_rollout = (arrays, 0.5)
    save_pending_rollout(model, tmp_path / "pending.npz")
    model.pending_rollout = None
    load_pending_rollout(model, tmp_path / "pending.npz")
    read, progress = model.pending_rollout
    assert progress == 0.5 and all(np.array_equal(read[n], arrays[n]) for n in ROLLOUT_FIELDS)
    start = _states(model)
    model.learn(0, reset_num_timesteps=False)
    assert model.pending_rollout is None
    plain.policy.load_state_dict(start[0])
    plain.policy.optimizer.load_state_dict(start[1])
    plain._current_progress_remaining = 0.5
    np.random.seed(0)
    plain.train()
    assert _same(_states(model), _states(plain))
    assert not _same(_states(model), start)


def test_a_pending_rollout_of_another_shape_is_refused_by_name(tmp_path):
    model = _model(LaggedPPO)
    arrays = {name: np.zeros((64, 3) + getattr(model.rollout_buffer, name).shape[2:], np.float32)
              for name in ROLLOUT_FIELDS}
    model.pending_rollout = (arrays, 0.5)
    save_pending_rollout(model, tmp_path / "pending.npz")
    with pytest.raises(ValueError, match=r"pending rollout .*pending\.npz.*observations"):
        load_pending_rollout(model, tmp_path / "pending.npz")


def test_a_learner_that_fails_is_an_error_naming_it_not_a_hang():
    """A rollout the learner cannot take (here one of another shape): learn() raises the learner's
    own error, and the learner process is gone."""
    model = _model(LaggedPPO)
    arrays = {name: np.zeros((5,) + getattr(model.rollout_buffer, name).shape[1:], np.float32)
              for name in ROLLOUT_FIELDS}
    model.pending_rollout = (arrays, 1.0)
    with pytest.raises(RuntimeError, match="(?s)the learner process failed:.*ValueError: could not broadcast"):
        model.learn(0, reset_num_timesteps=False)
    assert model._learner is None and model.pending_rollout is not None  # the model keeps its last update's state


LAGGED = TINY.replace("n_timesteps: 1024", "n_timesteps: 1000000").replace("n_envs: 1", "n_envs: 2") \
    + "  policy_lag: 1\n  vec_env: batched\n"


def test_a_sigterm_to_the_process_group_leaves_a_checkpoint_with_the_pending_rollout_and_the_run_resumes(tmp_path):
    """`cspr train` with policy_lag 1, its whole process group (the learner process too) sent
    SIGTERM after the second validation (the first rollout is with the learner): exit 143 and a
    checkpoint naming its pending rollout; the resumed run learns it and ends at its total with
    an agent that says policy_lag 1."""
    cfg = tmp_path / "lagged.yaml"
    cfg.write_text(LAGGED)
    out = tmp_path / "run"
    # the second validation, at step 1024 (the end of the second rollout)
    proc, lines = train_until(cfg, out, "validation at step 1024:", new_session=True)
    os.killpg(proc.pid, signal.SIGTERM)
    text, _ = proc.communicate(timeout=120)
    text = "".join(lines) + text
    assert proc.returncode == 128 + signal.SIGTERM, text
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    steps = state["num_timesteps"]
    assert steps >= 1024 and state["pending_rollout"] == f"pending_rollout_{steps}.npz", state
    assert sorted(p.name for p in (out / "checkpoint").iterdir()) == sorted(
        ["state.json", f"model_{steps}.zip", f"vecnormalize_{steps}.npz", f"pending_rollout_{steps}.npz"])
    done = subprocess.run([sys.executable, "-m", "cspr_gym.cli", "train", str(out / "config.yaml"), "--resume",
                           str(out), "--timesteps", str(steps + 1024), "--no-progress"], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    meta = json.loads((out / "agent.json").read_text())
    assert meta["policy_lag"] == 1 and meta["num_timesteps"] >= steps + 1024 and not meta["interrupted"]
    assert meta["lag_correction"] == "none"
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert "pending_rollout" not in state  # the last rollout's update is in the weights
    assert not list((out / "checkpoint").glob("pending_rollout_*"))


@pytest.mark.parametrize("extra, message", [
    ("  policy_lag: 2\n", r"policy_lag must be a whole number in \[0, 1\]; got 2"),
    ("  policy_lag: '1'\n", r"policy_lag must be a whole number in \[0, 1\]; got '1'"),
    ("  policy_lag: true\n", r"policy_lag must be a whole number in \[0, 1\]; got True"),
    ("  policy_lag: 1\n  lag_correction: vtrace\n", r"lag_correction must be one of .*none.*decoupled.*got 'vtrace'"),
    ("  lag_correction: decoupled\n", r"lag_correction 'decoupled' corrects for a policy lag, and policy_lag is 0"),
])
def test_a_bad_policy_lag_or_lag_correction_is_refused_by_name(tmp_path, extra, message):
    from cspr_gym.training.config import ConfigError, load_config

    cfg = tmp_path / "c.yaml"
    cfg.write_text(TINY + extra)
    with pytest.raises(ConfigError, match=message):
        load_config(cfg)


def test_cspr_train_with_decoupled_lag_correction_trains_and_records_it(tmp_path):
    """`cspr train` with policy_lag 1 and lag_correction decoupled: an agent that says so (shipped too), and the
    behaviour policy's KL from the proximal one in its log (0 at the first update: no lag yet; SB3
    writes a log at the next rollout's end, so the last update's is not in it)."""
    cfg = tmp_path / "decoupled.yaml"
    cfg.write_text(LAGGED.replace("n_timesteps: 1000000", "n_timesteps: 1536") + "  lag_correction: decoupled\n")
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "cspr_gym.cli", "train", str(cfg), "--out", str(out),
                           "--no-progress"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    meta = json.loads((out / "agent.json").read_text())
    assert meta["policy_lag"] == 1 and meta["lag_correction"] == "decoupled" and meta["num_timesteps"] == 1536
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (events,) = out.glob("tb/**/events*")
    log = EventAccumulator(str(events))
    log.Reload()
    kl = [e.value for e in log.Scalars("train/behaviour_kl")]
    assert len(kl) == 2 and abs(kl[0]) < 1e-9 and kl[1] > 1e-6, kl  # the third update's log is not dumped
    from cspr_gym.training.agents import ship_agent

    shipped = json.loads((ship_agent(out, tmp_path / "agent") / "agent.json").read_text())
    assert shipped["policy_lag"] == 1 and shipped["lag_correction"] == "decoupled"


def test_a_policy_lag_for_another_learner_than_ppo_is_refused(tmp_path):
    from cspr_gym.training.config import ConfigError, load_config

    cfg = tmp_path / "c.yaml"
    cfg.write_text(TINY.replace("policy: MlpPolicy", "policy: MlpLstmPolicy") + "  policy_lag: 1\n")
    with pytest.raises(ConfigError, match=r"policy_lag 1 .* cspr.algo 'ppo'; got algo 'ppo_lstm'"):
        load_config(cfg)


def test_a_checkpoint_with_a_pending_rollout_is_refused_for_a_run_without_the_lag(tmp_path):
    from cspr_gym.training.runs import read_checkpoint_state

    model = _model(LaggedPPO)
    arrays = {name: getattr(model.rollout_buffer, name).copy() for name in ROLLOUT_FIELDS}
    model.pending_rollout = (arrays, 1.0)
    from cspr_gym.training.runs import save_checkpoint

    venv = model.get_env()
    from stable_baselines3.common.vec_env import VecNormalize

    save_checkpoint(model, VecNormalize(venv), tmp_path, 1000, 1.0)
    assert read_checkpoint_state(tmp_path, off_policy=False, lagged=True)["pending_rollout"] == "pending_rollout_0.npz"
    with pytest.raises(ValueError, match="names a pending rollout .* policy_lag 0"):
        read_checkpoint_state(tmp_path, off_policy=False)
