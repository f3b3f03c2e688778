"""The RL Zoo path keeps working: every committed config trains one short rollout with
`rl_zoo3.train --gym-packages cspr_gym`, one of each kind also replays with `rl_zoo3.enjoy
--no-render`; our top-level `cspr:` block does not reach RL Zoo's hyperparameters."""

import os
import pathlib
import subprocess
import sys

import pytest
import yaml

from cspr_gym.training.config import load_config

pytest.importorskip("rl_zoo3")
ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "configs").glob("*.yaml"))
# replayed with rl_zoo3.enjoy as well: one config of each kind (a fixed trajectory; drawn trajectories)
REPLAYED = {"combined", "ellipse_family"}


class _Loader(yaml.SafeLoader):
    """RL Zoo writes its config.yml as a tagged OrderedDict: read it as plain pairs, run nothing."""


_Loader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict",
                        lambda loader, node: dict(loader.construct_sequence(node.value[0], deep=True)))


@pytest.mark.slow
@pytest.mark.parametrize("config", CONFIGS, ids=[c.stem for c in CONFIGS])
def test_rl_zoo_trains_and_replays_each_committed_config(config, tmp_path):
    data = yaml.safe_load(config.read_text())
    (env_id, block), = ((k, v) for k, v in data.items() if k != "cspr")
    assert "cspr" in data  # the extra top-level key RL Zoo must ignore
    logs = tmp_path / "logs"
    algo = load_config(config)["cspr"]["algo"]  # RL Zoo's --algo for the config (ppo, ppo_lstm, sac, tqc)
    # one short rollout (RL Zoo's own override of the config's rollout length and epochs): what is
    # checked is that the config's block reaches RL Zoo as it is, trains and replays, not learning
    short = {"n_steps": 64, "n_epochs": 1} if algo.startswith("ppo") else {"learning_starts": 64}
    # SB3's logger, with no tensorboard folder given, makes a folder in the system's temporary one
    # (/tmp/SB3-<date>) unless SB3_LOGDIR names one: here, the test's own
    env = dict(os.environ, SB3_LOGDIR=str(tmp_path / "sb3"))
    train = subprocess.run([sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", env_id,
                            "--gym-packages", "cspr_gym", "-conf", str(config), "-n", "256", "-f", str(logs),
                            "--seed", "0", "--eval-freq", "-1", "-params", *(f"{k}:{v}" for k, v in short.items())],
                           cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert train.returncode == 0, train.stdout[-3000:] + train.stderr[-3000:]
    run = logs / algo / f"{env_id.replace('/', '-')}_1"
    assert (run / f"{env_id.replace('/', '-')}.zip").is_file()
    used = yaml.load((run / env_id.replace("/", "-") / "config.yml").read_text(), Loader=_Loader)
    assert set(used) == set(block) and not set(used) & set(data["cspr"])
    for key in ("n_envs", "n_steps", "n_epochs", "learning_starts", "batch_size", "gamma", "env_kwargs"):
        if key in block:
            assert used[key] == short.get(key, block[key]), key
    if config.stem not in REPLAYED:
        return
    enjoy = subprocess.run([sys.executable, "-m", "rl_zoo3.enjoy", "--algo", algo, "--env", env_id,
                            "--gym-packages", "cspr_gym", "-f", str(logs), "--no-render", "-n", "200", "--exp-id",
                            "1"], cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert enjoy.returncode == 0, enjoy.stdout[-3000:] + enjoy.stderr[-3000:]
