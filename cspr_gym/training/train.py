"""`cspr train`: Stable-Baselines3 PPO on the residual tracking env, resumable through any kill.

Reads like the method: validate the whole config; make the vectorised, normalised env; make PPO
from the config (or load it from the run's checkpoint); learn with a validation callback on
held-out plants, a checkpoint callback and a progress clock; on Ctrl-C or SIGTERM save a
resumable checkpoint; finally write the agent.

Run folder:
    config.yaml             the config, as given
    run.json                the seed of the run (a --seed override included), kept by every resume
    progress.json           steps and active wall time over every segment (rewritten each rollout)
    checkpoint/             state.json naming the newest complete model/normalisation pair
    eval/evaluations.npz    every validation evaluation of every segment (steps, segment, wall
                            time, rewards, lengths, RMS position error, its ratio to the
                            feedforward baseline's, pooled and per validation plant); a resumed
                            segment may evaluate a step again
    best/                   the best validation model of the whole run (an agent folder)
    tb/                     TensorBoard logs
    agent files             the last model (model.zip, vecnormalize.npz, agent.json)
A SIGKILL at any moment loses at most the steps since the last checkpoint; resuming continues
from it with the evaluations, the best model and the wall time of every earlier segment.
"""

from __future__ import annotations

import json
import os
import pathlib
import platform
import shutil
import signal
import time

import numpy as np

from cspr_gym.core.atomic import atomic_write
from cspr_gym.core.errors import check_int
from cspr_gym.training.agent_files import (
    AGENT_FILES,
    MANIFEST,
    NormStats,
    archive_settings,
    atomic_json,
    load_model,
    read_manifest,
    recover_folder,
    replace_folder,
    save_agent,
    save_model,
    staging_folder,
    write_manifest,
)
from cspr_gym.training.config import load_config

PROGRESS = "progress.json"
RUN = "run.json"  # what the command line gave the first segment (its seed), which config.yaml does not hold
EVALUATIONS = ("eval", "evaluations.npz")
MAX_TIMESTEPS = 10**10  # env steps of one run (about two months of this machine)
VALIDATION_NOISE_SEED = 10_000  # the validation episodes' seed offset: the same plants at every evaluation


def machine() -> str:
    """The machine a run was made on, for its record."""
    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, " \
           f"Python {platform.python_version()}"


def make_env(env_id: str, n_envs: int, env_kwargs: dict, seed: int, vec_env: str = "dummy",
             plant_seeds: str = "train"):
    """n_envs envs of env_id drawing plants from a seed set, vectorised by SB3."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from cspr_gym.envs.vector import ThreadedVecEnv

    kwargs = {**env_kwargs, "plant_seeds": plant_seeds}
    cls = {"subproc": SubprocVecEnv, "batched": ThreadedVecEnv}.get(vec_env, DummyVecEnv)
    # "cspr_gym:<id>" imports cspr_gym (registering the ids) in every worker process
    return make_vec_env(f"cspr_gym:{env_id}", n_envs=n_envs, seed=seed, env_kwargs=kwargs, vec_env_cls=cls)


def observation_space_for(zoo: dict):
    """The observation and action spaces of the env a config trains on."""
    import gymnasium as gym

    from cspr_gym.envs.tracking import observation_bound, observation_layout

    base = (zoo.get("env_kwargs") or {}).get("base_controller", "feedforward")
    bound = observation_bound(observation_layout(base))
    return gym.spaces.Box(-bound, bound, bound.shape, np.float32), gym.spaces.Box(-1.0, 1.0, (6,), np.float32)


# ---------------------------------------------------------------------------- run state


def ppo_kwargs(zoo: dict) -> dict:
    """The env block's PPO constructor arguments (what is not RL Zoo's own key)."""
    return {k: v for k, v in zoo.items() if k not in {"n_timesteps", "policy", "n_envs", "normalize", "env_kwargs"}}


def normalize_kwargs(zoo: dict) -> dict:
    """VecNormalize's keywords for the config's `normalize` (RL Zoo: true normalises both)."""
    norm = zoo.get("normalize", False)
    if isinstance(norm, dict):
        return norm
    return {"norm_obs": bool(norm), "norm_reward": bool(norm)}


class Clock:
    """Active wall time of a run: the earlier segments' plus this one's."""

    def __init__(self, before_s: float = 0.0):
        self.before_s = float(before_s)
        self.t0 = time.time()

    def __call__(self) -> float:
        return self.before_s + time.time() - self.t0


def save_checkpoint(model, vecnorm, folder: pathlib.Path, total_timesteps: int, wall_time_s: float) -> None:
    """Files named by step count, then state.json pointing at them: a kill at any moment leaves
    state.json naming a complete pair."""
    folder.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    save_model(model, folder / f"model_{steps}.zip")
    NormStats.of(vecnorm).save(folder / f"vecnormalize_{steps}.npz")
    atomic_json({"num_timesteps": steps, "total_timesteps": int(total_timesteps), "wall_time_s": wall_time_s,
                 "model": f"model_{steps}.zip", "vecnormalize": f"vecnormalize_{steps}.npz"}, folder / "state.json")
    for old in list(folder.glob("model_*.zip")) + list(folder.glob("vecnormalize_*.npz")):
        if not old.name.endswith(f"_{steps}{old.suffix}"):
            old.unlink(missing_ok=True)


def read_evaluations(run: pathlib.Path) -> dict:
    """Every validation evaluation of a run so far, as arrays ({} before the first)."""
    path = run.joinpath(*EVALUATIONS)
    if not path.is_file():
        return {}
    try:
        with np.load(path, allow_pickle=False) as d:
            record = {k: d[k] for k in d.files}
    except (OSError, ValueError) as e:
        raise ValueError(f"validation record {str(path)!r} is damaged: {e}") from None
    if "timesteps" not in record or "results" not in record:
        raise ValueError(f"validation record {str(path)!r} lacks timesteps or results")
    n = len(record["timesteps"])
    # a record of an older cspr_gym (or SB3's EvalCallback) lacks these: one segment, unknown values
    record.setdefault("segment", np.zeros(n, np.int64))
    for key in ("wall_time_s", "rms_position_mm", "ratio_rms_position"):
        record.setdefault(key, np.full(n, np.nan))
    record.setdefault("ratio_rms_position_episodes", np.full(np.shape(record["results"]), np.nan))
    return record


def write_learning_curve(run_dir: pathlib.Path, agent_dir: pathlib.Path) -> None:
    """The validation curve as learning_curve.csv: against steps and active wall time."""
    d = read_evaluations(pathlib.Path(run_dir))
    if not d:
        return
    rows = ["timesteps,segment,wall_time_s,validation_mean_reward,validation_std_reward,validation_rms_position_mm,"
            "validation_ratio_rms_position"]
    for i in range(len(d["timesteps"])):
        r = d["results"][i]
        rows.append(f"{int(d['timesteps'][i])},{int(d['segment'][i])},{float(d['wall_time_s'][i]):.1f},"
                    f"{float(np.mean(r)):.6g},"
                    f"{float(np.std(r)):.6g},{float(d['rms_position_mm'][i]):.6g},"
                    f"{float(d['ratio_rms_position'][i]):.6g}")
    atomic_write(str(pathlib.Path(agent_dir) / "learning_curve.csv"), lambda f: f.write("\n".join(rows) + "\n"))


def _callbacks(cfg, out: pathlib.Path, eval_env, total_timesteps: int, clock: Clock):
    """Validation on held-out plants (best model to out/best), checkpoints, the progress clock."""
    from cspr_gym.training.callbacks import Checkpoint, Progress, Validation

    every = cfg["cspr"]["checkpoint_freq"] // int(cfg["zoo"].get("n_envs", 1))
    return [Validation(cfg, out, eval_env, clock), Checkpoint(every, out / "checkpoint", total_timesteps, clock),
            Progress(out, clock)]


# ---------------------------------------------------------------------------- agents


def shipped_agent_dir(name: str) -> pathlib.Path:
    """agents/NAME as installed with the package (cspr_gym/data/agents)."""
    import importlib.resources

    return pathlib.Path(str(importlib.resources.files("cspr_gym") / "data" / "agents" / name))


def resolve_agent_dir(path: str | pathlib.Path) -> pathlib.Path:
    """An agent folder as given, or else the shipped one of that name (agents/NAME in the package)."""
    folder = pathlib.Path(path)
    if folder.is_dir() or folder.is_absolute() or folder.parts[:1] != ("agents",) or len(folder.parts) < 2:
        return folder
    shipped = shipped_agent_dir(str(pathlib.Path(*folder.parts[1:])))
    return shipped if shipped.is_dir() else folder


def load_agent(agent_dir: str | pathlib.Path):
    """(model, normalisation statistics, config, manifest) of an agent folder, its files checked
    against their SHA-256 and the model against the env it was trained for; nothing unpickled."""
    folder = resolve_agent_dir(agent_dir)
    meta = read_manifest(folder)
    cfg = load_config(folder / meta["config"])
    stats = NormStats.load(folder / meta["vecnormalize"])
    obs_space, act_space = observation_space_for(cfg["zoo"])
    data_space = _archived_shape(folder / meta["model"])
    if data_space is not None and tuple(data_space) != obs_space.shape:
        base = (cfg["zoo"].get("env_kwargs") or {}).get("base_controller", "feedforward")
        raise ValueError(f"agent {str(folder)!r} was trained for observations of shape {tuple(data_space)}; "
                         f"this cspr_gym's env on base {base!r} gives {obs_space.shape}")
    model = load_model(folder / meta["model"], obs_space, act_space, cfg["zoo"])
    if stats.obs_mean.shape != obs_space.shape:
        raise ValueError(f"agent {str(folder)!r}: its normalisation is for observations of shape "
                         f"{stats.obs_mean.shape}; the env gives {obs_space.shape}")
    return model, stats, cfg, meta


def deterministic_policy(model, stats: NormStats):
    """obs -> action as PPO acts when evaluated: the Gaussian's mean of the normalised
    observation, clipped to the action space."""
    def policy(obs):
        action, _ = model.predict(stats.normalize_obs(obs[None]), deterministic=True)
        return np.clip(action[0], -1.0, 1.0).astype(np.float32)
    return policy


def _archived_shape(path: pathlib.Path):
    """The observation shape recorded (as plain JSON) in SB3's archive, if it is there."""
    space = archive_settings(path).get("observation_space", {})
    shape = space.get("_shape") if isinstance(space, dict) else None
    return shape if isinstance(shape, list) else None


def _initial_agent(path: str, venv):
    """An agent to start from: its normalisation statistics around `venv` (still learning),
    a function that loads its weights and optimiser state into a model, and its training record."""
    folder = resolve_agent_dir(path)
    _, stats, init_cfg, meta = load_agent(folder)
    venv = stats.wrap(venv, training=True)

    def load_weights(model):
        try:
            model.set_parameters(str(folder / meta["model"]), exact_match=True, device="cpu")
        except Exception as e:
            raise ValueError(f"init_from {path!r}: its network does not match this config's policy_kwargs: "
                             f"{e}") from None

    record = {"agent": str(path), "env_id": init_cfg["env_id"], **{k: meta.get(k) for k in (
        "num_timesteps", "wall_time_s", "wall_time_to_this_model_s", "env_steps_per_s", "machine", "seed")}}
    if meta.get("init_from"):
        record["init_from"] = meta["init_from"]
    return venv, load_weights, record


# ---------------------------------------------------------------------------- training


def _resume_state(run: pathlib.Path, config_path: str | None, timesteps: int | None):
    """The run's config, its checkpoint state (None: killed before its first checkpoint, so it
    starts again from step 0) and the wall time of its earlier segments."""
    state_path = run / "checkpoint" / "state.json"
    if not (run / "config.yaml").is_file():
        raise FileNotFoundError(f"--resume {str(run)!r}: no run there (no config.yaml, no checkpoint/state.json "
                                "to resume from)")
    cfg = load_config(run / "config.yaml", check_env=True)
    if config_path is not None:
        if not pathlib.Path(config_path).is_file():
            raise FileNotFoundError(f"--resume {str(run)!r} with the config {config_path!r}, which does not exist; "
                                    f"pass the run's own ({str(run / 'config.yaml')!r}) or the same settings")
        given = load_config(config_path)
        if (given["env_id"], given["zoo"], given["cspr"]) != (cfg["env_id"], cfg["zoo"], cfg["cspr"]):
            raise ValueError(f"--resume {str(run)!r} continues with the run's own config.yaml, and {config_path!r} "
                             "differs from it: pass the run's config (or the same settings), or start a new run")
    state = json.loads(state_path.read_text()) if state_path.is_file() else None
    if state is not None and timesteps is not None and timesteps < state["num_timesteps"]:
        raise ValueError(f"--timesteps {timesteps} is below the {state['num_timesteps']} steps the run "
                         f"{str(run)!r} has done; give a total of at least that")
    before = float(state.get("wall_time_s", 0.0)) if state else 0.0
    if (run / PROGRESS).is_file():
        before = max(before, float(json.loads((run / PROGRESS).read_text()).get("wall_time_s", 0.0)))
    return cfg, state, before


def _set_up_run(config_path: str | None, timesteps: int | None, seed: int | None, out: str | None,
                resume: str | None):
    """The run's folder, config, checkpoint state, earlier wall time, seed and step total: a new
    run's folder made (config.yaml, run.json), or a resumed run's read and checked."""
    if seed is not None:
        check_int("--seed", seed, low=0, high=2**32 - 1)
    if timesteps is not None:
        check_int("--timesteps", timesteps, low=1, high=MAX_TIMESTEPS)
    if resume is not None:
        out_dir = pathlib.Path(resume)
        cfg, state, wall_before = _resume_state(out_dir, config_path, timesteps)
    else:
        cfg = load_config(config_path, check_env=True)
        state, wall_before = None, 0.0
    zoo, cs = cfg["zoo"], cfg["cspr"]
    if resume is not None and (out_dir / RUN).is_file():
        recorded = int(json.loads((out_dir / RUN).read_text())["seed"])  # a --seed of the first segment
        if seed is not None and seed != recorded:
            raise ValueError(f"--seed {seed}: the run {str(out_dir)!r} was started with seed {recorded}; a resumed "
                             "run keeps its seed (leave --seed out)")
        seed = recorded
    seed = int(cs["seed"] if seed is None else seed)
    total = int(zoo["n_timesteps"] if timesteps is None else timesteps)
    if state is not None and timesteps is None:
        total = int(state["total_timesteps"])
    if resume is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out_dir = pathlib.Path(out) if out else pathlib.Path("runs") / f"{cfg['env_id'].split('/')[-1]}_s{seed}_{stamp}"
        if out_dir.exists() and not out_dir.is_dir():
            raise FileExistsError(f"--out {str(out_dir)!r} is a file; give a folder for the run")
        if (out_dir / "config.yaml").exists() or is_run_folder(out_dir) or (out_dir / MANIFEST).exists():
            raise FileExistsError(f"--out {str(out_dir)!r} already holds a run (or an agent); continue a run with "
                                  f"--resume {str(out_dir)!r}, or give another --out")
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write(str(out_dir / "config.yaml"), lambda f: f.write(cfg["text"]))
        atomic_json({"seed": seed, "total_timesteps": total}, out_dir / RUN)
    else:
        print(f"resuming {out_dir} at step {state['num_timesteps'] if state else 0} of {total} "
              f"({wall_before:.1f} s of wall time before)", flush=True)
        recover_folder(out_dir / "best")  # a best/ whose replacement a kill cut short
        for orphan in [*out_dir.rglob(".tmp-*"), *out_dir.rglob(".staged-*")]:  # writes a kill cut short
            if orphan.is_file():
                orphan.unlink(missing_ok=True)
    return out_dir, cfg, state, wall_before, seed, total


def _build_model(cfg: dict, out_dir: pathlib.Path, state: dict | None, seed: int, init_from: str | None):
    """(model, training env, validation env): PPO from the checkpoint, from an agent, or new."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    zoo, cs = cfg["zoo"], cfg["cspr"]
    env_kwargs = dict(zoo.get("env_kwargs") or {})
    venv = make_env(cfg["env_id"], int(zoo.get("n_envs", 1)), env_kwargs, seed, cs["vec_env"], "train")
    eval_env = make_env(cfg["env_id"], 1, env_kwargs, seed + VALIDATION_NOISE_SEED, "dummy", "validation")
    obs_space, act_space = observation_space_for(zoo)
    if state is not None:
        ckpt = out_dir / "checkpoint"
        venv = NormStats.load(ckpt / state["vecnormalize"]).wrap(venv, training=True)
        model = load_model(ckpt / state["model"], obs_space, act_space, zoo, env=venv)
        model.tensorboard_log = str(out_dir / "tb")
    else:
        init = init_from if init_from is not None else cs["init_from"]
        if init:
            venv, load_weights, init_record = _initial_agent(init, venv)
        else:
            venv = VecNormalize(venv, **normalize_kwargs(zoo))
        model = PPO(zoo["policy"], venv, seed=seed, device="cpu", verbose=0, tensorboard_log=str(out_dir / "tb"),
                    **ppo_kwargs(zoo))
        if init:
            load_weights(model)
            atomic_json(init_record, out_dir / "init_from.json")
    eval_env = VecNormalize(eval_env, training=False, norm_reward=False, norm_obs=bool(venv.norm_obs))
    return model, venv, eval_env


def _learn(model, callbacks: list, total: int, progress_bar: bool, new_run: bool):
    """model.learn up to `total` steps; (the signal that stopped it or False, seconds spent).
    Ctrl-C and `kill` both end in a resumable save, also where SIGINT came in ignored (a
    background job of a non-interactive shell)."""
    def _stop(signum, frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    remaining = total - int(model.num_timesteps)
    interrupted = False
    t0 = time.time()
    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=callbacks, progress_bar=progress_bar,
                        reset_num_timesteps=new_run, tb_log_name="ppo")
    except KeyboardInterrupt as e:
        interrupted = str(e) if str(e) in ("SIGINT", "SIGTERM") else "SIGINT"
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return interrupted, time.time() - t0


def train(config_path: str | None, timesteps: int | None = None, seed: int | None = None, out: str | None = None,
          resume: str | None = None, progress_bar: bool = True, init_from: str | None = None) -> pathlib.Path:
    """Train (or resume) a run; returns its folder. agent.json's "interrupted" names the signal
    (SIGINT, SIGTERM) that stopped it early, else false."""
    import torch

    if resume is not None and init_from is not None:
        raise ValueError("--init-from starts a new run from an agent; --resume continues a run: pass one of them")
    out_dir, cfg, state, wall_before, seed, total = _set_up_run(config_path, timesteps, seed, out, resume)
    torch.set_num_threads(int(cfg["cspr"]["torch_threads"]))
    model, venv, eval_env = _build_model(cfg, out_dir, state, seed, init_from)
    clock = Clock(wall_before)
    steps0 = int(model.num_timesteps)
    interrupted, segment = _learn(model, _callbacks(cfg, out_dir, eval_env, total, clock), total, progress_bar,
                                  new_run=state is None)
    save_checkpoint(model, venv, out_dir / "checkpoint", total, clock())
    atomic_json({"num_timesteps": int(model.num_timesteps), "wall_time_s": clock()}, out_dir / PROGRESS)
    done_steps = int(model.num_timesteps) - steps0
    info = {
        "env_id": cfg["env_id"], "seed": seed, "num_timesteps": int(model.num_timesteps),
        "total_timesteps": total, "interrupted": interrupted, "wall_time_s": clock(),
        "env_steps_per_s": done_steps / segment if done_steps > 0 and segment > 0 else None,
        "machine": machine(), "n_envs": int(cfg["zoo"].get("n_envs", 1)), "vec_env": cfg["cspr"]["vec_env"],
    }
    if (out_dir / "init_from.json").is_file():
        info["init_from"] = json.loads((out_dir / "init_from.json").read_text())
    save_agent(model, NormStats.of(venv), out_dir, cfg["text"], info)
    write_learning_curve(out_dir, out_dir)
    venv.close()
    eval_env.close()
    if interrupted:
        print(f"interrupted ({interrupted}) at {model.num_timesteps} steps; checkpoint saved. Continue with: "
              f"cspr train {out_dir / 'config.yaml'} --resume {out_dir}", flush=True)
    return out_dir


# ---------------------------------------------------------------------------- shipping


RUN_MARKERS = ("run.json", "checkpoint", "eval", "tb", PROGRESS)  # what only a training run's folder holds
AGENT_ENTRIES = {*AGENT_FILES.values(), MANIFEST, "learning_curve.csv", "report.json", "plots"}  # an agent folder


def is_run_folder(folder: pathlib.Path) -> bool:
    """Whether folder is a training run's (cspr train wrote it)."""
    return any((folder / m).exists() for m in RUN_MARKERS)


def _check_ship_target(run: pathlib.Path, out: pathlib.Path, force: bool) -> None:
    """Refuse an agent folder whose writing would destroy what ship did not make: the run itself,
    a folder inside it or holding it, another run, a folder of other files; an agent folder
    only with force."""
    r, o = run.resolve(), out.resolve()
    if o == r or r in o.parents:
        raise ValueError(f"the agent folder {str(out)!r} is {'the run' if o == r else 'inside the run'} "
                         f"{str(run)!r}; writing it would replace the run's files: give a folder outside the run")
    if o in r.parents:
        raise ValueError(f"the agent folder {str(out)!r} holds the run {str(run)!r}; writing it would "
                         "delete the run: give another folder")
    if not o.exists():
        return
    if not o.is_dir():
        raise FileExistsError(f"{str(out)!r} is a file, not a folder; give a new folder for the agent")
    entries = sorted(p.name for p in o.iterdir())
    if not entries:
        return
    if is_run_folder(o):
        raise ValueError(f"{str(out)!r} is a training run's folder; shipping into it would delete its "
                         "checkpoints and records: give a new folder")
    if not (o / MANIFEST).is_file():
        raise FileExistsError(f"{str(out)!r} is a folder of other files ({', '.join(entries[:5])}"
                              f"{', ...' if len(entries) > 5 else ''}), not an agent folder; give a new folder")
    foreign = [e for e in entries if e not in AGENT_ENTRIES]
    if foreign:
        raise FileExistsError(f"the agent folder {str(out)!r} also holds {', '.join(foreign[:5])}, which "
                              "ship did not write and would delete; move them, or give a new folder")
    if not force:
        raise FileExistsError(f"{str(out)!r} already holds an agent; pass --force to replace it (its "
                              "report.json and plots go with it)")


def ship_agent(run_dir: str | pathlib.Path, agent_dir: str | pathlib.Path, force: bool = False) -> pathlib.Path:
    """Copy a run's best validation model into an agent folder, with the run's training record
    (steps, active wall time to this model and in all, throughput, machine) and the learning
    curve; built in a folder of its own beside it and renamed into place, so it is never
    half-written. An agent folder already there is replaced only with force; any other folder
    with files in it, the run itself and what holds it or lies in it are refused."""
    run, out = pathlib.Path(run_dir), pathlib.Path(agent_dir)
    best = run / "best"
    if not (run / MANIFEST).is_file():
        raise FileNotFoundError(f"{str(run)!r} has no {MANIFEST}: not a finished run with a best model")
    _check_ship_target(run, out, force)
    recover_folder(best)
    if not (best / MANIFEST).is_file():
        raise FileNotFoundError(f"{str(best)!r} has no {MANIFEST}: not a finished run with a best model")
    final = read_manifest(run)
    chosen = read_manifest(best)
    read_evaluations(run)  # a damaged record is refused before anything is written
    tmp = staging_folder(out)
    try:
        for name in AGENT_FILES.values():
            shutil.copyfile(best / name, tmp / name)
        steps_best, steps_all = int(chosen["num_timesteps"]), int(final["num_timesteps"])
        info = {
            "env_id": final["env_id"], "seed": final["seed"], "num_timesteps": steps_best,
            "run_num_timesteps": steps_all, "machine": final["machine"],
            "n_envs": final["n_envs"], "vec_env": final["vec_env"],
            "validation_mean_reward": chosen.get("validation_mean_reward"),
            "validation_ratio_rms_position": chosen.get("validation_ratio_rms_position"),
            "selected_by": "best mean reward on validation plants (the same plants at every evaluation)",
            "wall_time_to_this_model_s": chosen.get("wall_time_to_this_model_s"),
            "wall_time_s": final.get("wall_time_s"),
            "env_steps_per_s": steps_all / final["wall_time_s"] if final.get("wall_time_s") else None,
            "record": "active wall time over every segment of the run (progress clock)",
        }
        if final.get("init_from"):
            # a fine-tuned agent: its steps and wall time count from its initial agent's, whose
            # record (and its own initial agent's, if any) is kept here
            init = final["init_from"]
            info["init_from"] = init
            chain_steps, chain_wall, node = 0, 0.0, init
            while node:
                chain_steps += int(node.get("num_timesteps") or 0)
                chain_wall += float(node.get("wall_time_to_this_model_s") or node.get("wall_time_s") or 0.0)
                node = node.get("init_from")
            info["num_timesteps_including_init"] = steps_best + chain_steps
            if info["wall_time_to_this_model_s"] is not None:
                info["wall_time_to_this_model_including_init_s"] = info["wall_time_to_this_model_s"] + chain_wall
        write_learning_curve(run, tmp)
        if (tmp / "learning_curve.csv").is_file():
            from cspr_gym.plotting import plot_learning_curve

            (tmp / "plots").mkdir(exist_ok=True)
            plot_learning_curve(str(tmp / "learning_curve.csv"), str(tmp / "plots" / "learning_curve.png"),
                                f"{final['env_id']}: validation during training (chosen at step {steps_best})")
        write_manifest(tmp, info)
        replace_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def convert_pickle_agent(agent_dir: str | pathlib.Path) -> pathlib.Path:
    """Convert an agent folder of an older cspr_gym (vecnormalize.pkl, no SHA-256) in place:
    its pickle is loaded once, here, at the user's explicit request; the statistics are written
    as vecnormalize.npz and the manifest gains the files' SHA-256."""
    import pickle

    folder = pathlib.Path(agent_dir)
    manifest = folder / MANIFEST
    if not manifest.is_file():
        raise FileNotFoundError(f"agent folder {str(folder)!r} has no {MANIFEST}")
    meta = json.loads(manifest.read_text())
    pkl = folder / str(meta.get("vecnormalize", "vecnormalize.pkl"))
    if pkl.suffix != ".pkl" or not pkl.is_file():
        raise ValueError(f"agent folder {str(folder)!r} has no pickled normalisation to convert")
    with open(pkl, "rb") as f:
        vecnorm = pickle.load(f)  # noqa: S301 (the user asked for it with --trust-pickle)
    NormStats.of(vecnorm).save(folder / AGENT_FILES["vecnormalize"])
    info = {k: v for k, v in meta.items() if k not in (*AGENT_FILES, "sha256")}
    write_manifest(folder, info)
    pkl.unlink()
    return folder
