"""`cspr train`: Stable-Baselines3 PPO on the residual tracking env, resumable and atomic.

Reads like the method: make the vectorised, normalised env; make PPO from the config; learn
with a validation EvalCallback (held-out plant seeds), an atomic checkpoint callback, a
progress bar and TensorBoard; on Ctrl-C save a resumable checkpoint; finally write the agent.

Agent folder (written by `save_agent`, manifest `agent.json` last):
    model.zip  vecnormalize.pkl  config.yaml  agent.json  (+ report.json from `cspr evaluate`)
Run folder: the agent files, checkpoint/ (resumable: state.json names the newest complete
model/normalisation pair), best/ (the best validation model), tb/ (TensorBoard).
"""

from __future__ import annotations

import io
import json
import os
import pathlib
import pickle
import platform
import signal
import time

import numpy as np

from cspr_gym.core.atomic import atomic_write
from cspr_gym.training.config import load_config

MANIFEST = "agent.json"


def _atomic_model(model, path: pathlib.Path) -> None:
    buf = io.BytesIO()
    model.save(buf)
    atomic_write(str(path), lambda f: f.write(buf.getvalue()), binary=True)


def _atomic_pickle(obj, path: pathlib.Path) -> None:
    atomic_write(str(path), lambda f: pickle.dump(obj, f), binary=True)


def _atomic_json(obj, path: pathlib.Path) -> None:
    atomic_write(str(path), lambda f: json.dump(obj, f, indent=2))


def machine() -> str:
    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, " \
           f"Python {platform.python_version()}"


def make_env(env_id: str, n_envs: int, env_kwargs: dict, seed: int, vec_env: str = "dummy",
             plant_seeds: str = "train"):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    kwargs = {**env_kwargs, "plant_seeds": plant_seeds}
    cls = SubprocVecEnv if vec_env == "subproc" else DummyVecEnv
    # "cspr_gym:<id>" imports cspr_gym (registering the ids) in every worker process
    return make_vec_env(f"cspr_gym:{env_id}", n_envs=n_envs, seed=seed, env_kwargs=kwargs, vec_env_cls=cls)


def save_checkpoint(model, vecnorm, folder: pathlib.Path, total_timesteps: int) -> None:
    """Files named by step count, then state.json pointing at them: a kill at any moment leaves
    state.json naming a complete pair."""
    folder.mkdir(parents=True, exist_ok=True)
    steps = int(model.num_timesteps)
    _atomic_model(model, folder / f"model_{steps}.zip")
    _atomic_pickle(vecnorm, folder / f"vecnormalize_{steps}.pkl")
    _atomic_json({"num_timesteps": steps, "total_timesteps": int(total_timesteps),
                  "model": f"model_{steps}.zip", "vecnormalize": f"vecnormalize_{steps}.pkl"},
                 folder / "state.json")
    for old in list(folder.glob("model_*.zip")) + list(folder.glob("vecnormalize_*.pkl")):
        if not old.name.endswith(f"_{steps}{old.suffix}"):
            old.unlink(missing_ok=True)


def save_agent(model, vecnorm, folder: pathlib.Path, config_text: str, info: dict) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    _atomic_model(model, folder / "model.zip")
    _atomic_pickle(vecnorm, folder / "vecnormalize.pkl")
    atomic_write(str(folder / "config.yaml"), lambda f: f.write(config_text))
    _atomic_json({"model": "model.zip", "vecnormalize": "vecnormalize.pkl", "config": "config.yaml", **info},
                 folder / MANIFEST)


def write_learning_curve(run_dir: pathlib.Path, agent_dir: pathlib.Path) -> None:
    """The validation curve (EvalCallback's eval/evaluations.npz) as learning_curve.csv."""
    path = pathlib.Path(run_dir) / "eval" / "evaluations.npz"
    if not path.is_file():
        return
    d = np.load(path)
    rows = ["timesteps,validation_mean_reward,validation_std_reward,validation_mean_length"]
    for t, r, n in zip(d["timesteps"], d["results"], d["ep_lengths"]):
        rows.append(f"{int(t)},{float(np.mean(r)):.6g},{float(np.std(r)):.6g},{float(np.mean(n)):.6g}")
    atomic_write(str(pathlib.Path(agent_dir) / "learning_curve.csv"), lambda f: f.write("\n".join(rows) + "\n"))


def _callbacks(cfg, out: pathlib.Path, eval_env, total_timesteps: int):
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback

    n_envs = int(cfg["zoo"].get("n_envs", 1))

    class AtomicCheckpoint(CheckpointCallback):
        """SB3's CheckpointCallback, but every save is atomic and resumable."""

        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq == 0:
                save_checkpoint(self.model, self.model.get_vec_normalize_env(), out / "checkpoint", total_timesteps)
            return True

    class SaveBest(BaseCallback):
        def _on_step(self) -> bool:
            save_agent(self.model, self.model.get_vec_normalize_env(), out / "best", cfg["text"],
                       {"num_timesteps": int(self.model.num_timesteps),
                        "validation_mean_reward": float(self.parent.best_mean_reward)})
            return True

    every = max(1, cfg["cspr"]["eval_freq"] // n_envs)
    evalcb = EvalCallback(eval_env, callback_on_new_best=SaveBest(), n_eval_episodes=cfg["cspr"]["eval_episodes"],
                          eval_freq=every, log_path=str(out / "eval"), deterministic=True, verbose=0)
    ckpt = AtomicCheckpoint(save_freq=max(1, cfg["cspr"]["checkpoint_freq"] // n_envs), save_path=str(out))
    return [evalcb, ckpt]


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


def _initial_agent(path: str, venv):
    """An agent to start from: its normalisation statistics around `venv` (still learning),
    a function that loads its weights and optimiser state into a model, and its training record."""
    from stable_baselines3.common.vec_env import VecNormalize

    folder = resolve_agent_dir(path)
    _, _, init_cfg, meta = load_agent(folder)
    venv = VecNormalize.load(str(folder / meta["vecnormalize"]), venv)
    venv.training = True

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


def train(config_path: str, timesteps: int | None = None, seed: int | None = None, out: str | None = None,
          resume: str | None = None, progress_bar: bool = True, init_from: str | None = None) -> pathlib.Path:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    if resume is not None and init_from is not None:
        raise ValueError("--init-from starts a new run from an agent; --resume continues a run: pass one of them")
    if resume is not None:
        run = pathlib.Path(resume)
        state_path = run / "checkpoint" / "state.json"
        if not state_path.is_file():
            raise FileNotFoundError(f"--resume {str(run)!r}: no checkpoint/state.json there to resume from")
        cfg = load_config(run / "config.yaml")
        state = json.loads(state_path.read_text())
        out_dir = run
    else:
        cfg = load_config(config_path)
        state = None
    zoo, cs = cfg["zoo"], cfg["cspr"]
    seed = int(cs["seed"] if seed is None else seed)
    total = int(zoo["n_timesteps"] if timesteps is None else timesteps)
    if state is not None and timesteps is None:
        total = int(state["total_timesteps"])
    if total < 1:
        raise ValueError(f"--timesteps must be >= 1; got {total}")
    if resume is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out_dir = pathlib.Path(out) if out else pathlib.Path("runs") / f"{cfg['env_id'].split('/')[-1]}_s{seed}_{stamp}"
        if (out_dir / "checkpoint" / "state.json").exists():
            raise FileExistsError(f"--out {str(out_dir)!r} already holds a run; use --resume {str(out_dir)!r} "
                                  "or another --out")
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write(str(out_dir / "config.yaml"), lambda f: f.write(cfg["text"]))
    torch.set_num_threads(int(cs["torch_threads"]))

    n_envs = int(zoo.get("n_envs", 1))
    env_kwargs = dict(zoo.get("env_kwargs") or {})
    venv = make_env(cfg["env_id"], n_envs, env_kwargs, seed, cs["vec_env"], "train")
    norm = zoo.get("normalize", False)
    norm_kwargs = norm if isinstance(norm, dict) else ({"norm_obs": True, "norm_reward": True} if norm else None)
    eval_env = make_env(cfg["env_id"], 1, env_kwargs, seed + 10_000, "dummy", "validation")
    if state is not None:
        venv = VecNormalize.load(str(out_dir / "checkpoint" / state["vecnormalize"]), venv)
        model = PPO.load(str(out_dir / "checkpoint" / state["model"]), env=venv, device="cpu",
                         tensorboard_log=str(out_dir / "tb"))
    else:
        init = init_from if init_from is not None else cs["init_from"]
        ppo_kwargs = {k: v for k, v in zoo.items() if k not in
                      {"n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "normalize_kwargs"}}
        if init:
            venv, load_weights, init_record = _initial_agent(init, venv)
        else:
            venv = VecNormalize(venv, **(norm_kwargs or {"norm_obs": False, "norm_reward": False}))
        model = PPO(zoo["policy"], venv, seed=seed, device="cpu", verbose=0, tensorboard_log=str(out_dir / "tb"),
                    **ppo_kwargs)
        if init:
            load_weights(model)
            _atomic_json(init_record, out_dir / "init_from.json")
    eval_env = VecNormalize(eval_env, training=False, norm_reward=False,
                            norm_obs=bool(venv.norm_obs))
    callbacks = _callbacks(cfg, out_dir, eval_env, total)
    remaining = total - int(model.num_timesteps)
    t0 = time.time()
    steps0 = int(model.num_timesteps)
    interrupted = False

    def _stop(signum, frame):
        raise KeyboardInterrupt

    # Ctrl-C and `kill` both end in a resumable save, also where SIGINT came in ignored (a
    # background job of a non-interactive shell)
    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=callbacks, progress_bar=progress_bar,
                        reset_num_timesteps=state is None, tb_log_name="ppo")
    except KeyboardInterrupt:
        interrupted = True
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    wall = time.time() - t0
    save_checkpoint(model, venv, out_dir / "checkpoint", total)
    prev = json.loads((out_dir / MANIFEST).read_text()) if (out_dir / MANIFEST).exists() else {}
    done_steps = int(model.num_timesteps) - steps0
    info = {
        "env_id": cfg["env_id"], "seed": seed, "num_timesteps": int(model.num_timesteps),
        "total_timesteps": total, "interrupted": interrupted,
        "wall_time_s": float(prev.get("wall_time_s", 0.0)) + wall,
        "env_steps_per_s": done_steps / wall if done_steps > 0 else prev.get("env_steps_per_s"),
        "machine": machine(), "n_envs": n_envs, "vec_env": cs["vec_env"],
    }
    if (out_dir / "init_from.json").is_file():
        info["init_from"] = json.loads((out_dir / "init_from.json").read_text())
    save_agent(model, venv, out_dir, cfg["text"], info)
    write_learning_curve(out_dir, out_dir)
    venv.close()
    eval_env.close()
    if interrupted:
        print(f"interrupted at {model.num_timesteps} steps; checkpoint saved. Continue with: "
              f"cspr train {config_path} --resume {out_dir}")
    return out_dir


def load_agent(agent_dir: str | pathlib.Path, env_kwargs_override: dict | None = None):
    """(model, vecnormalize stats, config) of an agent folder, checked against the env."""
    from stable_baselines3 import PPO

    folder = pathlib.Path(agent_dir)
    manifest = folder / MANIFEST
    if not folder.is_dir():
        raise FileNotFoundError(f"agent folder {str(folder)!r} does not exist")
    if not manifest.is_file():
        raise FileNotFoundError(f"agent folder {str(folder)!r} has no {MANIFEST} (not an agent, or its save was cut "
                                "short)")
    meta = json.loads(manifest.read_text())
    for key in ("model", "vecnormalize", "config"):
        if not (folder / meta[key]).is_file():
            raise FileNotFoundError(f"agent folder {str(folder)!r} lacks {meta[key]!r} named in {MANIFEST}")
    cfg = load_config(folder / meta["config"])
    model = PPO.load(str(folder / meta["model"]), device="cpu")
    with open(folder / meta["vecnormalize"], "rb") as f:
        vecnorm = pickle.load(f)
    from cspr_gym.envs.tracking import OBS_DIM

    if model.observation_space.shape != (OBS_DIM,):
        raise ValueError(f"agent {str(folder)!r} was trained for observations of shape "
                         f"{model.observation_space.shape}; this cspr_gym's env gives ({OBS_DIM},)")
    if model.action_space.shape != (6,):
        raise ValueError(f"agent {str(folder)!r} has actions of shape {model.action_space.shape}; the env takes (6,)")
    return model, vecnorm, cfg, meta


def normalize_obs(vecnorm, obs: np.ndarray) -> np.ndarray:
    if not getattr(vecnorm, "norm_obs", False):
        return obs
    rms = vecnorm.obs_rms
    return np.clip((obs - rms.mean) / np.sqrt(rms.var + vecnorm.epsilon), -vecnorm.clip_obs, vecnorm.clip_obs)


def _tensorboard_record(run: pathlib.Path, steps: int) -> dict:
    """Wall time of the whole run and up to `steps`, and the throughput, from SB3's own
    TensorBoard log (time/fps at every rollout), which spans resumed sessions."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = []
    for folder in sorted((run / "tb").glob("*")):
        acc = EventAccumulator(str(folder))
        acc.Reload()
        if "time/fps" in acc.Tags()["scalars"]:
            events += acc.Scalars("time/fps")
    if not events:
        return {}
    events.sort(key=lambda e: e.step)
    t0 = events[0].wall_time
    reach = next((e for e in events if e.step >= steps), events[-1])
    span = events[-1].wall_time - t0
    return {"wall_time_s": span, "wall_time_to_this_model_s": reach.wall_time - t0,
            "env_steps_per_s": (events[-1].step - events[0].step) / span if span > 0 else None,
            "record": "wall times and throughput from the run's TensorBoard log (time/fps)"}


def ship_agent(run_dir: str | pathlib.Path, agent_dir: str | pathlib.Path) -> pathlib.Path:
    """Copy a run's best validation model into an agent folder, with the run's training record
    (steps, wall time, throughput, machine), the step of the best model and the learning curve."""
    run, out = pathlib.Path(run_dir), pathlib.Path(agent_dir)
    best = run / "best"
    for folder in (run, best):
        if not (folder / MANIFEST).is_file():
            raise FileNotFoundError(f"{str(folder)!r} has no {MANIFEST}: not a finished run with a best model")
    final = json.loads((run / MANIFEST).read_text())
    chosen = json.loads((best / MANIFEST).read_text())
    out.mkdir(parents=True, exist_ok=True)
    for name in ("model.zip", "vecnormalize.pkl", "config.yaml"):
        data = (best / name).read_bytes()
        atomic_write(str(out / name), lambda f, d=data: f.write(d), binary=True)
    steps_best, steps_all = int(chosen["num_timesteps"]), int(final["num_timesteps"])
    tb = _tensorboard_record(run, steps_best)
    info = {
        "env_id": final["env_id"], "seed": final["seed"], "num_timesteps": steps_best,
        "run_num_timesteps": steps_all, "machine": final["machine"],
        "n_envs": final["n_envs"], "vec_env": final["vec_env"],
        "validation_mean_reward": chosen.get("validation_mean_reward"),
        "selected_by": "best mean reward on validation plants (EvalCallback)",
        **tb,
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
        if "wall_time_to_this_model_s" in tb:
            info["wall_time_to_this_model_including_init_s"] = tb["wall_time_to_this_model_s"] + chain_wall
    write_learning_curve(run, out)
    _atomic_json({"model": "model.zip", "vecnormalize": "vecnormalize.pkl", "config": "config.yaml", **info},
                 out / MANIFEST)
    return out
