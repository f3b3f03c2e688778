"""`cspr learn-ilc`: learn an ILC table across trials on training plants (cspr_gym.control.ilc).

Each iteration runs the current table (on the tuned task-space PI) on a batch of training
plants drawn afresh, averages the cable-length errors of the batch step by step (the waveform
common to the plants), and updates the table by the chosen law. Every `validate_every`
iterations the table is scored on a few validation plants (never used to update it), so the
printed curve is the learning curve a robotics reader asks for: RMS against trials of the
robot. The table is written once, atomically, at the end (a run killed earlier leaves no file).

Laws: "p_type" (gain, lead, smoothing) and "norm_optimal" (the responses of `identify_plants`
training plants to a smooth random change of the table fit a 6x6 FIR model; its lifted
norm-optimal update with a robustness weight). Episodes run on `workers` processes.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np

from cspr_gym.control.controllers import default_gains, make_controller
from cspr_gym.control.ilc import FORMAT, NormOptimalLaw, fit_fir, p_type_update, save_table
from cspr_gym.core.errors import check_choice, check_int, check_range
from cspr_gym.core.outputs import check_output_file, json_with
from cspr_gym.envs.keywords import check_settable
from cspr_gym.envs.tracking import PLANT_SEED_SETS
from cspr_gym.workers import die_with_parent, usable_cores

LAWS = ("p_type", "norm_optimal")
MAX_EPISODES = 5000
MAX_ILC_WORKERS = 64  # processes of one learner's episodes


@dataclass(frozen=True)
class IlcSettings:
    """How a table is learned (every field a `cspr learn-ilc` option)."""

    law: str = "p_type"
    iterations: int = 48  # x batch: 192 training episodes (docs/ilc.md: chosen on training plants)
    batch: int = 4
    gain: float = 0.25  # p_type: L; norm_optimal: the step of the minimiser taken
    lead: int = 3  # p_type: steps between a change of the table and the error it shows in
    smoothing: float = 6.0  # Q: sigma of the zero-phase Gaussian [steps] (3 diverges at 20 mm)
    weight: float = 0.1  # norm_optimal: robustness weight on |du|^2 (relative to the model's gain)
    taps: int = 40  # norm_optimal: FIR length [steps]
    identify_plants: int = 4  # norm_optimal: training plants whose responses identify the model
    # norm_optimal: RMS of the identifying change, a fraction of the action bound (small: the
    # response departs from linear by 12-17% at 0.2-0.5 mm and by 131% at 2 mm, docs/ilc/linearity.py)
    excitation: float = 0.02
    average: int = 0  # the table written: the mean of the last `average` iterations' tables (0: the last one)
    validation_plants: int = 4
    validate_every: int = 4
    seed: int = 0

    def __post_init__(self):
        check_choice("--law", self.law, LAWS)
        check_int("--iterations", self.iterations, low=1, high=1000)
        check_int("--batch", self.batch, low=1, high=64)
        check_range("--gain", self.gain, low=0.0, low_open=True, high=1.0 if self.law == "norm_optimal" else 2.0)
        check_int("--lead", self.lead, low=1, high=100)
        check_range("--smoothing", self.smoothing, low=0.0, high=100.0)
        check_range("--weight", self.weight, low=0.0, low_open=True, high=1e6)
        check_int("--taps", self.taps, low=1, high=200)
        check_int("--identify-plants", self.identify_plants, low=1, high=64)
        check_range("--excitation", self.excitation, low=0.0, low_open=True, high=1.0)
        check_int("--average", self.average, low=0, high=self.iterations)
        check_int("--validation-plants", self.validation_plants, low=0, high=100)
        check_int("--validate-every", self.validate_every, low=1, high=1000)
        check_int("--seed", self.seed, low=0)
        if self.episodes > MAX_EPISODES:
            raise ValueError(f"--iterations {self.iterations} x --batch {self.batch} make {self.episodes} training "
                             f"episodes; at most {MAX_EPISODES}")

    @property
    def episodes(self) -> int:
        """Training episodes (trials of the robot) the run takes, identification included."""
        return self.iterations * self.batch + (2 * self.identify_plants if self.law == "norm_optimal" else 0)


# ------------------------------------------------------------------ episodes, in worker processes

_WORKER: dict = {}


def _init_worker(env_id: str, env_kwargs: dict, gains: dict, parent: int | None = None) -> None:
    """A worker's env (parent: the learner's process id, for a worker process: it ends with it)."""
    if parent is not None:
        die_with_parent(parent)
    import cspr_gym  # noqa: F401

    env = gym.make(env_id, **env_kwargs).unwrapped
    _WORKER.update(env=env, gains=gains)


def _episode(task) -> dict:
    """One episode of the PI plus `table` on a plant: its cable-length errors and figures."""
    table, plant_seed, noise_seed = task
    env, gains = _WORKER["env"], _WORKER["gains"]
    ctrl = make_controller("ilc", env.control_context(), correction_m=table, **gains)
    obs, _ = env.reset(seed=noise_seed, options={"plant_seed": plant_seed})
    ctrl.reset()
    done, sq, n, slack, at_bound = False, 0.0, 0, 0.0, 0
    while not done:
        a = ctrl(obs)
        at_bound += int(np.sum(np.abs(a) >= 1.0 - 1e-9))
        obs, _, term, trunc, info = env.step(a.astype(np.float32))
        sq += info["position_error_mm"] ** 2
        n += 1
        slack += info["slack_time_s"]
        done = term or trunc
    ctrl.record_error(obs)
    return {"errors": ctrl.errors.copy(), "rms_position_mm": math.sqrt(sq / n), "slack_time_s": slack,
            "steps": n, "at_bound": at_bound / (6 * n), "terminated": bool(term)}


class _Runner:
    """Episodes on `workers` processes (1: in this process)."""

    def __init__(self, env_id, env_kwargs, gains, workers):
        self.args = (env_id, env_kwargs, gains)
        self.pool = None
        if workers > 1:
            import multiprocessing

            self.pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=_init_worker, initargs=(*self.args, os.getpid()))
        else:
            _init_worker(*self.args)

    def run(self, table, plants, noise_seeds) -> list[dict]:
        tasks = [(table, p, s) for p, s in zip(plants, noise_seeds)]
        return list(self.pool.map(_episode, tasks)) if self.pool else [_episode(t) for t in tasks]

    def close(self):
        if self.pool:
            self.pool.shutdown()


def _summary(runs: list[dict]) -> dict:
    return {"rms_position_mm": float(math.sqrt(np.mean([r["rms_position_mm"] ** 2 for r in runs]))),
            "slack_time_s": float(sum(r["slack_time_s"] for r in runs)),
            "at_bound": float(np.mean([r["at_bound"] for r in runs])),
            "terminated": int(sum(r["terminated"] for r in runs))}


def check_output(out: str | os.PathLike, force: bool) -> pathlib.Path:
    """The table's file: its folder must exist; an existing file is replaced only with --force and
    only if it is an ILC table (nothing else of the user's is overwritten)."""
    path = pathlib.Path(out)
    if path.suffix != ".json":
        raise ValueError(f"--out must name a .json file; got {str(out)!r}")
    if path.is_dir():
        raise IsADirectoryError(f"--out {str(out)!r} is a folder; give a file name")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"--out {str(out)!r}: folder {str(path.parent)!r} does not exist")
    if path.exists() or path.is_symlink():
        if not force:
            raise FileExistsError(f"--out {str(out)!r} exists; pass --force to replace an ILC table")
        if path.is_symlink() or not path.is_file() or not json_with(path, ("format",)) or \
                json.loads(path.read_text())["format"] != FORMAT:
            raise FileExistsError(f"--out {str(out)!r} exists and is not an ILC table; --force replaces only those")
    return check_output_file(path, "--out", own=lambda p: True, suffixes=(".json",))  # no run's or agent's file


def learn(env_id: str, env_kwargs: dict | None = None, settings: IlcSettings | None = None, out=None,
          force: bool = False, workers: int | None = None, log=print) -> dict:
    """Learn a table for the env `env_id` (keywords env_kwargs, its plant drawn from the training
    set); returns the record (settings, curve) and writes the table to `out` if given."""
    s = settings or IlcSettings()
    workers = min(usable_cores(), MAX_ILC_WORKERS) if workers is None else workers  # a pool starts one per task
    check_int("workers", workers, low=1, high=MAX_ILC_WORKERS)
    path = None if out is None else check_output(out, force)
    check_settable(env_kwargs or {}, "learn-ilc's env keywords (--set)")
    kwargs = dict(env_kwargs or {})
    for key in ("plant_seeds", "base_controller", "base_controller_kwargs", "trajectory_distribution"):
        if key in kwargs:
            raise ValueError(f"env keyword {key} cannot be set for learning an ILC table (it learns on training "
                             "plants, on the feedforward baseline, for one trajectory)")
    import cspr_gym  # noqa: F401

    env = gym.make(env_id, **kwargs).unwrapped
    ctx = env.control_context()
    gains = default_gains("task_pi", env.reference.trajectory.name)
    steps, bound = env.n_steps, ctx.action_scale_m
    rng = np.random.default_rng(s.seed)
    lo, hi = PLANT_SEED_SETS["train"]
    vlo, _ = PLANT_SEED_SETS["validation"]
    val_plants = list(range(vlo, vlo + s.validation_plants))
    log(f"{env_id}: learning an ILC table ({s.law}) over {steps} control steps, action bound "
        f"{1000 * bound:g} mm, on the task-space PI {gains}; {s.iterations} iterations x {s.batch} training "
        f"plants, validation plants {val_plants[0] if val_plants else '-'}..{val_plants[-1] if val_plants else '-'}")
    t0 = time.perf_counter()
    runner = _Runner(env_id, kwargs, gains, workers)
    table = learned = np.zeros((steps, 6))
    recent: list = []
    curve, episodes = [], 0
    try:
        law = None
        if s.law == "norm_optimal":
            # its own stream: the batches below are the same plants as for any other law of this seed
            law, episodes = _identify(runner, s, np.random.default_rng([s.seed, 1]), steps, bound, lo, hi, log)
        for it in range(s.iterations + 1):
            row = {"iteration": it, "training_episodes": episodes}
            if val_plants and (it % s.validate_every == 0 or it == s.iterations):
                v = _summary(runner.run(table, val_plants, [10_000 + i for i in range(len(val_plants))]))
                row["validation"] = v
            if it < s.iterations:
                plants = [int(p) for p in rng.integers(lo, hi, s.batch)]
                runs = runner.run(table, plants, [int(x) for x in rng.integers(0, 2**31, s.batch)])
                episodes += s.batch
                row["training"] = _summary(runs)
                mean_e = np.mean([r["errors"] for r in runs], axis=0)
                learned = (p_type_update(learned, mean_e, s.gain, s.lead, s.smoothing, bound) if law is None else
                           law.update(learned, mean_e, bound))
                recent = (recent + [learned])[-max(s.average, 1):]
                # the batches' plants differ: averaging the last tables averages their plant-own parts out
                table = learned if it + 1 < s.iterations or s.average < 2 else np.mean(recent, axis=0)
            row["table_at_bound"] = float(np.mean(np.abs(table) >= bound * (1 - 1e-9)))
            row["wall_time_s"] = time.perf_counter() - t0
            curve.append(row)
            log(_format_row(row))
    finally:
        runner.close()
    record = {"env_id": env_id, "env_kwargs": kwargs, "settings": asdict(s), "training_episodes": episodes,
              "validation_plants": val_plants, "curve": curve, "wall_time_s": time.perf_counter() - t0}
    if path is not None:
        save_table(path, table, ctx, gains, record)
        log(f"table written to {path}")
    env.close()
    return {**record, "table": table}


def _format_row(row: dict) -> str:
    parts = [f"iteration {row['iteration']:3d}", f"{row['training_episodes']:4d} training episodes"]
    if "training" in row:
        parts.append(f"batch RMS {row['training']['rms_position_mm']:.3f} mm")
    if "validation" in row:
        v = row["validation"]
        parts.append(f"validation RMS {v['rms_position_mm']:.3f} mm, slack {v['slack_time_s']:.3f} s")
    parts.append(f"table at bound {100 * row['table_at_bound']:.1f}%")
    return ", ".join(parts)


def _identify(runner, s: IlcSettings, rng, steps, bound, lo, hi, log):
    """The FIR model from the responses of training plants to a smooth random change of the table."""
    from cspr_gym.control.ilc import _smooth

    plants = [int(p) for p in rng.integers(lo, hi, s.identify_plants)]
    noise = [int(x) for x in rng.integers(0, 2**31, s.identify_plants)]
    zero = np.zeros((steps, 6))
    base = runner.run(zero, plants, noise)
    du = []
    for _ in plants:
        d = _smooth(rng.normal(size=(steps, 6)), max(s.smoothing, 1.0))
        du.append(np.clip(d * (s.excitation * bound / d.std()), -bound, bound))
    moved = [runner.run(d, [p], [n])[0] for d, p, n in zip(du, plants, noise)]
    de = [m["errors"] - b["errors"] for m, b in zip(moved, base)]
    H = fit_fir(np.array(du), np.array(de), s.taps)
    pred = [np.vstack([np.zeros((1, 6)), _predict(H, d)]) for d in du]
    fit = 1 - sum(np.sum((p - e) ** 2) for p, e in zip(pred, de)) / sum(np.sum(e ** 2) for e in de)
    log(f"identified a {s.taps}-tap 6x6 FIR model on training plants {plants}: it explains {100 * fit:.1f}% of "
        f"the error's response to the change (DC gain diagonal {np.round(np.diag(H.sum(0)), 3).tolist()})")
    return NormOptimalLaw(H, steps, s.weight, s.gain, s.smoothing), 2 * len(plants)


def _predict(H: np.ndarray, du: np.ndarray) -> np.ndarray:
    """The FIR's response at error steps 1..steps to table changes du (steps, 6)."""
    out = np.zeros_like(du)
    for i in range(len(H)):
        out[i:] += du[:len(du) - i] @ H[i].T
    return out
