"""Every bad input is refused by name: the exception type (exit code 2 for the CLI) and a message
that names the parameter and the offending value. One table per entry point."""

import json
import pathlib
import shutil

import gymnasium as gym
import numpy as np
import pytest

import cspr_gym  # noqa: F401
from cspr_gym.cli import main
from cspr_gym.core.robot import Robot
from cspr_gym.core.trajectories import TransitionFromRest, make_trajectory
from cspr_gym.training.agents import load_agent
from cspr_gym.training.config import ConfigError, load_config

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _names(message: str, *parts: str) -> None:
    for part in parts:
        assert part in message, f"{part!r} not in {message!r}"


# ------------------------------------------------------------------ env keywords: (kwargs, parameter, value)
ENV_KWARGS = [
    ({"elasticity": "no"}, "elasticity", "'no'"),
    ({"pulleys": 1}, "pulleys", "1"),
    ({"spools": None}, "spools", "None"),
    ({"randomize": "False"}, "randomize", "'False'"),
    ({"closed_form": 0}, "closed_form", "0"),
    ({"allow_infeasible": "yes"}, "allow_infeasible", "'yes'"),
    ({"periods": True}, "periods", "True"),
    ({"periods": 1.5}, "periods", "1.5"),
    ({"periods": 0}, "periods", "0"),
    ({"periods": 1001}, "periods", "1001"),
    ({"transition_periods": 10**9}, "transition_periods", "1000000000"),
    ({"periods": 1000, "drive_rate_hz": 2000.0}, "drive steps", "periods=1000"),
    ({"transition_periods": -1}, "transition_periods", "-1"),
    ({"transition_periods": 2.0}, "transition_periods", "2.0"),
    ({"fidelity": "perfect"}, "fidelity", "'perfect'"),
    ({"trajectory": "spiral"}, "trajectory", "'spiral'"),
    ({"trajectory_params": [1, 2]}, "trajectory_params", "[1, 2]"),
    ({"trajectory_params": {"mu1": True}}, "mu1", "True"),
    ({"trajectory_params": {"mu1": "big"}}, "mu1", "'big'"),
    ({"trajectory_params": {"radius": 2.0}}, "radius", "radius"),
    ({"w_position": -1.0}, "w_position", "-1"),
    ({"w_slack": "high"}, "w_slack", "'high'"),
    ({"w_orientation": float("nan")}, "w_orientation", "nan"),
    ({"w_action_rate": True}, "w_action_rate", "True"),
    ({"position_noise_mm": -0.1}, "position_noise_mm", "-0.1"),
    ({"velocity_noise": float("inf")}, "velocity_noise", "inf"),
    ({"action_scale_mm": 0.0}, "action_scale_mm", "0"),
    ({"kp": -5.0}, "kp", "-5"),
    ({"kd": "soft"}, "kd", "'soft'"),
    ({"control_rate_hz": 0}, "control_rate_hz", "0"),
    ({"control_rate_hz": 30}, "control_rate_hz", "30"),
    ({"drive_rate_hz": -500.0}, "drive_rate_hz", "-500"),
    ({"divergence_mm": 0}, "divergence_mm", "0"),
    ({"max_slack_s": -1.0}, "max_slack_s", "-1"),
    ({"tension_margin_N": 0.0}, "tension_margin_N", "0"),
    ({"position_scale_mm": 0.0}, "position_scale_mm", "0"),
    ({"residual_tension_floor_N": -1.0}, "residual_tension_floor_N", "-1.0"),
    ({"residual_tension_floor_N": "0.1"}, "residual_tension_floor_N", "'0.1'"),
    ({"plant_seeds": "holdout"}, "plant_seeds", "'holdout'"),
    ({"plant_seeds": []}, "plant_seeds", "[]"),
    ({"plant_seeds": [1, -2]}, "plant_seeds", "-2"),
    ({"plant_seeds": [1.5]}, "plant_seeds", "1.5"),
    ({"randomize": False, "plant_seeds": "test"}, "plant_seeds", "'test'"),
    ({"render_mode": "ascii"}, "render_mode", "'ascii'"),
    ({"width": -5}, "width", "-5"),
    ({"height": 0}, "height", "0"),
    ({"width": 10**6}, "width", "1000000"),
    ({"camera": "drone"}, "camera", "'drone'"),
    ({"base_controller": "mpc"}, "base_controller", "'mpc'"),
    ({"base_controller": "task_pi", "base_controller_kwargs": {"ki": -1.0}}, "ki", "-1"),
]


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("kwargs, name, value", ENV_KWARGS, ids=[str(k) for k, _, _ in ENV_KWARGS])
def test_env_keywords(kwargs, name, value):
    with pytest.raises(ValueError) as e:
        gym.make(cspr_gym.GENERAL_ENV_ID, periods=kwargs.pop("periods", 1), **kwargs)
    _names(str(e.value), name, value)


def test_unknown_env_keyword_is_a_type_error_naming_it():
    with pytest.raises(TypeError, match="unexpected keyword argument 'colour'"):
        gym.make(cspr_gym.GENERAL_ENV_ID, colour="red")


# ------------------------------------------------------------------ actions: (action, parameter text, value text)
ACTIONS = [
    (np.zeros((2, 3)), "shape (6,)", "(2, 3)"),
    (np.zeros((6, 1)), "shape (6,)", "(6, 1)"),
    (np.zeros(3), "shape (6,)", "(3,)"),
    (["0.5"] * 6, "real numbers", "'0.5'"),
    ([True] * 6, "real numbers", "True"),
    (np.zeros(6, complex), "real numbers", "complex"),
    ([0, 0, np.nan, 0, 0, 0], "finite", "nan"),
    ([0, 0, 1.5, 0, 0, 0], "[-1, 1]^6", "1.5"),
    ([0, 0, 1 + 1e-7, 0, 0, 0], "[-1, 1]^6", "1.0000001"),
    ([-np.inf, 0, 0, 0, 0, 0], "finite", "-inf"),
]


@pytest.fixture(scope="module")
def env():
    e = gym.make("cspr_gym/Ellipse-v0", periods=1).unwrapped
    yield e
    e.close()


@pytest.mark.parametrize("action, name, value", ACTIONS, ids=[str(i) for i in range(len(ACTIONS))])
def test_actions(env, action, name, value):
    env.reset(seed=0)
    with pytest.raises(ValueError) as e:
        env.step(action)
    _names(str(e.value), "action", name, value)


# ------------------------------------------------------------------ reset options
RESET_OPTIONS = [
    ({"plant_seed": 1.7}, "plant_seed", "1.7"),
    ({"plant_seed": -3}, "plant_seed", "-3"),
    ({"plant_seed": "5"}, "plant_seed", "'5'"),
    ({"plant_seed": True}, "plant_seed", "True"),
    ({"plant": 5}, "reset option", "plant"),
    ([("plant_seed", 5)], "reset options", "plant_seed"),
]


@pytest.mark.parametrize("options, name, value", RESET_OPTIONS, ids=[str(o) for o, _, _ in RESET_OPTIONS])
def test_reset_options(env, options, name, value):
    with pytest.raises(ValueError) as e:
        env.reset(seed=0, options=options)
    _names(str(e.value), name, value)


def test_a_plant_seed_on_a_fixed_plant_is_refused():
    fixed = gym.make("cspr_gym/Ellipse-v0", periods=1, randomize=False).unwrapped
    with pytest.raises(ValueError) as e:
        fixed.reset(seed=0, options={"plant_seed": 5})
    _names(str(e.value), "plant_seed=5", "randomize False")


# ------------------------------------------------------------------ configs: (block text, parameter, value)
HEAD = "cspr_gym/Ellipse-v0:\n  n_timesteps: 1024\n  policy: MlpPolicy\n"
CONFIGS = [
    (HEAD + "  n_envs: 0\n", "n_envs", "0"),
    (HEAD + "  n_envs: four\n", "n_envs", "'four'"),
    (HEAD + "  learning_rate: fast\n", "learning_rate", "'fast'"),
    (HEAD + "  learning_rate: -0.001\n", "learning_rate", "-0.001"),
    (HEAD + "  batch_size: -1\n", "batch_size", "-1"),
    (HEAD + "  n_steps: 1.5\n", "n_steps", "1.5"),
    (HEAD + "  n_epochs: 0\n", "n_epochs", "0"),
    (HEAD + "  gamma: 1.5\n", "gamma", "1.5"),
    (HEAD + "  gae_lambda: -0.1\n", "gae_lambda", "-0.1"),
    (HEAD + "  clip_range: 0\n", "clip_range", "0"),
    (HEAD + "  ent_coef: -1\n", "ent_coef", "-1"),
    (HEAD + "  max_grad_norm: 0\n", "max_grad_norm", "0"),
    (HEAD + "  use_sde: maybe\n", "use_sde", "'maybe'"),
    (HEAD + "  target_kl: -0.1\n", "target_kl", "-0.1"),
    (HEAD + "  learning_rat: 0.1\n", "learning_rat", "learning_rat"),
    (HEAD + "  policy_kwargs: \"dict(net_arch=[64]\"\n", "policy_kwargs", "dict(net_arch=[64]"),
    (HEAD + "  normalize: 3\n", "normalize", "3"),
    (HEAD + "  normalize: \"__import__('os').getcwd()\"\n", "normalize", "allowed"),
    (HEAD + "  policy_kwargs: \"dict(activation_fn=nn.Bogus)\"\n", "policy_kwargs", "'nn.Bogus'"),
    (HEAD + "  policy_kwargs: \"dict(net_arch=[64] * 1000)\"\n", "policy_kwargs", "[64] * 1000"),
    (HEAD + "  env_kwargs: {periods: 5000}\n", "periods", "5000"),
    (HEAD + "  x: &a [1, 2]\n  y: *a\n", "alias", "*a"),
    (HEAD.replace("1024", "100000000000"), "n_timesteps", "100000000000"),
    (HEAD + "cspr:\n  seed: 4294967296\n", "seed", "4294967296"),
    (HEAD + "  normalize: \"dict(norm_obs=True, scale=2)\"\n", "normalize", "scale"),
    (HEAD + "  env_kwargs: {wind: 3}\n", "env_kwargs", "wind"),
    (HEAD + "  env_kwargs: {periods: 0}\n", "periods", "0"),
    (HEAD + "  env_kwargs: {elasticity: \"no\"}\n", "elasticity", "'no'"),
    (HEAD + "  env_kwargs: [1, 2]\n", "env_kwargs", "[1, 2]"),
    (HEAD.replace("1024", "-5"), "n_timesteps", "-5"),
    (HEAD.replace("1024", "lots"), "n_timesteps", "'lots'"),
    (HEAD.replace("MlpPolicy", "CnnPolicy"), "policy", "'CnnPolicy'"),
    ("Pendulum-v1:\n  n_timesteps: 10\n  policy: MlpPolicy\n", "env id", "'Pendulum-v1'"),
    (HEAD + "cspr:\n  checkpoint_freq: -5\n", "checkpoint_freq", "-5"),
    (HEAD + "cspr:\n  eval_freq: often\n", "eval_freq", "'often'"),
    (HEAD + "cspr:\n  eval_episodes: 0\n", "eval_episodes", "0"),
    (HEAD + "cspr:\n  torch_threads: 0\n", "torch_threads", "0"),
    (HEAD + "cspr:\n  seed: -1\n", "seed", "-1"),
    (HEAD + "cspr:\n  vec_env: ray\n", "vec_env", "'ray'"),
    (HEAD + "cspr:\n  init_from: 3\n", "init_from", "3"),
    (HEAD + "cspr:\n  colour: red\n", "colour", "colour"),
    ("cspr_gym/Ellipse-v0: [1, 2", "not valid YAML", "bad.yaml"),
]


@pytest.mark.parametrize("text, name, value", CONFIGS, ids=[str(i) for i in range(len(CONFIGS))])
def test_configs(tmp_path, text, name, value):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_config(path, check_env=True)
    _names(str(e.value), name, value)


def test_a_config_that_is_not_utf8_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(HEAD.encode() + b"# caf\xe9\n")
    with pytest.raises(ConfigError) as e:
        load_config(path)
    _names(str(e.value), "latin1.yaml", "UTF-8")


# ------------------------------------------------------------------ agent folders
def _agent_copy(tmp_path) -> pathlib.Path:
    folder = tmp_path / "agent"
    shutil.copytree(ROOT / "agents" / "ellipse", folder)
    return folder


@pytest.mark.parametrize("damage, name, value", [
    (lambda f: (f / "vecnormalize.npz").write_bytes(b"garbage"), "vecnormalize.npz", "SHA-256"),
    (lambda f: (f / "model.zip").write_bytes(b"garbage"), "model.zip", "SHA-256"),
    (lambda f: (f / "agent.json").write_text("{not json"), "agent.json", "not valid JSON"),
    (lambda f: (f / "agent.json").write_text("[1, 2]"), "agent.json", "JSON object"),
    (lambda f: (f / "config.yaml").write_text("x: 1\n"), "config.yaml", "SHA-256"),
    (lambda f: (f / "agent.json").write_text(json.dumps({**json.loads((f / "agent.json").read_text()),
                                                         "vecnormalize": "vecnormalize.pkl"})),
     "vecnormalize.pkl", "--trust-pickle"),
    (lambda f: (f / "agent.json").write_text(json.dumps({k: v for k, v in json.loads(
        (f / "agent.json").read_text()).items() if k != "sha256"})), "agent.json", "SHA-256"),
])
def test_agent_folders(tmp_path, damage, name, value):
    folder = _agent_copy(tmp_path)
    damage(folder)
    with pytest.raises(ValueError) as e:
        load_agent(folder)
    _names(str(e.value), name, value)


# ------------------------------------------------------------------ core API
@pytest.mark.parametrize("call, name, value", [
    (lambda: Robot.prototype(R=-1.0), "R", "-1"),
    (lambda: Robot.prototype(mass="heavy"), "mass", "'heavy'"),
    (lambda: make_trajectory("ellipse", mu2=True), "mu2", "True"),
    (lambda: TransitionFromRest(make_trajectory("ellipse"), n_periods=True), "transition periods", "True"),
    (lambda: TransitionFromRest(make_trajectory("ellipse"), n_periods=2.0), "transition periods", "2.0"),
    (lambda: TransitionFromRest(make_trajectory("ellipse")).episode_duration(0), "periods", "0"),
    (lambda: TransitionFromRest(make_trajectory("ellipse")).episode_steps(1.5, 0.02), "periods", "1.5"),
    (lambda: TransitionFromRest(make_trajectory("ellipse")).episode_steps(1, 0.0), "dt", "0"),
])
def test_core_api(call, name, value):
    with pytest.raises(ValueError) as e:
        call()
    _names(str(e.value), name, value)


# ------------------------------------------------------------------ CLI: exit 2, `cspr X: error: ...`
CLI = [
    (["trajectory", "spiral"], "trajectory", "'spiral'"),
    (["trajectory", "ellipse", "--set", "radius=2"], "radius", "radius"),
    (["trajectory", "ellipse", "--set", "z_s=0.2"], "z_s", "0.2"),
    (["trajectory", "ellipse", "--set", "mu1=nan"], "mu1", "nan"),
    (["trajectory", "ellipse", "--set", "mu2=True"], "mu2", "got True"),
    (["trajectory", "ellipse", "--set", "mu1=2**1000"], "too large", "mu1=2**1000"),
    (["trajectory", "combined", "--set", "theta0=2"], "theta0", "2"),
    (["trajectory", "ellipse", "--set", "mu1=2.5"], "condition (69)", "0.184361"),
    (["trajectory", "ellipse", "--set", "mu1"], "--set", "'mu1'"),
    (["export", "ellipse", "--rate", "0", "--periods", "1", "--out", "x.csv"], "rate", "0"),
    (["export", "ellipse", "--rate", "1e8", "--periods", "1", "--out", "x.csv"], "rate", "1e+08"),
    (["export", "ellipse", "--rate", "100", "--periods", "0", "--out", "x.csv"], "periods", "0"),
    (["export", "ellipse", "--rate", "100", "--periods", "1", "--out", "{tmp}"], "{tmp}", "folder"),
    (["export", "ellipse", "--rate", "100", "--periods", "1", "--out", "/proc/nope/x.csv"], "/proc/nope/x.csv",
     "cannot write"),
    (["render", "cspr_gym/Nope-v0", "--out", "{tmp}/x.png"], "NAME", "'cspr_gym/Nope-v0'"),
    (["render", "--frames", "0", "--out", "{tmp}/x.png"], "--frames", "0"),
    (["render", "--width", "-5", "--out", "{tmp}/x.png"], "width", "-5"),
    (["render", "--camera", "drone", "--out", "{tmp}/x.png"], "camera", "'drone'"),
    (["evaluate", "{tmp}/nothing"], "agent folder", "nothing"),
    (["evaluate", "agents/ellipse", "--episodes", "0"], "episodes must be", "0"),
    (["evaluate", "agents/ellipse", "--seed", "-1"], "seed must be", "-1"),
    (["evaluate", "agents/ellipse", "--set", "plant_seeds=train"], "plant_seeds", "plant_seeds"),
    (["evaluate", "agents/ellipse", "--set", "floor"], "--set", "'floor'"),
    (["evaluate", "agents/ellipse", "--controllers", "pid,policy"], "controllers must name", "'pid'"),
    (["evaluate", "{tmp}", "--plants", "validation", "--write-report"], "--write-report", "validation"),
    (["compare", "spiral"], "NAME", "'spiral'"),
    (["train", "{tmp}/nope.yaml"], "config file", "nope.yaml"),
    (["train", "configs/ellipse.yaml", "--seed", "-1"], "--seed", "-1"),
    (["train", "configs/ellipse.yaml", "--timesteps", "0"], "--timesteps", "0"),
    (["train", "configs/ellipse.yaml", "--resume", "{tmp}"], "--resume", "state.json"),
    (["ship", "{tmp}", "{tmp}/agent"], "{tmp}", "agent.json"),
    (["convert-agent", "agents/ellipse"], "convert-agent", "--trust-pickle"),
    (["tune", "task_pi", "ellipse", "--plants", "0"], "--plants", "0"),
    (["tune", "task_pi", "ellipse", "--plants", "100000"], "--plants", "100000"),
    (["render", "--frames", "100000", "--out", "{tmp}/x.png"], "--frames", "100000"),
    (["trajectory", "ellipse", "--transition-periods", "100000"], "transition periods", "100000"),
    (["ship", "{tmp}", "{tmp}"], "{tmp}", "agent.json"),
    (["sweep", "configs/ellipse.yaml", "--seeds", "0-5000"], "--seeds", "at most 1000"),
    (["render", "--video", "/proc/nope/x.gif"], "--video", "/proc/nope/x.gif"),
    (["train", "configs/ellipse.yaml", "--timesteps", "100000000000"], "--timesteps", "100000000000"),
    (["train", "configs/ellipse.yaml", "--seed", "4294967296"], "--seed", "4294967296"),
    (["tune", "task_pi", "ellipse", "--max-slack-ratio", "-1"], "--max-slack-ratio", "-1"),
    (["baseline", "ellipse", "--periods", "0"], "periods", "0"),
]


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("argv, name, value", CLI, ids=[" ".join(a) for a, _, _ in CLI])
def test_cli(capsys, tmp_path, argv, name, value):
    fill = lambda s: s.replace("{tmp}", str(tmp_path))  # noqa: E731
    rc = main([fill(a) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith(f"cspr {argv[0]}: error: ") and "Traceback" not in err
    _names(err, fill(name), fill(value))


def test_the_table_covers_at_least_80_bad_inputs():
    assert len(ENV_KWARGS) + len(ACTIONS) + len(RESET_OPTIONS) + len(CONFIGS) + 7 + 5 + len(CLI) >= 80
