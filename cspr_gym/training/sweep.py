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
"""

from __future__ import annotations

import contextlib
import copy
import csv
import fcntl
import io
import itertools
import json
import math
import os
import pathlib
import re
import signal
import socket
import tempfile
import time
import warnings

import numpy as np
import yaml

from cspr_gym.core.atomic import atomic_json, atomic_write
from cspr_gym.core.errors import short_repr
from cspr_gym.core.files import read_json
from cspr_gym.training.agent_files import MANIFEST
from cspr_gym.training.algorithms import LEARNER_KEYS
from cspr_gym.training.config import CSPR_KEYS, ZOO_KEYS, ConfigError, load_config, zoo_names
from cspr_gym.values import read_value

SPEC = "sweep_spec.json"
ADDRESS_TIMEOUT_S = 5.0  # for the Ray head to answer --address
RAY_INIT_TIMEOUT_S = 120.0  # for ray.init to join (or start) a cluster
TRIAL_FILES = (".lock", "train.log")  # what a trial's folder holds before its run starts
TOKEN = ".sweep"  # written by the driver; a trial that cannot read it is on a node that cannot see the folder
METRICS = (  # (column, heading, what it is)
    ("final_reward", "final reward", "the validation reward at the last evaluation"),
    ("best_reward", "best reward", "the best validation reward of the run"),
    ("final_ratio", "final RMS ratio", "the validation RMS position error at the last evaluation, as a ratio to the "
     "feedforward baseline's on the same plants and noise"),
    ("ratio_at_best", "RMS ratio at best", "that ratio for the best-reward model, the one `cspr ship` takes"),
)
LOCK_WAIT_S = 120.0  # how long a trial waits for an earlier worker of the same trial to let go of its folder


class SweepError(ValueError):
    """A sweep argument or trial that is refused or failed, named."""
    pass


# ---------------------------------------------------------------------------- arguments


MAX_TRIALS = 1000  # trials of one sweep (seeds x grid points), checked before any is planned
MAX_SEED = 2**32 - 1  # numpy's and SB3's seeds


def parse_seeds(text: str) -> list[int]:
    """'0-4' -> [0, 1, 2, 3, 4]; '0,3,7' and '0-2,5' too. Seeds are whole numbers >= 0, each once."""
    if not isinstance(text, str) or not text.strip():
        raise SweepError(f"--seeds must be a range like 0-4 or a list like 0,3,7; got {text!r}")
    seeds: list[int] = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise SweepError(f"--seeds {text!r}: {part!r} is not a seed (a whole number >= 0) or a range a-b")
        if len(m.group(1)) > 10 or len(m.group(2) or "") > 10:
            raise SweepError(f"--seeds {short_repr(text)}: {part.strip()[:40]!r} is past the largest seed {MAX_SEED}")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo:
            raise SweepError(f"--seeds {text!r}: the range {part.strip()!r} is empty (its end is below its start)")
        if hi > MAX_SEED:
            raise SweepError(f"--seeds {short_repr(text)}: {hi} is past the largest seed {MAX_SEED}")
        if len(seeds) + hi - lo + 1 > MAX_TRIALS:  # counted before the range is made
            raise SweepError(f"--seeds {short_repr(text)} names {len(seeds) + hi - lo + 1:,} seeds or more; a sweep "
                             f"takes at most {MAX_TRIALS} trials")
        seeds.extend(range(lo, hi + 1))
    if len(set(seeds)) != len(seeds):
        raise SweepError(f"--seeds {text!r} names a seed more than once")
    return seeds


def _split_values(text: str) -> list[str]:
    """Split 'a,[1, 2],b' at the commas outside brackets."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[({":
            depth += 1
        elif ch in "])}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    parts.append(cur)
    return [p.strip() for p in parts]


def _env_keywords() -> set[str]:
    from cspr_gym.envs.keywords import settable_keywords

    return settable_keywords()


def resolve_key(key: str, env_id: str) -> tuple[str, ...]:
    """A --grid key as a path into the config file: learner arguments and RL Zoo keys live in the env
    block, `cspr` keys in the cspr block, env keywords in env_kwargs, policy_kwargs.KEY inside
    policy_kwargs. A dotted path (cspr.eval_freq, env_kwargs.w_slack) says it outright."""
    env_kw = _env_keywords()
    parts = tuple(key.split("."))
    if parts[0] == env_id:  # an env id has no dot: "cspr_gym/Ellipse-v0.gamma" names the env block
        parts = parts[1:]
    if any(not p for p in parts) or not parts:
        raise SweepError(f"--grid key {key!r} is not a config key")
    head = parts[0]
    if head == "seed" or parts == ("cspr", "seed"):
        raise SweepError(f"--grid key {key!r}: seeds are given with --seeds")
    if len(parts) == 1:
        if head in (LEARNER_KEYS | ZOO_KEYS) - {"env_kwargs"}:
            return (env_id, head)
        if head in CSPR_KEYS:
            return ("cspr", head)
        if head in env_kw:
            return (env_id, "env_kwargs", head)
    elif len(parts) == 2:
        if head == "cspr" and parts[1] in CSPR_KEYS:
            return ("cspr", parts[1])
        if head == "env_kwargs" and parts[1] in env_kw:
            return (env_id, "env_kwargs", parts[1])
        if head in ("policy_kwargs", "normalize"):
            return (env_id, head, parts[1])
    allowed = sorted((LEARNER_KEYS | ZOO_KEYS | CSPR_KEYS | env_kw) - {"seed", "env_kwargs"})
    raise SweepError(f"--grid key {key!r} is not a config key; allowed: {allowed}, as KEY or with its block "
                     "(cspr.KEY, env_kwargs.KEY, policy_kwargs.KEY, normalize.KEY)")


def parse_grid(items: list[str] | None, env_id: str) -> list[tuple[str, tuple[str, ...], list]]:
    """--grid KEY=V1,V2 ... -> [(KEY, path, [values])]; each value a number, or YAML (true/false,
    null, [lists], words)."""
    grid, seen = [], set()
    for item in items or []:
        if not isinstance(item, str) or "=" not in item:
            raise SweepError(f"--grid expects KEY=V1,V2,...; got {item!r}")
        key, _, text = item.partition("=")
        key = key.strip()
        path = resolve_key(key, env_id)
        if path in seen:
            raise SweepError(f"--grid key {key!r} is given twice")
        seen.add(path)
        raw = _split_values(text)
        if not text.strip() or any(not r for r in raw):
            raise SweepError(f"--grid {item!r}: the grid of {key!r} is empty or has an empty value; give V1,V2,...")
        try:
            values = [read_value(r) for r in raw]
        except ValueError as e:
            raise SweepError(f"--grid {item!r}: cannot read a value: {e}") from None
        if len({json.dumps(v, sort_keys=True) for v in values}) != len(values):
            raise SweepError(f"--grid {item!r} names a value of {key!r} more than once")
        grid.append((key, path, values))
    return grid


def _zoo_string(value) -> str:
    """A dict as RL Zoo's Python-string form, e.g. dict(log_std_init=-1.0, net_arch=dict(pi=[64]))."""
    if isinstance(value, dict):
        return "dict(" + ", ".join(f"{k}={_zoo_string(v)}" for k, v in value.items()) + ")"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_zoo_string(v) for v in value) + "]"
    if isinstance(value, (bool, int, float, str)) or value is None:
        return repr(value)
    for name, cls in zoo_names().items():  # a torch class read from the config goes back by its name
        if value is cls:
            return name
    raise SweepError(f"cannot write {short_repr(value)} into a config string")


def _apply(data: dict, path: tuple[str, ...], value, cfg: dict) -> None:
    """Set the value at path in the raw YAML data (policy_kwargs and normalize are Python strings
    there: the parsed dict is changed and written back in that form)."""
    env_id = path[0]
    if len(path) == 3 and path[1] in ("policy_kwargs", "normalize"):
        current = cfg["zoo"].get(path[1])
        current = dict(current) if isinstance(current, dict) else {}
        current[path[2]] = value
        data[env_id][path[1]] = _zoo_string(current)
        return
    node = data
    for p in path[:-1]:
        if node.get(p) is None:
            node[p] = {}
        node = node[p]
    node[path[-1]] = value


def point_name(index: int, settings: dict) -> str:
    """A grid point's folder: its index and settings, e.g. p0-w_slack=5.0_learning_rate=0.0003."""
    if not settings:
        return "base"
    text = "_".join(f"{k.split('.')[-1]}={json.dumps(v)}" for k, v in settings.items())
    return f"p{index}-" + re.sub(r"[^A-Za-z0-9._=+-]", "", text)[:80]


def plan(config: str, seeds: list[int], grid: list, timesteps: int | None, folder: pathlib.Path) -> list[dict]:
    """Every trial: its grid point, settings, seed, config text and folder; each config checked by
    load_config (the env built once per point) before any trial starts."""
    cfg = load_config(config, check_env=True)
    data = yaml.safe_load(cfg["text"])
    points = []
    keys = [g[0] for g in grid]
    for i, combo in enumerate(itertools.product(*[g[2] for g in grid]) if grid else [()]):
        settings = dict(zip(keys, combo))
        point_data = copy.deepcopy(data)
        for (_, path, _), value in zip(grid, combo):
            _apply(point_data, path, value, cfg)
        points.append((point_name(i, settings), settings, point_data))
    trials = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, settings, point_data in points:
            for seed in seeds:
                trial_data = copy.deepcopy(point_data)
                trial_data.setdefault("cspr", {})
                trial_data["cspr"] = dict(trial_data["cspr"] or {}, seed=seed)
                head = (f"# made by cspr sweep from {config} (grid point {name}: "
                        f"{json.dumps(settings) if settings else 'no grid'}; seed {seed})\n")
                text = head + yaml.safe_dump(trial_data, sort_keys=False)
                trials.append({"point": name, "settings": settings, "seed": seed, "text": text,
                               "config": str(folder / "configs" / f"{name}_s{seed}.yaml"),
                               "dir": str(folder / name / f"seed{seed}"), "timesteps": timesteps})
            check = pathlib.Path(tmp) / "check.yaml"
            check.write_text(trials[-1]["text"])
            try:
                load_config(check, check_env=bool(settings))
            except ConfigError as e:
                where = ", ".join(f"{k}={v!r}" for k, v in settings.items())
                raise SweepError(f"--grid {where}: {str(e).replace(repr(str(check)), 'the trial config')}") from None
    return trials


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
    from cspr_gym.training.runs import is_run_folder

    if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
        raise SweepError(f"--out {str(folder)!r} is a file or a link; give a folder for the sweep")
    inside = next((p for p in [folder, *folder.parents] if is_run_folder(p) or (p / MANIFEST).is_file()), None)
    if inside is not None:
        what = "a training run" if is_run_folder(inside) else "an agent"
        raise SweepError(f"--out {str(folder)!r} {'is' if inside == folder else 'lies inside'} {what}'s folder "
                         f"{str(inside)!r}; a sweep writes only into a folder of its own: give another --out")
    if folder.is_dir() and any(folder.iterdir()) and not (folder / SPEC).is_file():
        entries = sorted(p.name for p in folder.iterdir())
        raise SweepError(f"--out {str(folder)!r} is a folder of other files ({', '.join(entries[:5])}"
                         f"{', ...' if len(entries) > 5 else ''}), not a sweep's; give a new folder")


# ---------------------------------------------------------------------------- trials


def trial_state(trial_dir: str | pathlib.Path) -> dict:
    """A trial's state on disk: finished (the whole run done, or stopped by its max_wall_time_s:
    a completed run), resumable (a run folder, not done) or new; with its steps and wall time."""
    d = pathlib.Path(trial_dir)
    state = {"status": "new", "num_timesteps": 0, "wall_time_s": 0.0}

    def record(name: str, keys: tuple) -> dict:
        doc = read_json(d / name, "trial record")
        if not isinstance(doc, dict) or not all(isinstance(doc.get(k), (int, float)) for k in keys):
            raise SweepError(f"trial record {str(d / name)!r} is damaged (it must hold {', '.join(keys)})")
        return doc

    if (d / "progress.json").is_file():
        p = record("progress.json", ("num_timesteps", "wall_time_s"))
        state.update(num_timesteps=int(p["num_timesteps"]), wall_time_s=float(p["wall_time_s"]))
    if (d / "config.yaml").is_file():
        state["status"] = "resumable"
    if (d / MANIFEST).is_file():
        m = record(MANIFEST, ("num_timesteps", "total_timesteps"))
        done = int(m["num_timesteps"]) >= int(m["total_timesteps"]) or m.get("stopped_by_wall_time_limit") is True
        if not m.get("interrupted") and done:
            state.update(status="finished", num_timesteps=int(m["num_timesteps"]),
                         wall_time_s=float(m.get("wall_time_s") or state["wall_time_s"]))
    return state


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
            if state["status"] == "resumable":
                train(trial["config"], timesteps=trial["timesteps"], resume=str(d), progress_bar=False)
            else:
                train(trial["config"], timesteps=trial["timesteps"], out=str(d), progress_bar=False,
                      own_files=TRIAL_FILES)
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
        ray.init(address=address or "local", num_cpus=None if address else (num_cpus or os.cpu_count()),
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
    refs = {task.remote({**t, "config": str(pathlib.Path(t["config"]).resolve()),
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


# ---------------------------------------------------------------------------- aggregate


def trial_scores(trial: dict) -> dict | None:
    """Per trial: the final and best validation reward and RMS ratio, per validation plant and
    pooled (None before its first evaluation)."""
    from cspr_gym.training.runs import read_evaluations

    d = pathlib.Path(trial["dir"])
    if not (d / "eval" / "evaluations.npz").is_file():
        return None
    rec = read_evaluations(d)
    steps = np.asarray(rec["timesteps"])
    # a resumed segment may evaluate a step again: the last evaluation of each step counts
    keep = np.array([i for i in range(len(steps)) if not np.any(steps[i + 1:] == steps[i])], int)
    results = np.asarray(rec["results"], float)[keep]
    ratios = np.asarray(rec["ratio_rms_position_episodes"], float)[keep]
    pooled = np.asarray(rec["ratio_rms_position"], float)[keep]
    means = results.mean(axis=1)
    best = int(np.argmax(means))
    state = trial_state(d)
    return {"steps": steps[keep], "wall_time_s": np.asarray(rec["wall_time_s"], float)[keep],
            "reward": results, "ratio": ratios, "pooled_ratio": pooled, "best": best, "state": state,
            "row": {"final_reward": float(means[-1]), "best_reward": float(means[best]),
                    "final_ratio": float(pooled[-1]), "ratio_at_best": float(pooled[best]),
                    "best_step": int(steps[keep][best]), "num_timesteps": state["num_timesteps"],
                    "wall_time_s": state["wall_time_s"], "status": state["status"]}}


def _scores_at(score: dict, key: str, i: int) -> np.ndarray:
    """One trial's evaluation i on each validation plant: "reward", or "ratio" (the pooled ratio
    where an older record lacks the per-plant one)."""
    if key == "reward":
        return score["reward"][i]
    per = score["ratio"][i]
    return per if np.all(np.isfinite(per)) else np.array([score["pooled_ratio"][i]])


def _per_plant(score: dict, metric: str) -> np.ndarray:
    """A trial's scores on each validation plant for a METRICS column."""
    i = -1 if metric.startswith("final") else score["best"]
    return _scores_at(score, "reward" if metric.endswith("reward") else "ratio", i)


def interval_estimates(matrices: dict[str, np.ndarray], reps: int, seed: int = 0):
    """rliable's mean and IQM with 95% stratified bootstrap CIs (runs resampled within each
    validation plant): {name: (mean, iqm, (mean_lo, mean_hi), (iqm_lo, iqm_hi))}."""
    from rliable import library as rly
    from rliable import metrics

    def func(x):
        return np.array([metrics.aggregate_mean(x), metrics.aggregate_iqm(x)])

    with warnings.catch_warnings():  # arch (under rliable) deprecates the RandomState rliable hands it
        warnings.simplefilter("ignore", FutureWarning)
        point, ci = rly.get_interval_estimates(matrices, func, reps=reps, random_state=np.random.RandomState(seed))
    return {k: (float(point[k][0]), float(point[k][1]), (float(ci[k][0][0]), float(ci[k][1][0])),
                (float(ci[k][0][1]), float(ci[k][1][1]))) for k in matrices}


def aggregate(folder: pathlib.Path, trials: list[dict], reps: int = 2000) -> dict:
    """sweep.csv (a row per trial), sweep.json and sweep.md (each grid point over its seeds), and
    sweep_curves.png (IQM learning curves with 95% CI bands)."""
    folder = pathlib.Path(folder)
    scores = {id(t): trial_scores(t) for t in trials}
    rows = []
    for t in trials:
        s = scores[id(t)]
        rows.append({"point": t["point"], "seed": t["seed"], "settings": json.dumps(t["settings"]),
                     **(s["row"] if s else {"status": trial_state(t["dir"])["status"]})})
    columns = ["point", "seed", "settings", "status", "num_timesteps", "wall_time_s", "best_step",
               *[m[0] for m in METRICS]]

    def write_csv(f):
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})

    atomic_write(str(folder / "sweep.csv"), write_csv)
    points: dict[str, dict] = {}
    for t in trials:
        p = points.setdefault(t["point"], {"settings": t["settings"], "trials": [], "seeds": []})
        if scores[id(t)] is not None:
            p["trials"].append(scores[id(t)])
            p["seeds"].append(t["seed"])
    summary = {}
    for metric, _, _ in METRICS:
        matrices = {}
        for name, p in points.items():
            per = [_per_plant(s, metric) for s in p["trials"]]
            if per and len({len(x) for x in per}) == 1:
                matrices[name] = np.stack(per)  # runs x validation plants
        est = interval_estimates(matrices, reps) if matrices else {}
        for name, (mean, iqm, mean_ci, iqm_ci) in est.items():
            summary.setdefault(name, {})[metric] = {"mean": mean, "iqm": iqm, "mean_ci95": list(mean_ci),
                                                    "iqm_ci95": list(iqm_ci), "runs": int(matrices[name].shape[0]),
                                                    "plants": int(matrices[name].shape[1])}
    record = {"folder": str(folder), "bootstrap": f"rliable stratified bootstrap, {reps} resamples, 95% percentile "
              "CIs; runs (seeds) resampled within each validation plant",
              "points": {n: {"settings": p["settings"], "seeds": p["seeds"], **summary.get(n, {})}
                         for n, p in points.items()},
              "trials": rows}
    atomic_json(record, folder / "sweep.json")
    atomic_write(str(folder / "sweep.md"), lambda f: f.write(_markdown(record)))
    _plot_curves(folder, points, reps=max(200, reps // 4))
    return record


def _markdown(record: dict) -> str:
    out = [f"# Sweep {record['folder']}", "", f"Aggregates over seeds: {record['bootstrap']}. IQM: the mean of the "
           "middle half of the (seed, plant) scores.", ""]
    out += [f"- {heading}: {what}" for _, heading, what in METRICS]
    out += ["",
           "| grid point | seeds | " + " | ".join(f"{w} (IQM [95% CI]; mean)" for _, w, _ in METRICS) + " |",
           "|---|---|" + "---|" * len(METRICS)]
    for name, p in record["points"].items():
        cells = []
        for metric, _, _ in METRICS:
            m = p.get(metric)
            cells.append(f"{m['iqm']:.4g} [{m['iqm_ci95'][0]:.4g}, {m['iqm_ci95'][1]:.4g}]; {m['mean']:.4g}"
                         if m else "-")
        seeds = ",".join(str(s) for s in p["seeds"]) or "-"
        out.append(f"| {name} | {seeds} | " + " | ".join(cells) + " |")
    out += ["", "| grid point | seed | status | steps | wall time (s) | best at step | "
            + " | ".join(w for _, w, _ in METRICS) + " |", "|---|---|---|---|---|---|" + "---|" * len(METRICS)]
    for r in record["trials"]:
        vals = [f"{r[m]:.4g}" if m in r else "-" for m, _, _ in METRICS]
        out.append(f"| {r['point']} | {r['seed']} | {r['status']} | {r.get('num_timesteps', 0)} | "
                   f"{r.get('wall_time_s', 0.0):.0f} | {r.get('best_step', '-')} | " + " | ".join(vals) + " |")
    return "\n".join(out) + "\n"


def _plot_curves(folder: pathlib.Path, points: dict, reps: int) -> None:
    """Validation reward and RMS ratio against steps: per grid point the IQM over seeds (and
    plants) with a 95% stratified bootstrap band, on the steps every seed evaluated."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    axes = fig.subplots(1, 2)
    drawn = False
    for name, p in points.items():
        if not p["trials"]:
            continue
        common = sorted(set.intersection(*[set(s["steps"].tolist()) for s in p["trials"]]))
        if not common:
            continue
        for ax, key in zip(axes, ("reward", "ratio")):
            mats = []
            for step in common:
                per = []
                for s in p["trials"]:
                    per.append(_scores_at(s, key, int(np.nonzero(s["steps"] == step)[0][-1])))
                if len({len(x) for x in per}) != 1:
                    break
                mats.append(np.stack(per))
            if len(mats) != len(common):
                continue
            est = interval_estimates({str(k): m for k, m in zip(common, mats)}, reps)
            iqm = np.array([est[str(k)][1] for k in common])
            lo = np.array([est[str(k)][3][0] for k in common])
            hi = np.array([est[str(k)][3][1] for k in common])
            line, = ax.plot(common, iqm, label=f"{name} ({len(p['trials'])} seeds)")
            ax.fill_between(common, lo, hi, color=line.get_color(), alpha=0.2)
            drawn = True
    if not drawn:
        return
    axes[0].set(xlabel="env steps", ylabel="validation reward (IQM, 95% CI)")
    axes[1].set(xlabel="env steps", ylabel="validation RMS ratio to feedforward (IQM, 95% CI)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write(str(folder / "sweep_curves.png"), lambda f: f.write(buf.getvalue()), binary=True)
