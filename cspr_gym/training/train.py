"""`cspr train`: Stable-Baselines3 PPO (or RecurrentPPO, SAC, TQC: algorithms.py) on the residual tracking
env, resumable through any kill.

Reads like the method: validate the whole config; make the vectorised, normalised env; make PPO
from the config (or load it from the run's checkpoint); learn with a validation callback on
held-out plants, a checkpoint callback and a progress clock; on Ctrl-C or SIGTERM save a
resumable checkpoint; finally write the agent.

The run folder it writes is described in runs.py. A SIGKILL at any moment loses at most the steps
since the last checkpoint; resuming continues from it with the evaluations, the best model and
the wall time of every earlier segment.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import signal
import time

from cspr_gym.core.atomic import atomic_json, atomic_write
from cspr_gym.core.errors import check_int, short_repr
from cspr_gym.core.files import read_json
from cspr_gym.core.outputs import holder_of, owner_of
from cspr_gym.training.agent_files import MANIFEST, NormStats, load_model, recover_folder, save_agent
from cspr_gym.training.agents import load_agent, observation_space_for, resolve_agent_dir
from cspr_gym.training.callbacks import (
    Checkpoint,
    Progress,
    SaveHold,
    UnstoredStep,
    UpdateGuard,
    Validation,
    WallTimeLimit,
)
from cspr_gym.training.config import learner_kwargs, load_config, normalize_kwargs
from cspr_gym.training.runs import (
    PROGRESS,
    RUN,
    RUN_MARKERS,
    VALIDATION_NOISE_SEED,
    Clock,
    is_run_folder,
    load_replay_buffer,
    machine,
    make_env,
    read_checkpoint_state,
    remove_own_temporaries,
    run_segment,
    save_checkpoint,
    versions,
    write_learning_curve,
)

MAX_TIMESTEPS = 10**10  # env steps of one run (about two months of this machine)


def _callbacks(cfg, out: pathlib.Path, eval_env, total_timesteps: int, clock: Clock, validation_due: bool = False,
               segment: int = 0):
    """Validation on held-out plants (best model to out/best; first the evaluation an interrupt cut
    short, where validation_due), checkpoints, the progress clock; before them, for an off-policy
    learner, the mark of each counted step whose transition is not yet stored (UnstoredStep);
    after them, the guard that lets a signal wait for the learner's update to end (UpdateGuard),
    and for the end of a write of the run's files (its SaveHold, shared with the callbacks that write)."""
    from cspr_gym.training.algorithms import algorithm_of

    every = cfg["cspr"]["checkpoint_freq"] // int(cfg["zoo"].get("n_envs", 1))
    hold = SaveHold()
    made = [UnstoredStep()] if algorithm_of(cfg).off_policy else []  # first: it marks the step before the rest
    made += [Validation(cfg, out, eval_env, clock, due=validation_due, segment=segment, hold=hold),
             Checkpoint(every, out / "checkpoint", total_timesteps, clock, segment=segment, hold=hold),
             Progress(out, clock, hold=hold)]
    if cfg["cspr"]["max_wall_time_s"] is not None:
        made.append(WallTimeLimit(clock, cfg["cspr"]["max_wall_time_s"]))
    return made + [UpdateGuard(hold)]  # last: a signal waits only for the update itself


def _one(callbacks: list, kind: type):
    """The callback of that kind in the list (None: there is none)."""
    return next((c for c in callbacks if isinstance(c, kind)), None)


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
        "num_timesteps", "wall_time_s", "wall_time_to_this_model_s", "env_steps_per_s", "machine", "versions",
        "seed")}}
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
    if not is_run_folder(run):  # an agent folder (or a folder with a config) is not a run to write into
        raise ValueError(f"--resume {str(run)!r} is not a training run's folder (it holds none of "
                         f"{', '.join(RUN_MARKERS)}); an agent is fine-tuned with --init-from AGENT into a new run")
    cfg = load_config(run / "config.yaml", check_env=True)
    if config_path is not None:
        if not pathlib.Path(config_path).is_file():
            raise FileNotFoundError(f"--resume {str(run)!r} with the config {config_path!r}, which does not exist; "
                                    f"pass the run's own ({str(run / 'config.yaml')!r}) or the same settings")
        given = load_config(config_path)
        if (given["env_id"], given["zoo"], given["cspr"]) != (cfg["env_id"], cfg["zoo"], cfg["cspr"]):
            raise ValueError(f"--resume {str(run)!r} continues with the run's own config.yaml, and {config_path!r} "
                             "differs from it: pass the run's config (or the same settings), or start a new run")
    from cspr_gym.training.algorithms import algorithm_of

    state = read_checkpoint_state(state_path.parent, algorithm_of(cfg).off_policy,
                                  lagged=bool(cfg["cspr"]["policy_lag"]))
    if state is not None and timesteps is not None and timesteps < state["num_timesteps"]:
        raise ValueError(f"--timesteps {timesteps} is below the {state['num_timesteps']} steps the run "
                         f"{str(run)!r} has done; give a total of at least that")
    before = float(state.get("wall_time_s", 0.0)) if state else 0.0
    if os.path.lexists(run / PROGRESS):
        progress = read_json(run / PROGRESS, "run progress")
        wall = progress.get("wall_time_s", 0.0) if isinstance(progress, dict) else None
        if not isinstance(wall, (int, float)) or isinstance(wall, bool) or not math.isfinite(wall) or wall < 0:
            raise ValueError(f"run progress {str(run / PROGRESS)!r} must hold a wall_time_s >= 0; got "
                             f"{short_repr(wall)}")
        before = max(before, float(wall))
    return cfg, state, before


def _set_up_run(config_path: str | None, timesteps: int | None, seed: int | None, out: str | None,
                resume: str | None, own_files: tuple = ()):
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
    if resume is not None and os.path.lexists(out_dir / RUN):
        record = read_json(out_dir / RUN, "run record")  # a --seed of the first segment
        recorded = record.get("seed") if isinstance(record, dict) else None
        if not isinstance(recorded, int) or isinstance(recorded, bool) or not 0 <= recorded < 2**32:
            raise ValueError(f"run record {str(out_dir / RUN)!r} must hold the run's seed, a whole number in "
                             f"[0, 2**32); got {short_repr(recorded)}")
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
        holder = holder_of(out_dir)
        if holder is not None:
            what = "the run" if owner_of(holder) == "a training run" else "the agent"
            raise FileExistsError(f"--out {str(out_dir)!r} lies inside {what} {str(holder)!r}, which only its own "
                                  "commands write into; give a folder outside it")
        if (out_dir / "config.yaml").exists() or is_run_folder(out_dir) or (out_dir / MANIFEST).exists():
            raise FileExistsError(f"--out {str(out_dir)!r} already holds a run (or an agent); continue a run with "
                                  f"--resume {str(out_dir)!r}, or give another --out")
        entries = sorted(p.name for p in out_dir.iterdir() if p.name not in own_files) if out_dir.is_dir() else []
        if entries:
            raise FileExistsError(f"--out {str(out_dir)!r} is a folder of other files ({', '.join(entries[:5])}"
                                  f"{', ...' if len(entries) > 5 else ''}); a run writes only into a new or empty "
                                  "folder: give another --out")
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write(str(out_dir / "config.yaml"), lambda f: f.write(cfg["text"]))
        atomic_json({"seed": seed, "total_timesteps": total}, out_dir / RUN)
    else:
        print(f"resuming {out_dir} at step {state['num_timesteps'] if state else 0} of {total} "
              f"({wall_before:.1f} s of wall time before)", flush=True)
        recover_folder(out_dir / "best")  # a best/ whose replacement a kill cut short
        remove_own_temporaries(out_dir)  # writes a kill cut short: only the names this run gives them
    return out_dir, cfg, state, wall_before, seed, total


def _build_model(cfg: dict, out_dir: pathlib.Path, state: dict | None, seed: int, init_from: str | None,
                 env_threads: int | None = None):
    """(model, training env, validation env): the learner from the checkpoint (its replay buffer too), from an
    agent, or new."""
    from stable_baselines3.common.vec_env import VecNormalize

    from cspr_gym.training.algorithms import learner_classes

    zoo, cs = cfg["zoo"], cfg["cspr"]
    env_kwargs = dict(zoo.get("env_kwargs") or {})
    venv = make_env(cfg["env_id"], int(zoo.get("n_envs", 1)), env_kwargs, seed, cs["vec_env"], "train",
                    n_threads=env_threads)
    eval_env = make_env(cfg["env_id"], 1, env_kwargs, seed + VALIDATION_NOISE_SEED, "dummy", "validation")
    obs_space, act_space = observation_space_for(zoo)
    if state is not None:
        ckpt = out_dir / "checkpoint"
        venv = NormStats.load(ckpt / state["vecnormalize"], obs_dim=obs_space.shape[0]).wrap(venv, training=True)
        model = load_model(ckpt / state["model"], obs_space, act_space, cfg, env=venv)
        if state.get("replay_buffer"):
            load_replay_buffer(model, ckpt / state["replay_buffer"], int(state["num_timesteps"]))
        if state.get("pending_rollout"):  # a lagged learner's rollout that its update had not yet given back
            from cspr_gym.training.lagged import load_pending_rollout

            load_pending_rollout(model, ckpt / state["pending_rollout"])
        model.tensorboard_log = str(out_dir / "tb")
    else:
        init = init_from if init_from is not None else cs["init_from"]
        if init:
            venv, load_weights, init_record = _initial_agent(init, venv)
        else:
            venv = VecNormalize(venv, **normalize_kwargs(zoo))
        algo, _ = learner_classes(cfg)
        model = algo(zoo["policy"], venv, seed=seed, device="cpu", verbose=0, tensorboard_log=str(out_dir / "tb"),
                    **learner_kwargs(zoo))
        if init:
            load_weights(model)
            atomic_json(init_record, out_dir / "init_from.json")
    eval_env = VecNormalize(eval_env, training=False, norm_reward=False, norm_obs=bool(venv.norm_obs))
    return model, venv, eval_env


def _learn(model, callbacks: list, total: int, progress_bar: bool, new_run: bool):
    """model.learn up to `total` steps; (the signal that stopped it or False, seconds spent).
    Ctrl-C and `kill` both end in a resumable save, also where SIGINT came in ignored (a
    background job of a non-interactive shell); one that comes during the learner's update stops
    the run when the update ends (UpdateGuard), so the save never holds weights updated halfway;
    one that comes while a callback writes the run's files stops it when the write ends (SaveHold),
    so the interrupt is never lost inside a writer's own clean-up."""
    guard = _one(callbacks, UpdateGuard)
    if guard is not None and hasattr(model, "pending_rollout"):  # a lagged learner replaces its weights under it
        model.hold = guard.hold

    def _stop(signum, frame):
        name = signal.Signals(signum).name
        if guard is not None and guard.defer(name):
            return
        raise KeyboardInterrupt(name)

    remaining = total - int(model.num_timesteps)
    interrupted = False
    t0 = time.time()
    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        # due: the evaluation cut short, also at the last step; a pending rollout: a lagged run's last update
        if remaining > 0 or _one(callbacks, Validation).due or getattr(model, "pending_rollout", None) is not None:
            model.learn(total_timesteps=max(remaining, 0), callback=callbacks, progress_bar=progress_bar,
                        reset_num_timesteps=new_run, tb_log_name=type(model).__name__.lower())
        if guard is not None and guard.pending is not None:  # came during the run's last update
            interrupted = guard.pending
    except KeyboardInterrupt as e:
        interrupted = str(e) if str(e) in ("SIGINT", "SIGTERM") else "SIGINT"
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return interrupted, time.time() - t0


def vec_env_threads(venv) -> int | None:
    """The threads a batched run's envs step on (one per core it may use, at most one per env);
    None for dummy and subproc."""
    from cspr_gym.training.runs import threaded_of

    threaded = threaded_of(venv)
    return None if threaded is None else len(threaded._stepper.groups)


def train(config_path: str | None, timesteps: int | None = None, seed: int | None = None, out: str | None = None,
          resume: str | None = None, progress_bar: bool = True, init_from: str | None = None,
          own_files: tuple = (), env_threads: int | None = None) -> pathlib.Path:
    """Train (or resume) a run; returns its folder. agent.json's "interrupted" names the signal
    (SIGINT, SIGTERM) that stopped it early, else false. own_files: names a caller already put in
    `out` (a sweep's trial folder holds its lock and log), which do not make it a folder of other files.
    env_threads: the threads of `vec_env: batched` (None: one per core the process may use; a
    sweep's trial passes the CPUs Ray gave it)."""
    import torch

    if resume is not None and init_from is not None:
        raise ValueError("--init-from starts a new run from an agent; --resume continues a run: pass one of them")
    if env_threads is not None:
        check_int("env_threads", env_threads, low=1)
    out_dir, cfg, state, wall_before, seed, total = _set_up_run(config_path, timesteps, seed, out, resume, own_files)
    torch.set_num_threads(int(cfg["cspr"]["torch_threads"]))
    model, venv, eval_env = _build_model(cfg, out_dir, state, seed, init_from, env_threads)
    clock = Clock(wall_before)
    steps0 = int(model.num_timesteps)
    due = bool(state and state.get("validation_due"))  # the last segment's interrupt cut its evaluation short
    segment_no = run_segment(out_dir, state)  # which segment of the run this is
    callbacks = _callbacks(cfg, out_dir, eval_env, total, clock, validation_due=due, segment=segment_no)
    interrupted, segment_s = _learn(model, callbacks, total, progress_bar, new_run=state is None)
    stopped_by_wall_time = any(getattr(c, "reached", False) for c in callbacks)
    validation, unstored = _one(callbacks, Validation), _one(callbacks, UnstoredStep)
    if stopped_by_wall_time and not interrupted:
        validation.validate_last()  # the model at the end of the budget is a candidate for best/
    if interrupted and unstored is not None:
        unstored.complete()  # the count and the replay buffer one pair again
    save_checkpoint(model, venv, out_dir / "checkpoint", total, clock(),
                    validation_due=validation.cut_short is not None, segment=segment_no)
    atomic_json({"num_timesteps": int(model.num_timesteps), "wall_time_s": clock()}, out_dir / PROGRESS)
    done_steps = int(model.num_timesteps) - steps0
    info = {
        "env_id": cfg["env_id"], "seed": seed, "num_timesteps": int(model.num_timesteps),
        "total_timesteps": total, "interrupted": interrupted, "wall_time_s": clock(),
        "env_steps_per_s": done_steps / segment_s if done_steps > 0 and segment_s > 0 else None,
        "machine": machine(), "versions": versions(), "n_envs": int(cfg["zoo"].get("n_envs", 1)),
        "vec_env": cfg["cspr"]["vec_env"],
        "vec_env_threads": vec_env_threads(venv),
        "policy_lag": int(cfg["cspr"]["policy_lag"]),
        "collector": cfg["cspr"]["collector"],
        "lag_correction": cfg["cspr"]["lag_correction"],
        "stopped_by_wall_time_limit": stopped_by_wall_time,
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

