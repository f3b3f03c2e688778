"""Safe to open, safe to ship: no code runs from a config or an agent folder, no command destroys
what it did not make (each run in a temp folder, the whole tree compared before and after), no
input hangs, and best/ is whole after any kill."""

import hashlib
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import TINY, train_config

from cspr_gym.cli import main
from cspr_gym.training.agent_files import MANIFEST, read_manifest, recover_folder, sha256
from cspr_gym.training.agents import load_agent, ship_agent
from cspr_gym.training.config import ConfigError, load_config, read_zoo_string
from cspr_gym.training.train import train

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXPLOIT = "nn.__builtins__['__import__']('os').system('touch {marker}')"


def _tree(folder: pathlib.Path) -> dict:
    """Every path under folder, with the SHA-256 of each file (None for a folder)."""
    return {str(p.relative_to(folder)): (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None)
            for p in sorted(folder.rglob("*"))}


# ------------------------------------------------------------------ no code from data
@pytest.mark.parametrize("text", [
    EXPLOIT,
    "dict(activation_fn=__import__('os').system)",
    "dict(net_arch=[64], x=(lambda: 1)())",
    "dict(activation_fn=nn.Module)",
    "[x for x in ().__class__.__base__.__subclasses__()]",
    "dict(**{'a': 1})",
    "open('/etc/passwd').read()",
])
def test_a_config_string_that_is_not_data_is_refused_and_never_run(tmp_path, text):
    marker = tmp_path / "PWNED"
    path = tmp_path / "evil.yaml"
    path.write_text(TINY.replace('policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[16], vf=[16]))"',
                                 f"policy_kwargs: {json.dumps(text.replace('{marker}', str(marker)))}"))
    assert path.read_text() != TINY
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert "policy_kwargs" in str(e.value) and "allowed" in str(e.value)
    assert not marker.exists()


def test_config_strings_read_what_rl_zoo_writes():
    import torch

    assert read_zoo_string("policy_kwargs", "dict(log_std_init=-1.5, net_arch=dict(pi=[128, 128], vf=[128]))") == \
        {"log_std_init": -1.5, "net_arch": {"pi": [128, 128], "vf": [128]}}
    assert read_zoo_string("policy_kwargs", "dict(activation_fn=nn.Tanh, optimizer_class=th.optim.AdamW, "
                                            "ortho_init=False, x=None, y=(1, 2), z={'a': 'b'})") == \
        {"activation_fn": torch.nn.Tanh, "optimizer_class": torch.optim.AdamW, "ortho_init": False, "x": None,
         "y": (1, 2), "z": {"a": "b"}}
    assert read_zoo_string("normalize", "dict(norm_obs=True, norm_reward=False, clip_obs=1e3)") == \
        {"norm_obs": True, "norm_reward": False, "clip_obs": 1000.0}


def test_an_agent_folder_with_code_in_its_config_is_refused_even_with_its_hashes_recomputed(tmp_path):
    """The attack of the issue: config.yaml edited to run a command, its SHA-256 recomputed in
    agent.json (the hashes live in the same folder, so they prove nothing against this)."""
    marker = tmp_path / "PWNED"
    folder = tmp_path / "agent"
    shutil.copytree(ROOT / "agents" / "ellipse", folder)
    cfg = folder / "config.yaml"
    text = cfg.read_text()
    assert "policy_kwargs:" in text
    lines = [f"  policy_kwargs: {json.dumps(EXPLOIT.format(marker=marker))}" if line.strip().startswith(
        "policy_kwargs:") else line for line in text.splitlines()]
    cfg.write_text("\n".join(lines) + "\n")
    meta = json.loads((folder / MANIFEST).read_text())
    meta["sha256"]["config.yaml"] = sha256(cfg)
    (folder / MANIFEST).write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match="policy_kwargs"):
        load_agent(folder)
    for argv in (["evaluate", str(folder), "--episodes", "1"], ["export-policy", str(folder), "--out",
                                                                 str(tmp_path / "p.onnx")]):
        assert main(argv) == 2
    assert not marker.exists()


@pytest.mark.parametrize("name", ["../other/model.zip", "/etc/passwd", "sub/model.zip", "..", ""])
def test_an_agent_folder_names_its_files_never_paths(tmp_path, name):
    folder = tmp_path / "agent"
    shutil.copytree(ROOT / "agents" / "ellipse", folder)
    other = tmp_path / "other"
    other.mkdir()
    shutil.copyfile(folder / "model.zip", other / "model.zip")
    (folder / "sub").mkdir()
    shutil.copyfile(folder / "model.zip", folder / "sub" / "model.zip")
    meta = json.loads((folder / MANIFEST).read_text())
    meta["model"] = name
    (folder / MANIFEST).write_text(json.dumps(meta))
    with pytest.raises(ValueError) as e:
        read_manifest(folder)
    assert "'model'" in str(e.value) and "never a path" in str(e.value)


def test_an_agent_file_that_is_a_link_is_refused(tmp_path):
    folder = tmp_path / "agent"
    shutil.copytree(ROOT / "agents" / "ellipse", folder)
    outside = tmp_path / "model.zip"
    (folder / "model.zip").rename(outside)
    (folder / "model.zip").symlink_to(outside)
    with pytest.raises(ValueError, match="'model' names 'model.zip', a link"):
        read_manifest(folder)


def test_convert_agent_refuses_a_pickle_named_by_a_path(tmp_path, capsys):
    folder = tmp_path / "agent"
    folder.mkdir()
    (tmp_path / "evil.pkl").write_bytes(b"not loaded")
    (folder / MANIFEST).write_text(json.dumps({"vecnormalize": "../evil.pkl"}))
    before = _tree(tmp_path)
    assert main(["convert-agent", str(folder), "--trust-pickle"]) == 2
    assert "'vecnormalize' is '../evil.pkl'" in capsys.readouterr().err
    assert _tree(tmp_path) == before


# ------------------------------------------------------------------ no command destroys what it did not make
def _fake_run(folder: pathlib.Path) -> pathlib.Path:
    """A folder shaped like a finished run (ship's checks of its target come before any read)."""
    for name in ("checkpoint", "eval", "best", "tb"):
        (folder / name).mkdir(parents=True)
    (folder / "checkpoint" / "state.json").write_text("{}")
    (folder / "eval" / "evaluations.npz").write_bytes(b"record")
    (folder / "best" / MANIFEST).write_text("{}")
    (folder / "config.yaml").write_text(TINY)
    (folder / "run.json").write_text('{"seed": 0}')
    (folder / MANIFEST).write_text("{}")
    return folder


@pytest.mark.parametrize("target, message", [
    ("{run}", "is the run"),
    ("{run}/best", "inside the run"),
    ("{run}/new_agent", "inside the run"),
    ("{tmp}", "holds the run"),
    ("{tmp}/mine", "not an agent folder"),
    ("{tmp}/other_run", "training run's folder"),
    ("{tmp}/notes.txt", "is a file"),
    ("{tmp}/agent", "pass --force"),
    ("{tmp}/agent_with_notes", "which ship did not write"),
])
def test_ship_refuses_a_target_it_would_destroy_and_touches_nothing(tmp_path, capsys, target, message):
    run = _fake_run(tmp_path / "run")
    _fake_run(tmp_path / "other_run")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("years of work")
    (tmp_path / "notes.txt").write_text("notes")
    shutil.copytree(ROOT / "agents" / "ellipse", tmp_path / "agent")
    shutil.copytree(ROOT / "agents" / "ellipse", tmp_path / "agent_with_notes")
    (tmp_path / "agent_with_notes" / "my_notes.md").write_text("mine")
    before = _tree(tmp_path)
    argv = ["ship", str(run), target.format(run=run, tmp=tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("cspr ship: error: ") and message in err, err
    assert _tree(tmp_path) == before


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    return train_config(tmp_path_factory, TINY, "tiny")


def test_ship_with_force_replaces_only_an_agent_folder(tiny_run, tmp_path):
    _, run = tiny_run
    agent = tmp_path / "agent"
    shutil.copytree(ROOT / "agents" / "ellipse", agent)
    run_before = _tree(run)
    ship_agent(run, agent, force=True)
    assert json.loads((agent / MANIFEST).read_text())["run_num_timesteps"] == 1024
    assert not (agent / "report.json").exists()  # the old agent's, replaced whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["agent"]
    assert _tree(run) == run_before


def test_train_out_into_another_run_is_refused_and_touches_nothing(tiny_run, tmp_path, capsys):
    cfg, run = tiny_run
    killed = tmp_path / "killed"  # a run of another config, killed before its first checkpoint
    killed.mkdir()
    (killed / "config.yaml").write_text(TINY.replace("seed: 0", "seed: 5"))
    (killed / "run.json").write_text('{"seed": 5, "total_timesteps": 1024}')
    (killed / "eval").mkdir()
    (killed / "eval" / "evaluations.npz").write_bytes(b"its record")
    for target in (killed, run):
        before = _tree(target)
        assert main(["train", str(cfg), "--out", str(target), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert "already holds a run" in err and f"--resume {str(target)!r}" in err, err
        assert _tree(target) == before


def test_resume_with_a_config_that_does_not_exist_is_refused(tiny_run, tmp_path, capsys):
    _, run = tiny_run
    before = _tree(run)
    assert main(["train", str(tmp_path / "missing.yaml"), "--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "missing.yaml" in err and "does not exist" in err
    assert _tree(run) == before


# ------------------------------------------------------------------ best/ is whole after any kill
def test_a_resumed_run_rewrites_a_best_model_left_behind_its_record(tiny_run, tmp_path):
    """A kill after an evaluation's record but before its best/ was written: best/ holds an older
    model. The resumed run takes the best to beat from best/ itself, so its next evaluation of a
    better model rewrites best/ (the old code took it from the record and never did)."""
    _, run = tiny_run
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    meta = json.loads((copy / "best" / MANIFEST).read_text())
    meta.update(validation_mean_reward=-1e9, num_timesteps=1)  # an older, worse best/
    (copy / "best" / MANIFEST).write_text(json.dumps(meta))
    train(str(copy / "config.yaml"), timesteps=1536, resume=str(copy), progress_bar=False)
    record = np.load(copy / "eval" / "evaluations.npz")
    best = json.loads((copy / "best" / MANIFEST).read_text())
    seg1 = record["segment"] == 1
    assert seg1.any()
    i = int(np.argmax(np.where(seg1, record["results"].mean(axis=1), -np.inf)))
    assert best["num_timesteps"] == int(record["timesteps"][i])
    assert best["validation_mean_reward"] == pytest.approx(float(record["results"][i].mean()))
    read_manifest(copy / "best")


def test_a_kill_between_the_renames_of_best_is_recovered(tiny_run, tmp_path):
    """replace_folder moves best/ aside, then renames the new one in: a kill between leaves no
    best/. recover_folder takes the complete new one, else the old one, and removes the rest."""
    _, run = tiny_run
    for complete_new in (True, False):
        copy = tmp_path / f"run{complete_new}"
        shutil.copytree(run, copy)
        old = copy / ".cspr-old-best-x1"
        (copy / "best").rename(old)
        new = copy / ".cspr-tmp-best-x2"
        shutil.copytree(old, new)
        meta = json.loads((new / MANIFEST).read_text())
        meta["num_timesteps"] = 777
        (new / MANIFEST).write_text(json.dumps(meta))
        if not complete_new:
            (new / "model.zip").write_bytes(b"cut short")
        recover_folder(copy / "best")
        expected = 777 if complete_new else json.loads((run / "best" / MANIFEST).read_text())["num_timesteps"]
        assert read_manifest(copy / "best")["num_timesteps"] == expected
        assert not new.exists() and not old.exists()


# ------------------------------------------------------------------ no input hangs
@pytest.mark.parametrize("argv, message", [
    (["trajectory", "ellipse", "--set", "mu1=9**9**9"], "too large to compute"),
    (["trajectory", "ellipse", "--set", "mu1=" + "9" * 5000], "characters long"),
    (["sweep", "configs/ellipse.yaml", "--seeds", "0-1000000"], "at most 1000 trials"),
    (["sweep", "configs/ellipse.yaml", "--seeds", "0-99999999999999999999"], "largest seed"),
    (["sweep", "configs/ellipse.yaml", "--seeds", "0-9", "--grid", "learning_rate=" + ",".join(
        f"{i}e-5" for i in range(1, 200))], "at most 1000"),
    (["sweep", "configs/ellipse.yaml", "--seeds", "0", "--address", "127.0.0.1:1"], "no Ray cluster answers"),
    (["baseline", "ellipse", "--periods", "1000000"], "periods"),
    (["evaluate", "agents/ellipse", "--seed", "20"], "repeat plants"),
    (["evaluate", "agents/ellipse", "--episodes", "1001"], "repeat plants"),
])
def test_inputs_that_hung_are_refused_quickly(capsys, argv, message):
    t0 = time.monotonic()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err) < 2000, err
    assert time.monotonic() - t0 < 30  # every one of these hung or ran for hours before


def test_a_yaml_alias_chain_is_refused_without_expanding_it(tmp_path):
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"] + [
        f"a{i}: &a{i} [*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, "
        f"*a{i - 1}, *a{i - 1}]" for i in range(1, 12)]
    path = tmp_path / "laughs.yaml"
    path.write_text("cspr_gym/Ellipse-v0:\n  n_timesteps: 1024\n  policy: MlpPolicy\n  env_kwargs:\n" +
                    "".join(f"    {line}\n" for line in lines))
    t0 = time.monotonic()
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert "alias" in str(e.value) and len(str(e.value)) < 2000
    assert time.monotonic() - t0 < 10


def test_messages_quote_a_huge_value_cut_short():
    from cspr_gym.core.errors import check_int, short_repr

    huge = [[list(range(1000))] * 1000] * 1000  # a billion entries, shared
    with pytest.raises(ValueError) as e:
        check_int("n", huge)
    assert len(str(e.value)) < 400 and "..." in str(e.value)
    assert short_repr("x" * 10_000).endswith("...'") or len(short_repr("x" * 10_000)) <= 200


def test_human_rendering_without_a_display_raises_instead_of_ending_the_process(tmp_path):
    """Headless, MuJoCo's viewer ends the whole process in GLFW; the env must refuse by name.
    Run in a child process, so a regression fails this test instead of killing the session."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    code = ("import gymnasium as gym, cspr_gym\n"
            "try:\n    env = gym.make('cspr_gym/Ellipse-v0', render_mode='human', periods=1)\n"
            "    env.reset(seed=0)\n    env.render()\n"
            "except ValueError as e:\n    print('REFUSED', e)\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "REFUSED render_mode 'human' needs a display" in out.stdout
