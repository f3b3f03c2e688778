"""collector.py's rollouts (`cspr: collector: lean`) against SB3's own collect_rollouts, bit for
bit: whole runs on the dummy and the batched env through truncations and updates, its parts
one by one (the policy's forward, RunningMeanStd.update), where it stands aside (lean_reason),
and the config key."""

import json

import numpy as np
import pytest
import torch as th
from conftest import TINY
from stable_baselines3.common.callbacks import BaseCallback

import cspr_gym  # noqa: F401 (registers the envs)
from cspr_gym.training.collector import LeanPPO, _Forward, _rms_update, lean_reason
from cspr_gym.training.config import ConfigError, load_config

BUFFER_FIELDS = ("observations", "actions", "rewards", "returns", "episode_starts", "values", "log_probs",
                 "advantages")


class _Seen(BaseCallback):
    """A callback that keeps what SB3's collector gives its callbacks: each step's truncations
    (from the locals' infos and dones) and the names of the locals."""

    def __init__(self):
        super().__init__()
        self.truncations, self.names = 0, set()

    def _on_step(self):
        self.names |= set(self.locals)
        self.truncations += sum(bool(d) and bool(i.get("TimeLimit.truncated")) for d, i in
                                zip(self.locals["dones"], self.locals["infos"]))
        return True


def _model(algo, vec_env: str, seed: int = 3, norm_reward: bool = False, policy_kwargs=None, norm_obs: bool = True,
           **kwargs):
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import VecNormalize

    from cspr_gym.training.runs import make_env

    venv = VecNormalize(make_env("cspr_gym/Ellipse-v0", 2, {"periods": 1}, seed, vec_env, "train"),
                        norm_obs=norm_obs, norm_reward=norm_reward)
    model = algo("MlpPolicy", venv, seed=seed, device="cpu", n_steps=512, batch_size=256, n_epochs=2,
                 policy_kwargs=policy_kwargs or {"log_std_init": -1.5, "net_arch": {"pi": [32, 32], "vf": [32]}},
                 **kwargs)
    model.set_logger(Logger(None, []))
    return model


def _assert_same_run(a, b):
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert sa.keys() == sb.keys() and all(th.equal(sa[k], sb[k]) for k in sa), "weights"
    oa, ob = a.policy.optimizer.state_dict()["state"], b.policy.optimizer.state_dict()["state"]
    assert all(th.equal(oa[k][m], ob[k][m]) for k in oa for m in ("exp_avg", "exp_avg_sq")), "Adam's moments"
    va, vb = a.get_vec_normalize_env(), b.get_vec_normalize_env()
    for rms in ("obs_rms", "ret_rms") if va.norm_obs else ("ret_rms",):
        x, y = getattr(va, rms), getattr(vb, rms)
        assert np.array_equal(x.mean, y.mean) and np.array_equal(x.var, y.var) and x.count == y.count, rms
        assert type(x.mean) is type(y.mean) and type(x.count) is type(y.count), rms  # what a checkpoint saves
    assert np.array_equal(va.returns, vb.returns)
    for name in BUFFER_FIELDS:
        assert np.array_equal(getattr(a.rollout_buffer, name), getattr(b.rollout_buffer, name)), name
    assert np.array_equal(a._last_obs, b._last_obs) and np.array_equal(a._last_episode_starts, b._last_episode_starts)
    assert a.num_timesteps == b.num_timesteps
    assert [(e["r"], e["l"]) for e in a.ep_info_buffer] == [(e["r"], e["l"]) for e in b.ep_info_buffer]


@pytest.mark.parametrize("vec_env, norm_obs, norm_reward", [("dummy", True, False), ("batched", True, False),
                                                           ("batched", True, True), ("dummy", False, True)])
def test_the_lean_collector_is_sb3s_bit_for_bit(vec_env, norm_obs, norm_reward):
    """Three rollouts and their updates, with episodes truncated inside them (the value bootstrap)
    and the observation and reward normalised or not: the same weights, Adam state, normalisation, buffer, episode
    records and random stream as SB3's PPO; its callbacks see the locals SB3's collector gives."""
    from stable_baselines3 import PPO

    runs = {}
    for algo in (PPO, LeanPPO):
        model = _model(algo, vec_env, norm_obs=norm_obs, norm_reward=norm_reward)
        seen = _Seen()
        model.learn(3 * 1024, callback=seen)
        runs[algo] = (model, seen, th.get_rng_state())
        model.env.close()
    (a, seen_a, rng_a), (b, seen_b, rng_b) = runs[PPO], runs[LeanPPO]
    assert lean_reason(b) is None
    _assert_same_run(a, b)
    assert th.equal(rng_a, rng_b)  # one normal_() draw a step, as Normal.rsample's
    assert seen_a.truncations == seen_b.truncations >= 2  # the bootstrap of a truncated episode ran
    assert seen_a.names <= seen_b.names  # every local SB3's collector gives its callbacks


@pytest.mark.parametrize("activation", [th.nn.Tanh, th.nn.ReLU])
@pytest.mark.parametrize("batch", [1, 5])
def test_the_forward_is_the_policys(activation, batch):
    from stable_baselines3 import PPO

    model = _model(PPO, "dummy", policy_kwargs={"activation_fn": activation, "log_std_init": 0.3,
                                                  "net_arch": {"pi": [24, 16, 8], "vf": [12, 12]}})
    assert lean_reason(model) is None
    obs = th.as_tensor(np.random.default_rng(batch).normal(size=(batch, model.observation_space.shape[0]))
                       .astype(np.float32) * 3)
    forward = _Forward(model.policy, batch)
    th.manual_seed(11)
    with th.no_grad():
        want = model.policy(obs)
    th.manual_seed(11)
    with th.no_grad():
        got = forward(obs)
    assert all(x.shape == y.shape and x.dtype == y.dtype and th.equal(x, y) for x, y in zip(want, got))
    th.manual_seed(12)
    with th.no_grad():
        want = model.policy(obs)
    th.manual_seed(12)
    with th.no_grad():
        got = _Forward(model.policy, batch + 1)(obs)  # made for another batch: the policy's own forward
    assert all(th.equal(x, y) for x, y in zip(want, got))
    model.env.close()


def test_a_nan_mean_is_refused_as_the_policy_refuses_it():
    """Where a run diverges (a NaN weight), the lean forward raises torch's own error, naming the
    Normal's parameter, as SB3's forward does."""
    from stable_baselines3 import PPO

    model = _model(PPO, "dummy")
    with th.no_grad():
        model.policy.action_net.bias[0] = float("nan")
    obs = th.zeros((2, model.observation_space.shape[0]))
    with pytest.raises(ValueError) as want, th.no_grad():
        model.policy(obs)
    with pytest.raises(ValueError) as got, th.no_grad():
        _Forward(model.policy, 2)(obs)
    assert str(got.value) == str(want.value) and "loc" in str(got.value)
    model.env.close()


@pytest.mark.parametrize("shape, dtype", [((4, 36), np.float32), ((2, 7), np.float64), ((1, 5), np.float32),
                                          ((4,), np.float64), ((3,), np.float32), ((16, 3), np.float32)])
def test_rms_update_is_running_mean_stds(shape, dtype):
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    rng = np.random.default_rng(len(shape) * 100 + shape[0])
    a, b = RunningMeanStd(shape=shape[1:]), RunningMeanStd(shape=shape[1:])
    for k in range(50):
        arr = (rng.normal(size=shape) * 10.0 ** rng.integers(-3, 4)).astype(dtype)
        a.update(arr)
        _rms_update(b, arr)
        assert np.array_equal(a.mean, b.mean) and np.array_equal(a.var, b.var) and a.count == b.count, k
        assert type(a.mean) is type(b.mean) and type(a.var) is type(b.var) and type(a.count) is type(b.count)


def test_lean_reason_names_what_it_does_not_cover(capsys):
    """gSDE, a recurrent policy or an env without VecNormalize: SB3's own collector, said once."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    from cspr_gym.training.runs import make_env

    model = _model(LeanPPO, "dummy", use_sde=True)
    assert "diagonal Gaussian" in lean_reason(model)
    model.env.close()
    runs = []
    for algo in (PPO, LeanPPO):
        bare = make_env("cspr_gym/Ellipse-v0", 2, {"periods": 1}, 5, "dummy", "train")
        m = algo("MlpPolicy", bare, seed=5, device="cpu", n_steps=64, batch_size=64, n_epochs=1,
                 policy_kwargs={"net_arch": [8]})
        m.set_logger(Logger(None, []))
        m.learn(256)
        runs.append(m)
        bare.close()
    assert "not one VecNormalize" in lean_reason(runs[1])
    assert capsys.readouterr().out.count("collector: SB3's own (the env is not one VecNormalize") == 1
    a, b = (m.policy.state_dict() for m in runs)
    assert all(th.equal(a[k], b[k]) for k in a)


def test_the_config_key(tmp_path):
    def config(extra: str, algo: str = "") -> str:
        path = tmp_path / "c.yaml"
        path.write_text(TINY.replace("cspr:\n", f"cspr:\n{algo}{extra}"))
        return str(path)

    assert load_config(config(""))["cspr"]["collector"] == "lean"
    assert load_config(config("  collector: sb3\n"))["cspr"]["collector"] == "sb3"
    with pytest.raises(ConfigError, match=r"collector must be one of \['lean', 'sb3'\]; got 'fast'"):
        load_config(config("  collector: fast\n"))
    sac = "\n".join(line for line in TINY.splitlines() if line.split(":")[0].strip() not in (
        "n_steps", "n_epochs", "policy_kwargs")) + "\n"
    (tmp_path / "sac.yaml").write_text(sac.replace("cspr:\n", "cspr:\n  algo: sac\n"))
    assert load_config(str(tmp_path / "sac.yaml"))["cspr"]["collector"] == "sb3"
    (tmp_path / "sac.yaml").write_text(sac.replace("cspr:\n", "cspr:\n  algo: sac\n  collector: lean\n"))
    with pytest.raises(ConfigError, match="collector 'lean' .* is built for cspr.algo 'ppo'; got algo 'sac'"):
        load_config(str(tmp_path / "sac.yaml"))


def test_cspr_train_with_either_collector_is_the_same_run(tmp_path):
    """`cspr train` on the batched env with collector lean (the default) and sb3: the same weights,
    normalisation and validation record, and agent.json names the collector."""
    from stable_baselines3 import PPO

    from cspr_gym.training.train import train

    runs = {}
    for collector in ("lean", "sb3"):
        cfg = tmp_path / f"{collector}.yaml"
        cfg.write_text(TINY.replace("n_envs: 1", "n_envs: 2").replace(
            "cspr:\n", f"cspr:\n  vec_env: batched\n  collector: {collector}\n"))
        runs[collector] = train(str(cfg), timesteps=1024, out=str(tmp_path / collector), progress_bar=False)
    a, b = (PPO.load(run / "model.zip", device="cpu").policy.state_dict() for run in runs.values())
    assert all(th.equal(a[k], b[k]) for k in a)
    for name in ("vecnormalize.npz", "eval/evaluations.npz"):
        x, y = (np.load(run / name) for run in runs.values())
        assert x.files == y.files and all(np.array_equal(x[k], y[k]) for k in x.files if k != "wall_time_s"), name
    assert [json.loads((run / "agent.json").read_text())["collector"] for run in runs.values()] == ["lean", "sb3"]
