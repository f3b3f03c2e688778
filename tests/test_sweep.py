"""`cspr sweep`: arguments refused by name, trials that are `cspr train` runs, a driver killed and
restarted that loses nothing, and aggregates checked against a computation by hand."""

import csv
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import TINY
from scipy import stats

from cspr_gym.training import sweep as sw

ENV = "cspr_gym/Ellipse-v0"


def test_seeds():
    assert sw.parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert sw.parse_seeds("3") == [3]
    assert sw.parse_seeds("0-2,7") == [0, 1, 2, 7]
    for bad, match in (("", "--seeds must be"), ("4-1", "is empty"), ("a", "'a' is not a seed"),
                       ("-1", "is not a seed"), ("0,0", "more than once"), ("1.5", "is not a seed")):
        with pytest.raises(sw.SweepError, match=match):
            sw.parse_seeds(bad)


def test_grid_keys_resolve_to_their_block_and_bad_ones_are_refused_by_name():
    grid = sw.parse_grid(["learning_rate=1e-4,3e-4", "w_slack=1,5", "cspr.eval_freq=100",
                          "policy_kwargs.log_std_init=-1,-2", "n_epochs=5,10"], ENV)
    assert [(k, p, v) for k, p, v in grid] == [
        ("learning_rate", (ENV, "learning_rate"), [1e-4, 3e-4]), ("w_slack", (ENV, "env_kwargs", "w_slack"), [1, 5]),
        ("cspr.eval_freq", ("cspr", "eval_freq"), [100]),
        ("policy_kwargs.log_std_init", (ENV, "policy_kwargs", "log_std_init"), [-1, -2]),
        ("n_epochs", (ENV, "n_epochs"), [5, 10])]
    for bad, match in ((["lerning_rate=1"], "'lerning_rate' is not a config key"),
                       (["learning_rate="], "is empty"), (["learning_rate=1,,2"], "empty value"),
                       (["seed=1,2"], "--seeds"), (["gamma"], "KEY=V1,V2"), (["gamma=0.9,0.9"], "more than once"),
                       (["gamma=0.9", "gamma=0.99"], "given twice"), (["cspr.nothing=1"], "not a config key")):
        with pytest.raises(sw.SweepError, match=match):
            sw.parse_grid(bad, ENV)


def test_bad_values_and_addresses_are_refused_before_anything_is_written(tmp_path):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out = tmp_path / "sweep"
    with pytest.raises(sw.SweepError, match="learning_rate=-1.*learning_rate must be in"):
        sw.sweep(str(cfg), "0", ["learning_rate=3e-4,-1"], out=str(out))
    with pytest.raises(sw.SweepError, match="w_slack=-2.*w_slack"):
        sw.sweep(str(cfg), "0", ["env_kwargs.w_slack=-2"], out=str(out))
    with pytest.raises(sw.SweepError, match=r"--address '127.0.0.1:9': no Ray cluster answers"):
        sw.sweep(str(cfg), "0", None, address="127.0.0.1:9", out=str(out))
    with pytest.raises(sw.SweepError, match="--address must be HOST:PORT"):
        sw.sweep(str(cfg), "0", None, address="nowhere", out=str(out))
    with pytest.raises(ValueError, match="--cpus-per-trial must be a whole number >= 1; got 0"):
        sw.sweep(str(cfg), "0", None, cpus_per_trial=0, out=str(out))
    assert not out.exists()
    # and through the CLI: exit 2 with the message
    r = subprocess.run([sys.executable, "-m", "cspr_gym.cli", "sweep", str(cfg), "--seeds", "2-1",
                        "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 2 and "--seeds '2-1': the range '2-1' is empty" in r.stderr


def test_policy_kwargs_grid_is_written_into_the_config_string(tmp_path):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    grid = sw.parse_grid(["policy_kwargs.log_std_init=-0.5"], ENV)
    trials = sw.plan(str(cfg), [0, 1], grid, None, tmp_path / "s")
    from cspr_gym.training.config import load_config

    for t, seed in zip(trials, (0, 1)):
        p = tmp_path / f"t{seed}.yaml"
        p.write_text(t["text"])
        c = load_config(p)
        assert c["zoo"]["policy_kwargs"] == {"log_std_init": -0.5, "net_arch": {"pi": [16], "vf": [16]}}
        assert c["cspr"]["seed"] == seed and c["zoo"]["n_steps"] == 256


def test_aggregate_iqm_and_mean_agree_with_a_computation_by_hand():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, 4))
    est = sw.interval_estimates({"a": x}, reps=500)["a"]
    assert est[0] == pytest.approx(x.mean())
    assert est[1] == pytest.approx(stats.trim_mean(x.ravel(), 0.25))  # IQM: the middle half of all scores
    assert est[2][0] < est[0] < est[2][1] and est[3][0] < est[1] < est[3][1]


def _session(sid: int) -> list[int]:
    """The live processes of session sid (a process started with start_new_session leads its own):
    the driver, and what it started that did not leave the session (Ray's workers keep it)."""
    pids = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue  # gone while we looked
        if int(fields[3]) == sid and fields[0] != "Z":
            pids.append(int(stat.parent.name))
    return pids


def _kill_session(sid: int) -> int:
    pids = _session(sid)
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return len(pids)


def test_a_trial_folder_in_use_by_another_process_is_waited_for_then_refused(tmp_path, monkeypatch):
    """A worker of a killed driver that is still dying holds its trial's lock: a new one waits for
    it, and names the folder when the wait runs out."""
    d = tmp_path / "trial"
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, pathlib, sys, time; d = pathlib.Path(sys.argv[1]); d.mkdir(); f = open(d / '.lock', 'a+');"
        " fcntl.flock(f, fcntl.LOCK_EX); print('held', flush=True); time.sleep(float(sys.argv[2]));"
        " (d / 'letting go').touch()"),  # then exits, and its lock goes with it
        str(d), "5"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        monkeypatch.setattr(sw, "LOCK_WAIT_S", 0.5)
        t0 = time.time()
        with pytest.raises(sw.SweepError, match=f"trial folder '{d}' is still in use by another process after"):
            with sw._trial_lock(d):
                pass
        assert time.time() - t0 >= 0.5
        monkeypatch.setattr(sw, "LOCK_WAIT_S", 30.0)
        with sw._trial_lock(d):  # the holder lets go after 5 s; the wait ends then, well inside 30 s
            assert (d / "letting go").is_file()
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc"), reason="finds the driver's processes in /proc (Linux)")
def test_sweep_on_a_local_ray_with_the_driver_killed_and_restarted(tmp_path):
    """2 seeds x 2 grid values of a tiny config on a local Ray. The driver and all it started are
    SIGKILLed once a trial has a checkpoint and before it finishes; the same command then resumes
    every unfinished trial (each one's evaluations from step 0 kept), and a third run trains nothing."""
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY.replace("checkpoint_freq: 512", "checkpoint_freq: 512\n  vec_env: batched")
                   .replace("n_envs: 1", "n_envs: 2"))  # 2 envs, which on 2 cores would get 2 threads
    out = tmp_path / "sweep"
    argv = [sys.executable, "-m", "cspr_gym.cli", "sweep", str(cfg), "--seeds", "0-1", "--grid",
            "learning_rate=3e-4,1e-3", "--timesteps", "2048", "--out", str(out)]
    env = dict(os.environ, RAY_DEDUP_LOGS="0")
    driver = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              start_new_session=True, env=env, cwd=tmp_path)
    deadline = time.time() + 300
    killed_at = None
    while time.time() < deadline and driver.poll() is None:
        for trial in out.glob("p*/seed*"):
            state = trial / "checkpoint" / "state.json"
            if state.is_file() and json.loads(state.read_text())["num_timesteps"] < 2048:
                killed_at = trial
                break
        if killed_at:
            # the command and all it started, at once: Ray's workers outlive a driver killed alone by
            # seconds (1.8-3.5 s measured), in which a tiny trial can finish and leave nothing to resume
            assert _kill_session(driver.pid) >= 3  # the driver, Ray's raylet, a trial's worker at least
            break
        time.sleep(0.2)
    driver.wait(timeout=60)
    assert killed_at is not None, driver.stdout.read()
    deadline = time.time() + 30
    while _session(driver.pid) and time.time() < deadline:
        time.sleep(0.2)
    assert not _session(driver.pid), _session(driver.pid)
    steps_before = json.loads((killed_at / "checkpoint" / "state.json").read_text())["num_timesteps"]
    assert sw.trial_state(killed_at)["status"] == "resumable"

    r = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 trials" in r.stdout
    for trial in out.glob("p*/seed*"):
        assert sw.trial_state(trial)["status"] == "finished", trial
        rec = np.load(trial / "eval" / "evaluations.npz")
        assert set(range(512, 2049, 512)) <= set(rec["timesteps"].tolist()), (  # the whole history
            trial, rec["timesteps"].tolist(), (trial / "train.log").read_text()[-4000:])
        meta = json.loads((trial / "agent.json").read_text())
        assert meta["num_timesteps"] == 2048
        assert meta["vec_env_threads"] == 1  # the one CPU Ray gave the trial (--cpus-per-trial 1), not every core
    log = (killed_at / "train.log").read_text()
    assert "resumable trial at step" in log and f"resuming {killed_at} at step {steps_before}" in log
    assert np.load(killed_at / "eval" / "evaluations.npz")["segment"].max() >= 1
    seeds = {json.loads((t / "agent.json").read_text())["seed"] for t in out.glob("p0*/seed*")}
    assert seeds == {0, 1}
    # the aggregate: a row per trial; per grid point the rliable estimates over 2 seeds
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert len(rows) == 4 and {r["status"] for r in rows} == {"finished"}
    rec = json.loads((out / "sweep.json").read_text())
    assert len(rec["points"]) == 2
    for name, p in rec["points"].items():
        finals = [float(r["final_ratio"]) for r in rows if r["point"] == name]
        assert p["final_ratio"]["runs"] == 2 and p["final_ratio"]["mean"] == pytest.approx(np.mean(finals), rel=1e-4)
        lo, hi = p["final_reward"]["iqm_ci95"]
        assert lo <= p["final_reward"]["iqm"] <= hi
    assert "| grid point | seeds |" in (out / "sweep.md").read_text()
    assert (out / "sweep_curves.png").stat().st_size > 10_000
    # the same command once more trains nothing
    mtimes = {t: (t / "model.zip").stat().st_mtime for t in out.glob("p*/seed*")}
    r = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0 and "4 trials (4 finished before), 0 to run" in r.stdout, r.stdout + r.stderr
    assert mtimes == {t: (t / "model.zip").stat().st_mtime for t in out.glob("p*/seed*")}
    # a trial folder is a run folder: cspr ship takes it
    from cspr_gym.training.agents import load_agent, ship_agent

    load_agent(ship_agent(killed_at, tmp_path / "agent"))
    # another grid into the same folder is refused
    with pytest.raises(sw.SweepError, match="holds a sweep with another --grid"):
        sw.sweep(str(cfg), "0-1", ["learning_rate=1e-4"], out=str(out), timesteps=2048)
