"""The writing and reading rules (docs/safety.md), one test per example of the hostile-input study:
destructive writes, files named outside their folder, sizes declared then allocated, hangs, raw
tracebacks, silent wrong answers and late refusals. Each refusal is checked by its message, and
where a folder is at stake, the whole tree before and after."""

import hashlib
import json
import os
import pathlib
import shutil
import socket
import threading
import time
import zipfile

import numpy as np
import pytest
from conftest import TINY, train_config

from cspr_gym.cli import main
from cspr_gym.training.agent_files import MANIFEST, sha256
from cspr_gym.training.config import ConfigError, load_config
from cspr_gym.training.train import train

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _tree(folder: pathlib.Path) -> dict:
    """Every path under folder (links as links), with the SHA-256 of each file."""
    out = {}
    for p in sorted(folder.rglob("*")):
        key = str(p.relative_to(folder))
        if p.is_symlink():
            out[key] = ("link", os.readlink(p))
        elif p.is_file():
            out[key] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[key] = None
    return out


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    return train_config(tmp_path_factory, TINY, "tiny")


def _copy_run(tiny_run, tmp_path) -> pathlib.Path:
    _, run = tiny_run
    copy = tmp_path / "run"
    shutil.copytree(run, copy, symlinks=True)
    return copy


def _agent(tmp_path, name="agent") -> pathlib.Path:
    folder = tmp_path / name
    shutil.copytree(ROOT / "agents" / "ellipse", folder)
    return folder


def _rehash(folder: pathlib.Path) -> None:
    """Recompute an agent folder's SHA-256 as an attacker would (they prove nothing against one)."""
    meta = json.loads((folder / MANIFEST).read_text())
    meta["sha256"] = {name: sha256(folder / name) for name in meta["sha256"]}
    (folder / MANIFEST).write_text(json.dumps(meta))


# ------------------------------------------------------------------ destructive
def test_train_out_refuses_a_folder_of_the_users_files(tmp_path, capsys):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    mine = tmp_path / "mine"
    (mine / "best").mkdir(parents=True)
    (mine / "best" / "notes.md").write_text("mine")
    for name in ("model.zip", "vecnormalize.npz", "learning_curve.csv"):
        (mine / name).write_text("the user's")
    before = _tree(tmp_path)
    assert main(["train", str(cfg), "--out", str(mine), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"--out {str(mine)!r} is a folder of other files (best, learning_curve.csv, model.zip" in err, err
    assert _tree(tmp_path) == before


def test_resume_removes_only_its_own_temporaries(tiny_run, tmp_path):
    cfg, _ = tiny_run
    run = _copy_run(tiny_run, tmp_path)
    users = [run / ".tmp-draft.txt", run / "tb" / ".tmp-notes", run / "checkpoint" / ".tmp-mine.zip",
             run / "mine" / ".cspr-tmp-kept.txt"]
    for p in users:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("the user's")
    own = run / "checkpoint" / ".cspr-tmp-abc-state.json"  # what a kill mid-write leaves
    own.write_text("{")
    train(str(run / "config.yaml"), resume=str(run), timesteps=1024, progress_bar=False)
    assert all(p.read_text() == "the user's" for p in users)
    assert not own.exists()


def test_lever_table_refuses_to_write_over_an_agents_manifest(tiny_run, tmp_path, monkeypatch):
    from test_lever_scripts import _lever_table

    _, run = tiny_run
    agent = _agent(tmp_path)
    before = _tree(agent)
    monkeypatch.chdir(tmp_path)
    code, _, err = _lever_table(f"x={run}", "--plants", "2", "--jobs", "1", "--out", str(agent / "agent"))
    assert code == 2 and f"lies in an agent's folder {str(agent)!r}" in err, err
    assert _tree(agent) == before


def test_ship_refuses_a_folder_inside_another_run_even_with_force(tiny_run, tmp_path, capsys):
    _, run = tiny_run
    other = _copy_run(tiny_run, tmp_path)
    before = _tree(other)
    assert main(["ship", str(run), str(other / "best"), "--force"]) == 2
    err = capsys.readouterr().err
    assert f"lies inside the training run {str(other)!r}" in err, err
    assert _tree(other) == before


def test_ship_force_refuses_an_agent_whose_plots_hold_the_users_files(tiny_run, tmp_path, capsys):
    _, run = tiny_run
    agent = _agent(tmp_path)
    (agent / "plots" / "my_figure.pdf").write_text("the user's")
    before = _tree(tmp_path)
    assert main(["ship", str(run), str(agent), "--force"]) == 2
    err = capsys.readouterr().err
    assert "also holds plots/my_figure.pdf, which ship did not write" in err, err
    assert _tree(tmp_path) == before


def test_an_interrupted_ship_is_cleaned_by_the_next_one_and_only_its_own_folders(tiny_run, tmp_path):
    from cspr_gym.training.agents import ship_agent

    _, run = tiny_run
    agent = _agent(tmp_path)
    leftover = _agent(tmp_path, ".cspr-old-agent-x1")  # a kill after the old agent was set aside
    users = tmp_path / ".old-agent-mine"
    users.mkdir()
    (users / "keep.txt").write_text("the user's")
    ship_agent(run, agent, force=True)
    assert not leftover.exists() and (users / "keep.txt").read_text() == "the user's"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".old-agent-mine", "agent"]


def test_export_policy_never_writes_an_agents_manifest_as_its_sidecar(tmp_path, capsys):
    agent = _agent(tmp_path)
    before = _tree(agent)
    assert main(["export-policy", str(agent), "--out", str(agent / "agent.onnx")]) == 2
    err = capsys.readouterr().err
    assert "--out's sidecar" in err and "lies in an agent's folder" in err, err
    assert _tree(agent) == before


@pytest.mark.parametrize("argv, message", [
    (["render", "ellipse", "--out", "{tmp}/thesis.png"], "already exists and is not a file this command writes"),
    (["render", "ellipse", "--video", "{tmp}/thesis.mp4"], "already exists and is not a file this command writes"),
    (["trajectory", "ellipse", "--plot", "{tmp}/thesis.png"], "already exists and is not a file this command writes"),
    (["export", "ellipse", "--rate", "50", "--periods", "1", "--out", "{tmp}/data.csv"],
     "already exists and is not a file this command writes"),
    (["compare", "ellipse", "--episodes", "1", "--plot", "{tmp}"], "holds data.csv, link.png, thesis.mp4, thesis.png"),
    (["render", "ellipse", "--out", "{tmp}/link.png"], "is a link"),
])
def test_outputs_refuse_to_replace_what_the_command_did_not_write(tmp_path, capsys, argv, message):
    (tmp_path / "thesis.png").write_text("a thesis, not a PNG")
    (tmp_path / "thesis.mp4").write_text("not a video")
    (tmp_path / "data.csv").write_text("my,own,data\n")
    (tmp_path / "link.png").symlink_to(tmp_path / "thesis.png")
    before = _tree(tmp_path)
    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert _tree(tmp_path) == before


def test_an_output_of_the_commands_own_kind_is_replaced(tmp_path, capsys):
    out = tmp_path / "ellipse.csv"
    for _ in range(2):  # the second run replaces the first's CSV
        assert main(["export", "ellipse", "--rate", "50", "--periods", "1", "--out", str(out)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ellipse.csv"]


# ------------------------------------------------------------------ outside the folder
@pytest.mark.parametrize("how", ["parent", "absolute", "link", "fifo", "folder"])
def test_a_checkpoint_names_its_own_files_never_paths_links_or_fifos(tiny_run, tmp_path, capsys, how):
    run = _copy_run(tiny_run, tmp_path)
    ckpt = run / "checkpoint"
    state = json.loads((ckpt / "state.json").read_text())
    other = tmp_path / "other_model.zip"
    shutil.copyfile(ckpt / state["model"], other)
    if how == "parent":
        state["model"] = "../../other_model.zip"
    elif how == "absolute":
        state["model"] = str(other)
    else:
        (ckpt / state["model"]).unlink()
        if how == "link":
            (ckpt / state["model"]).symlink_to(other)
        elif how == "fifo":
            os.mkfifo(ckpt / state["model"])
        else:
            (ckpt / state["model"]).mkdir()
    (ckpt / "state.json").write_text(json.dumps(state))
    before = _tree(tmp_path)
    t0 = time.time()
    assert main(["train", str(run / "config.yaml"), "--resume", str(run), "--no-progress"]) == 2
    assert time.time() - t0 < 60  # a FIFO is refused from its lstat, never opened
    err = capsys.readouterr().err
    expected = {"parent": "never a path", "absolute": "never a path", "link": "is a symbolic link",
                "fifo": "is a FIFO", "folder": "is a folder"}[how]
    assert "checkpoint" in err and expected in err, err
    assert _tree(tmp_path) == before


@pytest.mark.parametrize("text, message", [
    ('[1, 2]', "must hold a JSON object; got list"),
    ('{"num_timesteps": {"a": [1]}, "total_timesteps": 1024}', "'num_timesteps' must be a whole number of steps"),
    ('{"num_timesteps": 1024, "total_timesteps": 1024, "wall_time_s": 1.0, "model": "model_1024.zip", '
     '"vecnormalize": "vecnormalize_1024.npz", "replay_buffer": "replay_buffer_1024.npz"}',
     "names a replay buffer, and this run's learner (on-policy) keeps none"),
    ('{"num_timesteps": 1024, "total_timesteps": 1024, "wall_time_s": 1.0, "model": "model_1024.zip", '
     '"vecnormalize": "vecnormalize_1024.npz", "validation_due": "yes"}',
     "'validation_due' must be true or false (absent: false); got 'yes'"),
    ('{"num_timesteps": 1024, "total_timesteps": 1024, "wall_time_s": 1.0, "model": "model_1024.zip", '
     '"vecnormalize": "vecnormalize_1024.npz", "segment": -1}',
     "'segment' must be a whole number in [0, 1000000] (absent: 0); got -1"),
    ("[" * 100000 + "]" * 100000, "nested too deeply"),
    ("{not json", "is not valid JSON"),
])
def test_a_damaged_checkpoint_state_is_refused_by_name(tiny_run, tmp_path, capsys, text, message):
    run = _copy_run(tiny_run, tmp_path)
    (run / "checkpoint" / "state.json").write_text(text)
    assert main(["train", str(run / "config.yaml"), "--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "state.json" in err and message in err, err


# ------------------------------------------------------------------ sizes before allocation
def _npz_declaring(path: pathlib.Path, name: str, shape: tuple, real: dict) -> None:
    """An npz of `real` arrays plus `name`, whose .npy header declares `shape` (and holds 64 bytes)."""
    with zipfile.ZipFile(path, "w") as z:
        for k, v in real.items():
            with z.open(f"{k}.npy", "w") as f:
                np.lib.format.write_array(f, np.asarray(v))
        with z.open(f"{name}.npy", "w") as f:
            np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": shape})
            f.write(b"\0" * 64)


def test_an_agents_npz_declaring_a_huge_array_is_refused_before_allocating(tmp_path, capsys):
    agent = _agent(tmp_path)
    with np.load(agent / "vecnormalize.npz") as d:
        real = {k: d[k] for k in d.files if k != "obs_mean"}
    _npz_declaring(agent / "vecnormalize.npz", "obs_mean", (10_000_000_000,), real)
    assert (agent / "vecnormalize.npz").stat().st_size < 4096
    _rehash(agent)
    assert main(["evaluate", str(agent), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "vecnormalize.npz" in err and "arrays declare more than" in err, err


def test_an_evaluation_record_declaring_a_huge_array_is_refused(tiny_run, tmp_path, capsys):
    run = _copy_run(tiny_run, tmp_path)
    with np.load(run / "eval" / "evaluations.npz") as d:
        real = {k: d[k] for k in d.files if k != "results"}
    _npz_declaring(run / "eval" / "evaluations.npz", "results", (1 << 20, 1 << 20), real)
    assert main(["train", str(run / "config.yaml"), "--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "evaluations.npz" in err and "declare more than" in err, err


def test_a_replay_buffer_that_would_not_fit_in_memory_is_refused_by_the_config_check(tmp_path, monkeypatch):
    import cspr_gym.core.files as files

    monkeypatch.setattr(files, "physical_memory", lambda: 24 << 30)  # this machine's size, whatever runs the test
    path = tmp_path / "sac.yaml"
    path.write_text(TINY.replace("  n_steps: 256\n  batch_size: 128\n  n_epochs: 1\n", "  buffer_size: 100000000\n")
                    .replace("cspr:\n", "cspr:\n  algo: sac\n"))
    with pytest.raises(ConfigError, match=r"buffer_size 100,000,000 of observations of \d+ entries needs [\d.]+ GiB"):
        load_config(path)


def test_copies_times_episode_length_is_bounded_before_the_tables_are_made(monkeypatch):
    import gymnasium as gym

    import cspr_gym.envs.vector as vector

    monkeypatch.setattr(vector, "physical_memory", lambda: 1 << 30)
    with pytest.raises(ValueError, match=r"num_envs=8 copies of an episode of [\d,]+ drive steps need about"):
        gym.make_vec("cspr_gym/Ellipse-v0", num_envs=8, vectorization_mode="vector_entry_point", periods=40)


def test_the_batch_memory_check_counts_each_copys_mujoco_model_and_data_beside_its_tables(monkeypatch):
    import gymnasium as gym

    import cspr_gym.envs.vector as vector

    env = gym.make("cspr_gym/Ellipse-v0").unwrapped
    tables, mujoco_bytes = vector.copy_bytes(env)
    # by hand: the tables' rows at TABLE_ROW_BYTES; MuJoCo's own buffer sizes of the model and of two MjData
    assert tables == len(env.table.t) * vector.TABLE_ROW_BYTES
    assert mujoco_bytes == env.plant.model.nbuffer + 2 * env.plant.data.nbuffer > 1 << 20
    # a machine where 64 copies' tables fit in MEMORY_SHARE, and their tables with their models do not
    memory = int(64 * (tables + mujoco_bytes / 2) / vector.MEMORY_SHARE)
    assert 64 * tables < vector.MEMORY_SHARE * memory < 64 * (tables + mujoco_bytes)
    monkeypatch.setattr(vector, "physical_memory", lambda: memory)
    with pytest.raises(ValueError, match=r"num_envs=64 copies .* GiB of reference tables, 0\.3 GiB of MuJoCo models"):
        gym.make_vec("cspr_gym/Ellipse-v0", num_envs=64, vectorization_mode="vector_entry_point")
    envs = gym.make_vec("cspr_gym/Ellipse-v0", num_envs=2, vectorization_mode="vector_entry_point")  # fits
    envs.close()


# ------------------------------------------------------------------ hangs
def test_physics_dt_has_a_floor_so_a_step_ends():
    import gymnasium as gym

    with pytest.raises(ValueError, match=r"physics_dt must be in \[1e-05, 0.01\]; got 1e-09"):
        gym.make("cspr_gym/Ellipse-v0", physics_dt=1e-9)
    with pytest.raises(ValueError, match=r"2,000 physics steps of 1e-05 s; at most 1,000 per drive step"):
        gym.make("cspr_gym/Ellipse-v0", physics_dt=1e-5, drive_rate_hz=50)


def test_a_huge_config_is_refused_from_its_size(tmp_path):
    path = tmp_path / "huge.yaml"
    path.write_text(TINY + "# " + "x" * (2 << 20) + "\n")
    t0 = time.time()
    with pytest.raises(ConfigError, match=r"is 2,\d{3},\d{3} bytes; at most 1,048,576 are read"):
        load_config(path)
    assert time.time() - t0 < 5


def test_a_sweep_address_where_no_ray_head_listens_is_refused_before_anything_is_written(tmp_path, capsys):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    port = server.getsockname()[1]

    def serve():  # an HTTP/1 server: reads the request, answers 400
        for _ in range(4):
            try:
                conn, _ = server.accept()
            except OSError:
                return
            with conn:
                conn.recv(1024)
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n")

    threading.Thread(target=serve, daemon=True).start()
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    t0 = time.time()
    assert main(["sweep", str(cfg), "--seeds", "0", "--address", f"127.0.0.1:{port}",
                 "--out", str(tmp_path / "sweep")]) == 2
    assert time.time() - t0 < 30
    server.close()
    err = capsys.readouterr().err
    assert "it is not a Ray head" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.yaml"]


def test_a_sweep_never_writes_into_a_run(tiny_run, tmp_path, capsys):
    run = _copy_run(tiny_run, tmp_path)
    before = _tree(tmp_path)
    for out in (run, run / "sweep"):
        assert main(["sweep", str(run / "config.yaml"), "--seeds", "0", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "a training run's folder" in err and "a sweep writes only into a folder of its own" in err, err
    assert _tree(tmp_path) == before


# ------------------------------------------------------------------ tracebacks become refusals
def test_deeply_nested_yaml_is_refused_by_name(tmp_path):
    path = tmp_path / "deep.yaml"
    path.write_text(TINY.replace("  env_kwargs:\n", "  deep: " + "[" * 5000 + "]" * 5000 + "\n  env_kwargs:\n"))
    with pytest.raises(ConfigError, match=r"is not valid YAML: nested more than 32 levels deep"):
        load_config(path)


def test_a_deeply_nested_agent_manifest_is_refused_by_name(tmp_path):
    from cspr_gym.training.agents import load_agent

    agent = _agent(tmp_path)
    (agent / MANIFEST).write_text('{"x": ' + "[" * 100000 + "]" * 100000 + "}")
    with pytest.raises(ValueError, match=r"agent manifest '.*agent.json' is nested too deeply"):
        load_agent(agent)


def test_a_pickle_where_an_agents_model_should_be_is_refused_and_never_run(tmp_path):
    import torch

    from cspr_gym.training.agents import load_agent

    marker = tmp_path / "PWNED"

    class Evil:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)

    agent = _agent(tmp_path)
    model = agent / "model.zip"
    with zipfile.ZipFile(model) as z:
        members = {n: z.read(n) for n in z.namelist()}
    buf = tmp_path / "evil.pth"
    torch.save({"weights": Evil()}, buf)
    members["policy.pth"] = buf.read_bytes()
    with zipfile.ZipFile(model, "w") as z:
        for n, data in members.items():
            z.writestr(n, data)
    _rehash(agent)
    with pytest.raises(ValueError, match=r"model file '.*model.zip' holds a pickle that weights_only refuses to run"):
        load_agent(agent)
    assert not marker.exists()


@pytest.mark.parametrize("kwargs, message", [
    ("lstm_hidden_size=-1", "policy_kwargs lstm_hidden_size must be a whole number in [1, 4096]; got -1"),
    ("net_arch=[64, 0]", "policy_kwargs net_arch[1] must be a whole number in [1, 4096]; got 0"),
    ("net_arch=dict(pi=[16], qq=[3])", "policy_kwargs net_arch as a dict takes pi, vf (and qf)"),
    ("log_std_init=float('nan')", "policy_kwargs"),
    ("bogus=1", "unknown policy_kwargs key(s) ['bogus']"),
])
def test_policy_kwargs_are_checked_before_torch_sees_them(tmp_path, kwargs, message):
    path = tmp_path / "c.yaml"
    policy = "MlpLstmPolicy" if "lstm" in kwargs else "MlpPolicy"
    path.write_text(TINY.replace("policy: MlpPolicy", f"policy: {policy}").replace(
        "dict(log_std_init=-1.5, net_arch=dict(pi=[16], vf=[16]))", f"dict({kwargs})"))
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert message in str(e.value), str(e.value)


def test_the_batched_env_takes_numpy_seeds_and_refuses_a_bad_reset_or_step_as_a_whole():
    import gymnasium as gym

    v = gym.make_vec("cspr_gym/Ellipse-v0", num_envs=2, vectorization_mode="vector_entry_point", periods=1)
    obs, info = v.reset(seed=np.int64(3), options={"plant_seed": [1, 2]})
    assert list(info["plant_seed"]) == [1, 2]
    v.step(np.zeros((2, 6), np.float32))
    ks = [e.unwrapped._k for e in v.envs]
    for options, message in (({"reset_mask": [True]}, "must be 2 booleans, one per copy"),
                             ({"reset_mask": np.array([1, 0])}, "must be 2 booleans, one per copy"),
                             ({"plant_seed": [1, -2]}, "copy 1: reset option plant_seed must be a whole number >= 0"),
                             ({"trajectory_seed": 3}, "copy 0: reset option trajectory_seed=3 picks a drawn")):
        with pytest.raises(ValueError) as e:
            v.reset(seed=0, options=options)
        assert message in str(e.value), str(e.value)
        assert [e.unwrapped._k for e in v.envs] == ks  # no copy was reset
    with pytest.raises(ValueError, match=r"actions of copies \[1\] must be in the action space .*no copy was stepped"):
        v.step(np.array([[0.0] * 6, [2.0] * 6]))
    assert [e.unwrapped._k for e in v.envs] == ks
    v.close()


# ------------------------------------------------------------------ held out means held out
def test_compare_with_a_trajectory_distribution_scores_held_out_trajectories():
    from cspr_gym.core.distributions import held_out_trajectory_seeds
    from cspr_gym.evaluation.evaluate import compare_controllers

    rep = compare_controllers("cspr_gym/Ellipse-v0", {"trajectory_distribution": {"mu1": [0.6, 1.2]}, "periods": 1,
                                                      "transition_periods": 3},
                              episodes=2, controllers=["feedforward"])
    assert rep["trajectory_seeds"] == held_out_trajectory_seeds(2, 0, "test")
    assert rep["plant_set"] == "test"


# ------------------------------------------------------------------ refused before the first episode
def _no_episodes(monkeypatch):
    import cspr_gym.evaluation.evaluate as evaluate
    import cspr_gym.evaluation.robustness as robustness

    def refuse(*a, **k):
        raise AssertionError("an episode ran before the refusal")

    monkeypatch.setattr(robustness, "run_controllers", refuse)
    monkeypatch.setattr(evaluate, "run_controllers", refuse)


def test_robustness_refuses_a_bad_row_before_the_nominal_row_runs(monkeypatch):
    from cspr_gym.evaluation.robustness import parse_vary, robustness

    _no_episodes(monkeypatch)
    with pytest.raises(ValueError, match=r"--vary action_delay_steps=51: action_delay_steps must be"):
        robustness("agents/ellipse", parse_vary(["action_delay_steps=2,51"]), episodes=1)


def test_evaluate_refuses_a_bad_against_before_the_scoreboard_runs(monkeypatch, tmp_path):
    from cspr_gym.evaluation.evaluate import evaluate

    _no_episodes(monkeypatch)
    with pytest.raises(ValueError, match=r"against .* was trained on cspr_gym/Combined-v0"):
        evaluate("agents/ellipse", episodes=1, against="agents/combined")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        evaluate("agents/ellipse", episodes=1, against=str(tmp_path / "nowhere"))


# ------------------------------------------------------------------ inputs the study did not list
def test_outputs_never_land_in_a_run_or_an_agent_folder(tiny_run, tmp_path, capsys):
    run = _copy_run(tiny_run, tmp_path)
    agent = _agent(tmp_path)
    before = _tree(tmp_path)
    for argv, message in (
            (["export-policy", str(agent), "--out", str(agent / "config.onnx")], "lies in an agent's folder"),
            (["compare", "ellipse", "--episodes", "1", "--plot", str(run / "figures")], "lies in the training run"),
            (["compare", "ellipse", "--episodes", "1", "--plot", str(agent)], "is an agent's folder"),
            (["robustness", str(agent), "--vary", "kp=100", "--out", str(agent / "report.json")],
             "lies in an agent's folder"),
            (["learning-curve", str(agent), "--out", str(agent / "model.zip")], "lies in an agent's folder"),
            (["render", "ellipse", "--video", str(agent / "plots" / "episode.gif")], "lies in an agent's folder"),
            (["learning-curve", str(agent), "--out", str(tmp_path / "curve.zip")], "--out must name a .png file")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err, err
    assert _tree(tmp_path) == before


def test_agent_files_that_are_fifos_bombs_or_objects_are_refused_by_name(tmp_path):
    from cspr_gym.training.agents import load_agent

    fifo = _agent(tmp_path, "fifo")
    (fifo / "config.yaml").unlink()
    os.mkfifo(fifo / "config.yaml")
    with pytest.raises(ValueError, match=r"'config' names 'config.yaml', and the file .* is a FIFO"):
        load_agent(fifo)
    bomb = _agent(tmp_path, "bomb")
    with zipfile.ZipFile(bomb / "model.zip", "a", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open("bomb", "w", force_zip64=True) as f:
            for _ in range(140):
                f.write(bytes(1 << 24))  # 2.3 GB of zeros, a few MB compressed
    _rehash(bomb)
    with pytest.raises(ValueError, match=r"model file '.*model.zip' declares 2,3\d\d,\d{3},\d{3} bytes uncompressed"):
        load_agent(bomb)
    objects = _agent(tmp_path, "objects")
    with np.load(objects / "vecnormalize.npz") as d:
        v = {k: d[k] for k in d.files}
    v["obs_var"] = np.array([{"a": 1}] * len(v["obs_var"]), dtype=object)
    np.savez(objects / "vecnormalize.npz", **v)
    _rehash(objects)
    with pytest.raises(ValueError, match=r"array 'obs_var' holds Python objects \(dtype object\)"):
        load_agent(objects)


def test_a_config_that_is_a_device_is_refused_without_reading_it():
    with pytest.raises(ConfigError, match=r"config file '/dev/zero' is not a file; a regular file is required"):
        load_config("/dev/zero")


@pytest.mark.parametrize("argv, message", [
    (["learn-ilc", "ellipse", "--set", "iterations=5"], "learn-ilc's env keywords (--set): env keyword(s) "
                                                       "['iterations'] cannot be set here"),
    (["tune", "task_pi", "ellipse", "--set", "plant_seeds=[1]"], "tune's env keywords (--set): env keyword(s) "
                                                                  "['plant_seeds'] cannot be set here"),
])
def test_every_command_refuses_an_env_keyword_it_cannot_set_by_name(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err, err


def test_resume_and_out_never_write_into_an_agent(tmp_path, capsys):
    agent = _agent(tmp_path)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    before = _tree(agent)
    assert main(["train", str(agent / "config.yaml"), "--resume", str(agent), "--no-progress"]) == 2
    assert "is not a training run's folder" in capsys.readouterr().err
    assert main(["train", str(cfg), "--out", str(agent / "sub"), "--no-progress"]) == 2
    assert "lies inside the agent" in capsys.readouterr().err
    assert _tree(agent) == before


@pytest.mark.parametrize("line, message", [
    ("  n_envs: 100000\n", "n_envs must be a whole number in [1, 1024]; got 100000"),
    ("  n_envs: 1000\n  n_steps: 500000\n", "n_steps x n_envs = 500,000,000 of observations"),
])
def test_a_config_whose_buffers_would_not_fit_is_refused(tmp_path, monkeypatch, line, message):
    import cspr_gym.core.files as files

    monkeypatch.setattr(files, "physical_memory", lambda: 24 << 30)
    path = tmp_path / "c.yaml"
    path.write_text(TINY.replace("  n_envs: 1\n", line).replace("  n_steps: 256\n", "" if "n_steps" in line else
                                                                "  n_steps: 256\n"))
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert message in str(e.value), str(e.value)


def test_compare_set_trajectory_distribution_on_the_command_line_scores_held_out_trajectories(capsys):
    from cspr_gym.core.distributions import held_out_trajectory_seeds

    argv = ["compare", "ellipse", "--episodes", "2", "--controllers", "task_pi", "--json", "--set", "periods=1",
            "--set", "transition_periods=3", "--set", "trajectory_distribution={'mu1': [0.6, 1.2]}"]
    assert main(argv) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["trajectory_seeds"] == held_out_trajectory_seeds(2, 0, "test") and rep["plant_set"] == "test"


def test_compare_refuses_a_base_controller_it_would_silently_drop(capsys):
    assert main(["compare", "ellipse", "--episodes", "1", "--set", "base_controller=task_pi"]) == 2
    assert "compare runs every controller on the analytic baseline, so base_controller has no meaning" in \
        capsys.readouterr().err


# ------------------------------------------------------------------ the rest of the refusals, by message
def test_an_episode_of_too_many_physics_steps_is_refused_before_its_tables():
    import gymnasium as gym

    with pytest.raises(ValueError, match=r"physics steps; at most 100,000,000 are allowed: raise physics_dt or lower "
                                         r"periods"):
        gym.make("cspr_gym/Ellipse-v0", physics_dt=1e-5, periods=1000)


@pytest.mark.parametrize("line, message", [
    ("  n_steps: 256\n", "n_steps must be a whole number in [2, 1000000]; got 2000000"),
    ("  n_epochs: 1\n", "n_epochs must be a whole number in [1, 1000]; got 2000000"),
    ("  eval_episodes: 1\n", "eval_episodes must be a whole number in [1, 1000]; got 2000000"),
])
def test_learner_counts_are_bounded_by_name(tmp_path, line, message):
    path = tmp_path / "c.yaml"
    key = line.split(":")[0]
    path.write_text(TINY.replace(line, f"{key}: 2000000\n"))
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert message in str(e.value), str(e.value)


def test_optimizer_kwargs_must_be_a_dict(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(TINY.replace("dict(log_std_init=-1.5, net_arch=dict(pi=[16], vf=[16]))",
                                 "dict(optimizer_kwargs=3)"))
    with pytest.raises(ConfigError, match=r"policy_kwargs optimizer_kwargs must be a dict of the optimiser's "
                                          r"arguments; got 3"):
        load_config(path)


@pytest.mark.parametrize("name, text, message", [
    ("run.json", '{"seed": "zero"}', "must hold the run's seed, a whole number in [0, 2**32); got 'zero'"),
    ("run.json", "[" * 100000 + "]" * 100000, "nested too deeply"),
    ("progress.json", '{"wall_time_s": -5}', "must hold a wall_time_s >= 0; got -5"),
])
def test_a_damaged_run_record_is_refused_by_name(tiny_run, tmp_path, capsys, name, text, message):
    run = _copy_run(tiny_run, tmp_path)
    (run / name).write_text(text)
    assert main(["train", str(run / "config.yaml"), "--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert name in err and message in err, err


def test_a_damaged_sweep_record_is_refused_by_name(tmp_path, capsys):
    from cspr_gym.training.sweep import SweepError, trial_state

    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "sweep_spec.json").write_text('{"config_text": "x"}')
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    assert main(["sweep", str(cfg), "--seeds", "0", "--out", str(sweep)]) == 2
    assert "is not a sweep's record (it lacks config_text, grid, timesteps or seeds)" in capsys.readouterr().err
    trial = tmp_path / "trial"
    trial.mkdir()
    (trial / "progress.json").write_text('{"num_timesteps": "many"}')
    with pytest.raises(SweepError, match=r"trial record '.*progress.json' is damaged \(it must hold num_timesteps, "
                                         r"wall_time_s\)"):
        trial_state(trial)


def test_a_plot_folder_that_is_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["compare", "ellipse", "--episodes", "1", "--plot", str(tmp_path / "notes.txt")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_the_batched_env_with_autoreset_disabled_refuses_to_step_an_ended_copy():
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    v = gym.make_vec("cspr_gym/Ellipse-v0", num_envs=2, vectorization_mode="vector_entry_point", periods=1,
                     autoreset_mode=AutoresetMode.DISABLED)
    v.reset(seed=0)
    v.unwrapped._autoreset_envs[1] = True  # copy 1's episode has ended
    ks = [e.unwrapped._k for e in v.envs]
    with pytest.raises(RuntimeError, match=r"autoreset_mode DISABLED while copies \[1\] have ended their episodes"):
        v.step(np.zeros((2, 6)))
    assert [e.unwrapped._k for e in v.envs] == ks
    v.close()


def test_a_training_runs_envs_are_refused_by_memory_before_they_are_made(monkeypatch):
    """A config's n_envs copies are sized on one env before make_vec_env makes any (n_envs 1024,
    the config's limit, of a long episode would otherwise take more than a 24 GiB machine has)."""
    import gymnasium as gym

    import cspr_gym.envs.vector as vector
    from cspr_gym.training import runs

    made = []
    monkeypatch.setattr("stable_baselines3.common.env_util.make_vec_env", lambda *a, **k: made.append(1))
    tables, mujoco_bytes = vector.copy_bytes(gym.make("cspr_gym/Ellipse-v0").unwrapped)
    monkeypatch.setattr(vector, "physical_memory", lambda: int(64 * (tables + mujoco_bytes / 2) / vector.MEMORY_SHARE))
    with pytest.raises(ValueError, match=r"n_envs=64 copies of an episode of [\d,]+ drive steps need about .* GiB of "
                                         r"MuJoCo models and data\), over 25%"):
        runs.make_env("cspr_gym/Ellipse-v0", 64, {}, seed=0)
    assert not made  # refused before any env was made
    runs.make_env("cspr_gym/Ellipse-v0", 2, {}, seed=0)
    assert made == [1]
