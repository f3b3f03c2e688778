"""A training run SIGKILLed at several moments and resumed each time finishes with its whole
history: every evaluation made before each kill, the best model of all of them, readable files,
and the wall time of every segment."""

import json
import os
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest
from conftest import TINY

from cspr_gym.training.agents import load_agent
from cspr_gym.training.runs import read_evaluations

CONFIG = (TINY.replace("n_timesteps: 1024", "n_timesteps: 3072").replace("eval_episodes: 1", "eval_episodes: 2")
          .replace("checkpoint_freq: 512", "checkpoint_freq: 1024"))


def _start(cfg, run, resume):
    argv = [sys.executable, "-m", "cspr_gym.cli", "train", str(cfg), "--no-progress"]
    argv += ["--resume", str(run)] if resume else ["--out", str(run)]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)


def _kill_when(proc, ready, lines, timeout=240):
    """Read the run's output until ready(line) says so, then SIGKILL it at once (Popen.kill)."""
    deadline = time.time() + timeout
    for line in proc.stdout:
        lines.append(line)
        if ready(line):
            proc.kill()
            break
        assert time.time() < deadline, "".join(lines)
    proc.wait(timeout=60)
    return lines


@pytest.mark.slow
def test_sigkill_at_several_moments_and_resume(tmp_path):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(CONFIG)
    run = tmp_path / "run"
    made = {}  # step -> rewards printed by a finished evaluation, every segment

    def note(lines):
        for line in lines:
            if line.startswith("validation at step") and "reward" in line:
                step = int(line.split()[3].rstrip(":"))
                made.setdefault(step, []).append(float(line.split("reward ")[1].split(",")[0]))

    walls = []
    # 1. before the first checkpoint: right after the first evaluation (step 512 < 1024)
    lines = _kill_when(_start(cfg, run, False), lambda l: "validation at step 512:" in l, [])
    note(lines)
    assert not (run / "checkpoint" / "state.json").exists()
    # 2. between checkpoints: after the evaluation at 1536 (checkpoint at 1024 written)
    lines = _kill_when(_start(cfg, run, True), lambda l: "validation at step 1536:" in l, [])
    note(lines)
    walls.append(float(lines[0].split("(")[1].split(" s")[0]))
    assert json.loads((run / "checkpoint" / "state.json").read_text())["num_timesteps"] == 1024
    # 3. during an evaluation: as soon as the one at 2048 starts
    lines = _kill_when(_start(cfg, run, True), lambda l: l.strip() == "validation at step 2048", [])
    note(lines)
    walls.append(float(lines[0].split("(")[1].split(" s")[0]))
    # 4. to the end
    proc = _start(cfg, run, True)
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out
    lines = out.splitlines(keepends=True)
    note(lines)
    walls.append(float(lines[0].split("(")[1].split(" s")[0]))

    record = read_evaluations(run)
    recorded = {}
    for step, r in zip(record["timesteps"], record["results"]):
        recorded.setdefault(int(step), []).append(float(np.mean(r)))
    for step, rewards in made.items():  # every evaluation that finished before a kill is there
        np.testing.assert_allclose(sorted(recorded[step]), sorted(rewards), rtol=1e-3)
    assert sorted(made) == sorted(recorded) and 3072 in recorded
    assert len(set(record["segment"])) == 4
    best = json.loads((run / "best" / "agent.json").read_text())
    assert best["validation_mean_reward"] == pytest.approx(max(np.mean(r) for r in record["results"]))
    load_agent(run / "best")
    load_agent(run)
    curve = (run / "learning_curve.csv").read_text().splitlines()
    assert len(curve) == 1 + len(record["timesteps"])
    for path in run.rglob("*"):  # nothing unreadable, no temporary file left
        assert not path.name.startswith(".cspr-tmp-"), path
        if path.suffix == ".json":
            json.loads(path.read_text())
        elif path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as d:
                [d[k] for k in d.files]
        elif path.suffix == ".zip":
            assert zipfile.ZipFile(path).testzip() is None
    # the wall time of every segment counts: it only grows across resumes, and the total is past it
    assert walls[0] > 0 and walls == sorted(walls)
    meta = json.loads((run / "agent.json").read_text())
    assert meta["wall_time_s"] > walls[-1] and meta["num_timesteps"] == 3072
    assert os.path.getsize(run / "progress.json") > 0
