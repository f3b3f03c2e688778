"""`cspr: max_wall_time_s`: learning ends at the first rollout past the limit, as a completed run."""

import json
import pathlib

import numpy as np
import pytest

from cspr_gym.training.agents import load_agent
from cspr_gym.training.config import load_config
from cspr_gym.training.sweep import trial_state
from cspr_gym.training.train import train

CONFIG = """cspr_gym/Ellipse-v0:
  n_timesteps: 100000
  policy: MlpPolicy
  n_envs: 1
  n_steps: 64
  batch_size: 64
  n_epochs: 1
  env_kwargs: {periods: 1, transition_periods: 3}
cspr:
  eval_freq: 100000
  eval_episodes: 1
  max_wall_time_s: 0.001
"""


def test_a_run_stops_at_its_wall_time_limit(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CONFIG)
    out = train(str(cfg), out=str(tmp_path / "run"), progress_bar=False)
    meta = json.loads((pathlib.Path(out) / "agent.json").read_text())
    assert meta["stopped_by_wall_time_limit"] is True and meta["interrupted"] is False
    # the limit is read at the first rollout's end: SB3 counts the one step of the next that stopped it
    assert 64 < meta["num_timesteps"] <= 128
    model, stats, _, _ = load_agent(out)  # a config without `normalize` ships a loadable agent
    assert not stats.norm_obs and model.observation_space.shape == stats.obs_mean.shape
    # its last model was validated (off the eval_freq grid), so ship can choose it
    with np.load(pathlib.Path(out) / "eval" / "evaluations.npz") as d:
        assert list(d["timesteps"]) == [meta["num_timesteps"]]
    assert json.loads((pathlib.Path(out) / "best" / "agent.json").read_text())["num_timesteps"] == meta["num_timesteps"]
    # a sweep counts it finished (rerunning the sweep skips it), not resumable
    state = trial_state(out)
    assert state["status"] == "finished" and state["num_timesteps"] == meta["num_timesteps"]


@pytest.mark.parametrize("value, msg", [(0, "max_wall_time_s must be in (0, inf); got 0"),
                                        ("an hour", "max_wall_time_s must be a number; got 'an hour'")])
def test_a_bad_limit_is_refused(tmp_path, value, msg):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CONFIG.replace("max_wall_time_s: 0.001", f"max_wall_time_s: {json.dumps(value)}"))
    with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        load_config(str(cfg))
