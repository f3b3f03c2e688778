"""Agent folders: find one (shipped or given), load it (every file checked, nothing unpickled),
act with it, ship a run's best model into one, convert an older pickled one. The files
themselves (manifest, hashes, normalisation statistics, SB3's archive) are agent_files.py's.
Evaluation, export and videos import this module, never the trainer."""

from __future__ import annotations

import pathlib
import shutil

import numpy as np

from cspr_gym.core.files import read_json
from cspr_gym.core.outputs import holder_of
from cspr_gym.training.agent_files import (
    AGENT_FILES,
    MANIFEST,
    NormStats,
    archive_settings,
    check_file_name,
    load_model,
    read_manifest,
    recover_folder,
    replace_folder,
    staging_folder,
    write_manifest,
)
from cspr_gym.training.config import load_config
from cspr_gym.training.runs import is_run_folder, read_evaluations, write_learning_curve

AGENT_ENTRIES = {*AGENT_FILES.values(), MANIFEST, "learning_curve.csv", "report.json", "plots"}  # an agent folder
AGENT_PLOTS = {"learning_curve.png", "tracking_error.png", "tensions.png"}  # what ship and evaluate put in its plots/


def observation_space_for(zoo: dict):
    """The observation and action spaces of the env a config trains on."""
    import gymnasium as gym

    from cspr_gym.envs.tracking import config_observation_layout, observation_bound

    bound = observation_bound(config_observation_layout(zoo.get("env_kwargs") or {}))
    return gym.spaces.Box(-bound, bound, bound.shape, np.float32), gym.spaces.Box(-1.0, 1.0, (6,), np.float32)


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
    obs_space, act_space = observation_space_for(cfg["zoo"])
    stats = NormStats.load(folder / meta["vecnormalize"], obs_dim=None)  # its length is compared below, by name
    data_space = _archived_shape(folder / meta["model"])
    if data_space is not None and tuple(data_space) != obs_space.shape:
        base = (cfg["zoo"].get("env_kwargs") or {}).get("base_controller", "feedforward")
        raise ValueError(f"agent {str(folder)!r} was trained for observations of shape {tuple(data_space)}; "
                         f"this cspr_gym's env on base {base!r} gives {obs_space.shape}")
    model = load_model(folder / meta["model"], obs_space, act_space, cfg)
    if stats.obs_mean.shape != obs_space.shape:
        raise ValueError(f"agent {str(folder)!r}: its normalisation is for observations of shape "
                         f"{stats.obs_mean.shape}; the env gives {obs_space.shape}")
    return model, stats, cfg, meta


def deterministic_policy(model, stats: NormStats):
    """obs -> action as the model acts when evaluated: the Gaussian's mean of the normalised
    observation, clipped to the action space; a recurrent model's state is carried between
    calls and starts again at its reset() (algorithms.ActingPolicy)."""
    from cspr_gym.training.algorithms import ActingPolicy

    return ActingPolicy(model, stats.normalize_obs)


def _archived_shape(path: pathlib.Path):
    """The observation shape recorded (as plain JSON) in SB3's archive, if it is there."""
    space = archive_settings(path).get("observation_space", {})
    shape = space.get("_shape") if isinstance(space, dict) else None
    return shape if isinstance(shape, list) else None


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
    inside = holder_of(o, "a training run")
    if inside is not None:
        raise ValueError(f"the agent folder {str(out)!r} lies inside the training run {str(inside)!r}; shipping "
                         "there would replace that run's files (its best/ included): give a folder outside it")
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
    foreign = [e for e in entries if e not in AGENT_ENTRIES or (o / e).is_symlink()
               or (e != "plots" and not (o / e).is_file())]
    plots = o / "plots"
    if plots.is_dir() and not plots.is_symlink():  # only the plots this project writes there
        foreign += [f"plots/{p.name}" for p in sorted(plots.iterdir())
                    if p.name not in AGENT_PLOTS or p.is_symlink() or not p.is_file()]
    elif plots.exists() or plots.is_symlink():
        foreign.append("plots")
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
    recover_folder(out)  # an earlier ship of this agent that a kill cut short: only its own folders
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
            "run_num_timesteps": steps_all, "machine": final["machine"], "versions": final.get("versions"),
            "n_envs": final["n_envs"], "vec_env": final["vec_env"], "vec_env_threads": final.get("vec_env_threads"),
            "validation_mean_reward": chosen.get("validation_mean_reward"),
            "validation_ratio_rms_position": chosen.get("validation_ratio_rms_position"),
            "selected_by": "best mean reward on validation plants (the same plants at every evaluation)",
            "wall_time_to_this_model_s": chosen.get("wall_time_to_this_model_s"),
            "wall_time_s": final.get("wall_time_s"),
            "env_steps_per_s": steps_all / final["wall_time_s"] if final.get("wall_time_s") else None,
            "record": "active wall time over every segment of the run (progress clock)",
            "stopped_by_wall_time_limit": final.get("stopped_by_wall_time_limit"),
            "policy_lag": final.get("policy_lag"), "lag_correction": final.get("lag_correction"),  # how it learnt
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
    meta = read_json(manifest, "agent manifest")
    if not isinstance(meta, dict):
        raise ValueError(f"{str(manifest)!r} must hold a JSON object; got {type(meta).__name__}")
    name = str(meta.get("vecnormalize", "vecnormalize.pkl"))
    check_file_name(folder, "vecnormalize", name)
    pkl = folder / name
    if pkl.suffix != ".pkl" or not pkl.is_file():
        raise ValueError(f"agent folder {str(folder)!r} has no pickled normalisation to convert")
    with open(pkl, "rb") as f:
        vecnorm = pickle.load(f)  # noqa: S301 (the user asked for it with --trust-pickle)
    NormStats.of(vecnorm).save(folder / AGENT_FILES["vecnormalize"])
    info = {k: v for k, v in meta.items() if k not in (*AGENT_FILES, "sha256")}
    write_manifest(folder, info)
    pkl.unlink()
    return folder
