"""`cspr sweep`: seeds and grids of `cspr train` runs, scheduled by Ray, summarised with rliable.

Reads like the method: check every argument and build every trial's config before anything
starts; write the sweep's spec; give each unfinished trial to Ray as a task that runs
`train()` (the code path of `cspr train`) in its own run folder, resuming it where a
checkpoint exists; then aggregate every grid point over its seeds with rliable (mean, IQM and
95% stratified bootstrap CIs over seeds, stratified by validation plant).

Sweep folder (--out):
    sweep_spec.json           the config's text, the grid, the seeds and --timesteps: a rerun
                              into the same folder must give the same config, grid and steps
    configs/<point>_s<seed>.yaml   each trial's config (the grid's values and the seed written in)
    <point>/seed<seed>/       each trial: a `cspr train` run folder (`cspr ship` takes it), and
                              train.log, what the trial printed
    sweep.md, sweep.csv, sweep.json, sweep_curves.png   the aggregate
A killed driver (or worker) loses at most each trial's steps since its last checkpoint: the
same command again resumes unfinished trials and skips finished ones. On a Ray cluster the
sweep folder must be on storage every node shares; a trial that cannot see it fails, naming it.

This module is the driver (the folder and address checks, the trials and their locks, Ray);
the arguments and the trials' configs are sweep_grid.py's, the aggregate sweep_stats.py's.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import pathlib
import re
import signal
import socket
import time

from cspr_gym.core.atomic import atomic_json, atomic_write
from cspr_gym.core.files import read_json
from cspr_gym.core.outputs import holder_of, owner_of
from cspr_gym.training.config import load_config
from cspr_gym.training.sweep_grid import (  # noqa: F401  (the arguments: their own module)
    MAX_SEED,
    MAX_TRIALS,
    SweepError,
    parse_grid,
    parse_seeds,
    plan,
    resolve_key,
)
from cspr_gym.training.sweep_stats import METRICS, aggregate, interval_estimates, trial_scores, trial_state  # noqa: F401
from cspr_gym.workers import usable_cores

SPEC = "sweep_spec.json"
ADDRESS_TIMEOUT_S = 5.0  # for the Ray head to answer --address
RAY_INIT_TIMEOUT_S = 120.0  # for ray.init to join (or start) a cluster
TRIAL_FILES = (".lock", "train.log")  # what a trial's folder holds before its run starts
TOKEN = ".sweep"  # written by the driver; a trial that cannot read it is on a node that cannot see the folder
LOCK_WAIT_S = 120.0  # how long a trial waits for an earlier worker of the same trial to let go of its folder

def check_address(address: str | None) -> None:
    """Refuse an address nothing answers at, naming it, before Ray waits on it."""
    if address is None or address == "auto":
        return
    m = re.fullmatch(r"(?:ray://)?\[?([A-Za-z0-9._:-]+?)\]?:(\d{1,5})", address)
    if not m or not 0 < int(m.group(2)) < 65536:
        raise SweepError(f"--address must be HOST:PORT, ray://HOST:PORT or auto; got {address!r}")
    host, port = m.group(1), int(m.group(2))
    try:
        with socket.create_connection((host, port), timeout=ADDRESS_TIMEOUT_S) as conn:
            # Ray's head (its GCS, or the Ray Client server) speaks gRPC, so HTTP/2: sent HTTP/2's
            # connection preface and an empty SETTINGS frame, it answers with a SETTINGS frame
            conn.settimeout(ADDRESS_TIMEOUT_S)
            conn.sendall(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00")
            head = b""
            while len(head) < 9:
                chunk = conn.recv(9 - len(head))
                if not chunk:
                    break
                head += chunk
    except OSError as e:
        raise SweepError(f"--address {address!r}: no Ray cluster answers at {host}:{port} ({e}); start one with "
                         "`ray start --head` there, or leave --address out for a local Ray") from None
    if len(head) < 9 or head[3] != 0x04:
        raise SweepError(f"--address {address!r}: something listens at {host}:{port}, but it is not a Ray head (it "
                         f"does not answer as a gRPC server; it sent {head[:16]!r}); give the address "
                         "`ray start --head` printed, or leave --address out for a local Ray")


def check_sweep_folder(folder: pathlib.Path) -> None:
    """A sweep writes only into a new or empty folder or into a sweep's own (it holds SPEC, which
    _check_spec then reads); never into a run, an agent, a folder inside a run, or a folder of other files."""
    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        raise SweepError(f"--out {str(folder)!r} is a file or a link; give a folder for the sweep")
    inside = folder if folder.is_dir() and owner_of(folder) else holder_of(folder)
    if inside is not None:
        what = owner_of(inside)
        raise SweepError(f"--out {str(folder)!r} {'is' if inside == folder else 'lies inside'} {what}'s folder "
                         f"{str(inside)!r}; a sweep writes only into a folder of its own: give another --out")
    if folder.is_dir() and any(folder.iterdir()) and not (folder / SPEC).is_file():
        entries = sorted(p.name for p in folder.iterdir())
        raise SweepError(f"--out {str(folder)!r} is a folder of other files ({', '.join(entries[:5])}"
                         f"{', ...' if len(entries) > 5 else ''}), not a sweep's; give a new folder")


# ---------------------------------------------------------------------------- trials


@contextlib.contextmanager
def _trial_lock(trial_dir: pathlib.Path):
    """One worker per trial folder: a worker of an earlier driver that is still dying holds it."""
    trial_dir.mkdir(parents=True, exist_ok=True)
    with open(trial_dir / TRIAL_FILES[0], "a+") as f:
        deadline = time.time() + LOCK_WAIT_S
        while True:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.time() > deadline:
                    raise SweepError(f"trial folder {str(trial_dir)!r} is still in use by another process after "
                                     f"{LOCK_WAIT_S:.0f} s") from None
                time.sleep(1.0)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def run_trial(trial: dict, token: str) -> dict:
    """One trial, in a Ray worker: `train()` into its folder, resumed where it has a run; what it
    prints goes to train.log there. Returns its state afterwards."""
    if not pathlib.Path(token).is_file():
        raise SweepError(f"trial {trial['dir']!r}: the sweep folder is not visible on node {socket.gethostname()}; "
                         "on a cluster --out must be on storage every node shares")
    from cspr_gym.training.train import train

    d = pathlib.Path(trial["dir"])
    with _trial_lock(d):
        state = trial_state(d)
        if state["status"] == "finished":
            return state
        with open(d / TRIAL_FILES[1], "a") as log, contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            print(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} on {socket.gethostname()} pid {os.getpid()}: "
                  f"{state['status']} trial at step {state['num_timesteps']}", flush=True)
            threads = trial.get("cpus")  # vec_env: batched steps on the CPUs Ray gave the trial, not on every core
            if state["status"] == "resumable":
                train(trial["config"], timesteps=trial["timesteps"], resume=str(d), progress_bar=False,
                      env_threads=threads)
            else:
                train(trial["config"], timesteps=trial["timesteps"], out=str(d), progress_bar=False,
                      own_files=TRIAL_FILES, env_threads=threads)
        return trial_state(d)


def _old_spec(folder: pathlib.Path) -> dict | None:
    """The sweep.json of a sweep already in folder (checked), or None."""
    path = folder / SPEC
    if not path.is_file():
        return None
    old = read_json(path, "sweep spec")
    if not isinstance(old, dict) or not all(k in old for k in ("config_text", "grid", "timesteps", "seeds")) \
            or not isinstance(old["seeds"], list):
        raise SweepError(f"sweep spec {str(path)!r} is not a sweep's record (it lacks config_text, grid, timesteps "
                         "or seeds)")
    return old


def _check_spec(folder: pathlib.Path, config: str, grid: list, timesteps: int | None) -> None:
    """A sweep continued in its folder keeps its config, grid and step count (checked before writing)."""
    old = _old_spec(folder)
    if old is None:
        return
    spec = {"config_text": pathlib.Path(config).read_text(), "grid": {k: v for k, _, v in grid},
            "timesteps": timesteps}
    for key, what in (("config_text", "config"), ("grid", "--grid"), ("timesteps", "--timesteps")):
        if old[key] != json.loads(json.dumps(spec[key])):
            raise SweepError(f"--out {str(folder)!r} holds a sweep with another {what} "
                             f"({json.dumps(old[key])[:200]}); rerun it with the same {what}; or another --out")


def _write_spec(folder: pathlib.Path, config: str, seeds: list[int], grid: list, timesteps: int | None) -> None:
    text = pathlib.Path(config).read_text()
    spec = {"config": config, "config_text": text, "grid": {k: v for k, _, v in grid}, "timesteps": timesteps}
    _check_spec(folder, config, grid, timesteps)
    old = _old_spec(folder)
    spec["seeds"] = sorted(set(old["seeds"]) | set(seeds)) if old else sorted(seeds)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_json(spec, folder / SPEC)
    atomic_write(str(folder / TOKEN), lambda f: f.write("cspr sweep\n"))


def sweep(config: str, seeds: list[int], grid_items: list[str] | None = None, address: str | None = None,
          cpus_per_trial: int = 1, out: str | None = None, timesteps: int | None = None,
          num_cpus: int | None = None, reps: int = 2000) -> pathlib.Path:
    """Run (or continue) a sweep; returns its folder, with the aggregate written there."""
    from cspr_gym.core.errors import check_int

    if isinstance(seeds, str):
        seeds = parse_seeds(seeds)
    check_int("--cpus-per-trial", cpus_per_trial, low=1)
    if timesteps is not None:
        check_int("--timesteps", timesteps, low=1)
    if num_cpus is not None:
        check_int("num_cpus", num_cpus, low=1)
    cfg = load_config(config)
    grid = parse_grid(grid_items, cfg["env_id"])
    folder = pathlib.Path(out) if out else pathlib.Path("sweeps") / pathlib.Path(config).stem
    check_sweep_folder(folder)
    check_address(address)
    n_points = math.prod(len(g[2]) for g in grid)
    if n_points * len(seeds) > MAX_TRIALS:
        raise SweepError(f"--grid and --seeds make {n_points:,} grid points x {len(seeds)} seeds = "
                         f"{n_points * len(seeds):,} trials; a sweep takes at most {MAX_TRIALS}")
    trials = plan(config, seeds, grid, timesteps, folder)
    _check_spec(folder, config, grid, timesteps)
    pending = [t for t in trials if trial_state(t["dir"])["status"] != "finished"]
    ray = _connect_ray(address, cpus_per_trial, num_cpus) if pending else None  # before anything is written
    try:
        _write_spec(folder, config, seeds, grid, timesteps)
        for t in trials:
            atomic_write(t["config"], lambda f, t=t: f.write(t["text"]))
    except BaseException:
        if ray is not None:
            ray.shutdown()
        raise
    print(f"sweep {folder}: {len(trials)} trials ({len(trials) - len(pending)} finished before), "
          f"{len(pending)} to run", flush=True)
    failed = []
    if pending:
        failed = _run_on_ray(ray, pending, folder, cpus_per_trial)
    aggregate(folder, trials, reps=reps)
    if failed:
        raise SweepError(f"{len(failed)} trial(s) failed: " + "; ".join(failed) + " (rerun the same command to "
                         "continue them)")
    return folder


def _connect_ray(address: str | None, cpus_per_trial: int, num_cpus: int | None):
    """Ray, joined (or started: "local", a Ray of this sweep's own, even where `ray start` left a
    cluster running here) within RAY_INIT_TIMEOUT_S, with room for one trial at least."""
    try:
        import ray
    except ImportError:
        raise SweepError('cspr sweep needs Ray: pip install "cspr_gym[sweep]"') from None

    def _late(signum, frame):
        raise TimeoutError

    # ray.init sets signal handlers, so it runs in the main thread; a timer's signal bounds it
    previous = signal.signal(signal.SIGALRM, _late)
    signal.setitimer(signal.ITIMER_REAL, RAY_INIT_TIMEOUT_S)
    try:
        ray.init(address=address or "local", num_cpus=None if address else (num_cpus or usable_cores()),
                 include_dashboard=False, log_to_driver=False, configure_logging=False)
    except TimeoutError:
        with contextlib.suppress(Exception):
            ray.shutdown()
        raise SweepError(f"--address {address!r}: Ray did not connect within {RAY_INIT_TIMEOUT_S:g} s; check that "
                         "a Ray head of the same Ray version runs there (nothing was written)") from None
    except Exception as e:  # noqa: BLE001 (reported by name)
        raise SweepError(f"--address {address!r}: cannot join a Ray cluster there: {type(e).__name__}: "
                         f"{str(e)[:300]}") from None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    cpus = ray.cluster_resources().get("CPU", 0)
    if cpus_per_trial > cpus:
        ray.shutdown()
        raise SweepError(f"--cpus-per-trial {cpus_per_trial}: the Ray cluster has {cpus:g} CPUs, so no trial could "
                         "start; give at most that")
    return ray


def _run_on_ray(ray, pending: list[dict], folder: pathlib.Path, cpus_per_trial: int) -> list[str]:
    """The trials as Ray tasks; a driver's Ctrl-C or SIGTERM asks each to save a checkpoint first."""
    # a worker lost with its node is run again, and resumes from the trial's checkpoint
    task = ray.remote(run_trial).options(num_cpus=cpus_per_trial, max_retries=3, retry_exceptions=False)
    token = str((folder / TOKEN).resolve())
    refs = {task.remote({**t, "config": str(pathlib.Path(t["config"]).resolve()), "cpus": int(cpus_per_trial),
                         "dir": str(pathlib.Path(t["dir"]).resolve())}, token): t for t in pending}
    failed = []

    def _stop(signum, frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        waiting = list(refs)
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            t = refs[done[0]]
            try:
                state = ray.get(done[0])
                print(f"trial {t['point']} seed {t['seed']}: {state['status']} at step {state['num_timesteps']} "
                      f"({state['wall_time_s']:.0f} s)", flush=True)
            except Exception as e:  # one trial's failure does not stop the others
                failed.append(f"{t['point']} seed {t['seed']}: {type(e).__name__}: {str(e).splitlines()[-1][:300]}")
                print(f"trial {t['point']} seed {t['seed']} failed (see {t['dir']}/train.log)", flush=True)
    except KeyboardInterrupt:
        print("stopping: each running trial saves a checkpoint; the same command continues them", flush=True)
        for ref in refs:
            ray.cancel(ref, force=False)  # KeyboardInterrupt in the trial: train() saves and returns
        with contextlib.suppress(Exception):
            ray.wait(list(refs), num_returns=len(refs), timeout=120)
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        ray.shutdown()
    return failed
