"""Hostile inputs against the writing and reading rules (docs/safety.md), as a new user would try
them: each `cspr` command run in a child process on a copy of a shipped agent and files made
for the occasion, in a temporary folder. Each line: the exit code (2 is a refusal by name), the
seconds it took (a hang would show as HANG after its timeout), whether a watched folder changed,
and the last line the command printed to stderr. Nothing of the repository is written.

    MUJOCO_GL=egl python docs/safety/hostile_inputs.py     (docs/safety/hostile_inputs.txt: what it printed)
"""

import hashlib
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]
T = pathlib.Path(tempfile.mkdtemp(prefix="cspr-hostile-"))


def tree(f):
    return {
        str(p): (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() and not p.is_symlink() else None)
        for p in sorted(f.rglob("*"))
    }


def cspr(*args, timeout=120):
    t0 = time.time()
    try:
        r = subprocess.run(
            [sys.executable, "-m", "cspr_gym.cli", *map(str, args)],
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=T,
        )
        out = (r.stderr.strip().splitlines() or [""])[-1][:230].replace(str(T), "TMP")
        return r.returncode, out, time.time() - t0
    except subprocess.TimeoutExpired:
        return "HANG", "", time.time() - t0


def rehash(folder):
    meta = json.loads((folder / "agent.json").read_text())
    meta["sha256"] = {n: hashlib.sha256((folder / n).read_bytes()).hexdigest() for n in meta["sha256"]}
    (folder / "agent.json").write_text(json.dumps(meta))


COUNTS = {"refused": 0, "ran": 0, "hang": 0, "traceback": 0, "changed": 0}


def case(name, *args, setup=None, watch=None, timeout=120):
    if setup:
        setup()
    before = tree(watch) if watch else None
    rc, msg, dt = cspr(*args, timeout=timeout)
    changed = bool(watch) and tree(watch) != before
    COUNTS["refused" if rc == 2 else "hang" if rc == "HANG" else "ran" if rc == 0 else "traceback"] += 1
    COUNTS["changed"] += changed
    print(f"{name:44s} rc={rc} {dt:5.1f}s changed={changed} | {msg}", flush=True)


agent = T / "agent"
shutil.copytree(ROOT / "agents" / "ellipse", agent)
tiny = T / "tiny.yaml"
tiny.write_text((ROOT / "tests" / "conftest.py").read_text().split('TINY = """')[1].split('"""')[0])


def fifo_cfg():
    a2 = T / "a2"
    shutil.copytree(ROOT / "agents" / "ellipse", a2)
    (a2 / "config.yaml").unlink()
    os.mkfifo(a2 / "config.yaml")


def bomb():
    a3 = T / "a3"
    shutil.copytree(ROOT / "agents" / "ellipse", a3)
    with zipfile.ZipFile(a3 / "model.zip", "a", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open("bomb", "w", force_zip64=True) as f:
            for _ in range(160):
                f.write(bytes(1 << 24))
    rehash(a3)


def objnpz():
    a4 = T / "a4"
    shutil.copytree(ROOT / "agents" / "ellipse", a4)
    with np.load(a4 / "vecnormalize.npz") as d:
        v = {k: d[k] for k in d.files}
    v["obs_mean"] = np.array([{"a": 1}] * len(v["obs_mean"]), dtype=object)
    np.savez(a4 / "vecnormalize.npz", **v)
    rehash(a4)


def agent_list():
    a5 = T / "a5"
    shutil.copytree(ROOT / "agents" / "ellipse", a5)
    (a5 / "agent.json").write_text("[1,2]")


def ilc_deep():
    (T / "deep.json").write_text("[" * 100000 + "]" * 100000)


def cfg(name, *changes):
    """A copy of the tiny config with (old, new) text changes."""
    text = tiny.read_text()
    for old, new in changes:
        text = text.replace(old, new)
    (T / name).write_text(text)
    return T / name


case(
    "robustness --out agent/report.json",
    "robustness",
    agent,
    "--vary",
    "kp=100",
    "--episodes",
    "1",
    "--out",
    agent / "report.json",
    watch=agent,
)
case(
    "learn-ilc --out agent/agent.json --force",
    "learn-ilc",
    "ellipse",
    "--out",
    agent / "agent.json",
    "--force",
    watch=agent,
)
case("evaluate --plot agent (agent folder)", "evaluate", agent, "--episodes", "1", "--plot", agent, watch=agent)
case("train --out agent", "train", ROOT / "configs/ellipse.yaml", "--out", agent, "--timesteps", "10", watch=agent)
case("learning-curve --out agent/model.zip", "learning-curve", agent, "--out", agent / "model.zip", watch=agent)
case("agent config.yaml is a FIFO", "evaluate", T / "a2", "--episodes", "1", setup=fifo_cfg, timeout=60)
case("model.zip zip bomb (2.7 GB declared)", "evaluate", T / "a3", "--episodes", "1", setup=bomb)
case("vecnormalize object dtype", "evaluate", T / "a4", "--episodes", "1", setup=objnpz)
case("control_rate_hz=1e-9", "compare", "ellipse", "--episodes", "1", "--set", "control_rate_hz=1e-9")
case("drive_rate_hz=1e9", "compare", "ellipse", "--episodes", "1", "--set", "drive_rate_hz=1e9")
case(
    "periods 1000 transition 1000",
    "compare",
    "ellipse",
    "--episodes",
    "1",
    "--set",
    "periods=1000",
    "--set",
    "transition_periods=1000",
    timeout=120,
)
case("config is /dev/zero", "train", "/dev/zero", "--timesteps", "10", "--out", T / "r0")
case("config is /dev/urandom link", "train", "/dev/urandom", "--timesteps", "10", "--out", T / "r1")
case("agent.json a list", "evaluate", T / "a5", "--episodes", "1", setup=agent_list)
case(
    "ilc table deeply nested",
    "evaluate",
    agent,
    "--episodes",
    "1",
    "--set",
    "base_controller=ilc",
    "--set",
    "base_controller_kwargs={'table': 'deep.json'}",
    setup=ilc_deep,
)
case("compare --set base_controller", "compare", "ellipse", "--episodes", "1", "--set", "base_controller=task_pi")
case("compare --plot a file", "compare", "ellipse", "--episodes", "1", "--plot", agent / "agent.json", watch=agent)
case("sweep --out agent", "sweep", ROOT / "configs/ellipse.yaml", "--seeds", "0", "--out", agent, watch=agent)
case(
    "sweep --address ray://127.0.0.1:1",
    "sweep",
    ROOT / "configs/ellipse.yaml",
    "--seeds",
    "0",
    "--address",
    "ray://127.0.0.1:1",
    "--out",
    T / "sw",
)
case("export-policy --out agent/config.onnx", "export-policy", agent, "--out", agent / "config.onnx", watch=agent)
case(
    "render --video into agent/plots/",
    "render",
    "ellipse",
    "--video",
    agent / "plots" / "episode.gif",
    "--seconds",
    "0.02",
    watch=agent,
)
case("resume into an agent folder", "train", agent / "config.yaml", "--resume", agent, watch=agent)
case("train --out inside an agent", "train", tiny, "--out", agent / "sub", watch=agent)
case(
    "--set deeply nested list",
    "compare",
    "ellipse",
    "--episodes",
    "1",
    "--set",
    "trajectory_params=" + "[" * 300 + "]" * 300,
)
case("--set huge exponent float", "compare", "ellipse", "--episodes", "1", "--set", "kp=1e999")
case("--set kp=nan", "compare", "ellipse", "--episodes", "1", "--set", "kp=float('nan')")
case("trajectory mu1=1e308", "trajectory", "ellipse", "--set", "mu1=1e308")
case("render --seconds 1e12", "render", "ellipse", "--video", T / "v.gif", "--seconds", "1e12", "--every", "10**9")
case("render --width 100000", "render", "ellipse", "--out", T / "x.png", "--width", "100000")
case("n_envs 100000", "train", cfg("c1.yaml", ("n_envs: 1", "n_envs: 100000")), "--out", T / "r1")
case("n_steps 10**9", "train", cfg("c2.yaml", ("n_steps: 256", "n_steps: 1000000000")), "--out", T / "r2")
case(
    "eval_episodes 10**9", "train", cfg("c3.yaml", ("eval_episodes: 1", "eval_episodes: 1000000000")), "--out", T / "r3"
)
case(
    "n_steps 500000 x n_envs 1000",
    "train",
    cfg("c4.yaml", ("n_steps: 256", "n_steps: 500000"), ("n_envs: 1", "n_envs: 1000")),
    "--out",
    T / "r4",
)
case("evaluate --episodes 10**6", "evaluate", agent, "--episodes", "1000000")
case("tune --plants 10**6", "tune", "task_pi", "ellipse", "--plants", "1000000")
case("compare --seed -1", "compare", "ellipse", "--episodes", "1", "--seed", "-1")
case("evaluate --workers 10**6", "evaluate", agent, "--episodes", "1", "--workers", "1000000")
case("tune --workers -1", "tune", "task_pi", "ellipse", "--workers", "-1")
case("learn-ilc --workers 0", "learn-ilc", "ellipse", "--workers", "0")
case("export --rate 1e12", "export", "ellipse", "--rate", "1e12", "--periods", "1", "--out", T / "e.csv")
case("learn-ilc iterations 10**9", "learn-ilc", "ellipse", "--set", "iterations=1000000000")
case("sweep --seeds 0 --grid bogus=1", "sweep", tiny, "--seeds", "0", "--grid", "bogus=1,2", "--out", T / "sw")
case("ship run->agent where run is agent", "ship", agent, T / "agent2")
case("learning-curve of a non-agent", "learning-curve", T)
case("convert-agent on a normal agent", "convert-agent", agent, "--trust-pickle", watch=agent)

shutil.rmtree(T, ignore_errors=True)
print(
    f"{sum(COUNTS[k] for k in ('refused', 'ran', 'hang', 'traceback'))} inputs: {COUNTS['refused']} refused by name "
    f"(exit 2), {COUNTS['ran']} ran (exit 0), {COUNTS['hang']} hung, {COUNTS['traceback']} ended otherwise; "
    f"{COUNTS['changed']} changed a watched folder"
)
