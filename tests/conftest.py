import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the first mujoco import


# the smallest training run worth the name: ~1k steps of a 16-unit policy, one env, one period
TINY = """cspr_gym/Ellipse-v0:
  n_timesteps: 1024
  policy: MlpPolicy
  n_envs: 1
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[16], vf=[16]))"
  n_steps: 256
  batch_size: 128
  n_epochs: 1
  env_kwargs:
    periods: 1
cspr:
  eval_freq: 512
  eval_episodes: 1
  checkpoint_freq: 512
"""


def train_until(cfg, out, prefix: str, new_session: bool = False):
    """(process, lines so far) of `cspr train CFG --out OUT`, read until a line of its output starts
    with `prefix` (waiting on its output, not a clock). new_session: in a process group of its own,
    so that a signal can be sent to the whole group."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "cspr_gym.cli", "train", str(cfg), "--out", str(out),
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=new_session)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.startswith(prefix):
            break
    return proc, lines


def train_config(tmp_path_factory, text: str, name: str = "runs"):
    """(config path, run folder) of a config's text trained in a temporary folder of its own."""
    from cspr_gym.training.train import train

    folder = tmp_path_factory.mktemp(name)
    cfg = folder / f"{name}.yaml"
    cfg.write_text(text)
    return cfg, train(str(cfg), out=str(folder / "run"), progress_bar=False)


@pytest.fixture(scope="session", autouse=True)
def no_files_left_in_the_working_folder():
    """No test may leave files where it was started (MuJoCo's log, a default --out, ...)."""
    before = set(os.listdir("."))
    yield
    left = sorted(set(os.listdir(".")) - before - {".pytest_cache"})
    assert not left, f"tests left {left} in {os.getcwd()}"
