"""`cspr render --video`: an episode as a 50 fps video (imageio with ffmpeg), the cables coloured
by tension (grey: slack; blue to red: 0 to 1.5 N) and the reference path in green. For an agent:
the feedforward baseline (left) and the policy (right), side by side, on the same plant with the
same noise."""

from __future__ import annotations

import os
import pathlib

import gymnasium as gym
import numpy as np

from cspr_gym.core.atomic import TEMP_PREFIX
from cspr_gym.core.errors import check_int, check_range
from cspr_gym.core.outputs import check_output_file


def _frames(env_id: str, env_kwargs: dict, policy, plant_seed: int | None, n_frames: int):
    env = gym.make(env_id, **env_kwargs).unwrapped
    options = {"plant_seed": plant_seed} if plant_seed is not None and env.randomize else None
    obs, _ = env.reset(seed=0, options=options)
    if hasattr(policy, "reset"):
        policy.reset()
    frames = [env.render()]
    done = False
    while not done and len(frames) < n_frames:
        obs, _, term, trunc, _ = env.step(policy(obs))
        frames.append(env.render())
        done = term or trunc
    env.close()
    return frames


def _check_writable(path: pathlib.Path) -> None:
    """Refuse a video path that cannot be written, or would replace a file that is no video, naming it."""
    check_output_file(path, "--video", suffixes=(".mp4", ".gif"))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise PermissionError(f"--video {str(path)!r}: cannot make its folder ({e.strerror or e})") from None
    if not os.access(path.parent, os.W_OK):
        raise PermissionError(f"--video {str(path)!r}: its folder is not writable")


def render_video(target: str, out: str, plant_seed: int | None = None, width: int = 400, height: int = 360,
                 camera: str = "oblique", seconds: float | None = None, every: int = 1) -> int:
    """Write the video (.mp4, or .gif); returns the frames written. target: an env id or
    trajectory name (the baseline alone), or an agent folder (baseline and policy)."""
    import imageio.v2 as imageio

    import cspr_gym  # noqa: F401
    from cspr_gym.training.agents import deterministic_policy, load_agent, resolve_agent_dir

    if not str(out).endswith((".mp4", ".gif")):
        raise ValueError(f"--video must name an .mp4 or .gif file; got {out!r}")
    check_int("--every", every, low=1)
    _check_writable(pathlib.Path(out))  # before the minutes of rendering, not after
    if plant_seed is not None:
        check_int("--plant-seed", plant_seed, low=0)
    limit = 10**9 if seconds is None else int(round(check_range("--seconds", seconds, low=0.0, low_open=True) * 50))
    render = {"render_mode": "rgb_array", "width": width, "height": height, "camera": camera}
    zero = np.zeros(6, np.float32)
    folder = resolve_agent_dir(target)
    if (folder / "agent.json").is_file():
        model, stats, cfg, _ = load_agent(folder)
        from cspr_gym.evaluation.scoreboard import feedforward_env_kwargs

        kwargs = {**(cfg["zoo"].get("env_kwargs") or {}), "plant_seeds": "test", **render}

        policy = deterministic_policy(model, stats)
        seed = 2_000_000 if plant_seed is None else plant_seed
        left = _frames(cfg["env_id"], feedforward_env_kwargs(kwargs), lambda obs: zero, seed, limit)
        right = _frames(cfg["env_id"], kwargs, policy, seed, limit)
        n = min(len(left), len(right))
        frames = [np.concatenate([a, b], axis=1) for a, b in zip(left[:n], right[:n])]
    else:
        frames = _frames(cspr_gym.env_id(target), render, lambda obs: zero, plant_seed, limit)
    frames = frames[::every]
    fps = 50 / every
    path = pathlib.Path(out)
    tmp = path.with_name(f"{TEMP_PREFIX}{path.name}")
    try:
        if path.suffix == ".gif":
            imageio.mimsave(tmp, frames, format="GIF", duration=1000 / fps, loop=0)
        else:
            imageio.mimsave(tmp, frames, format="FFMPEG", fps=fps, codec="libx264", quality=7, macro_block_size=8)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return len(frames)


MAX_FRAMES = 64  # frames of `cspr render`'s picture


def render_picture(env_id: str, out: str, frames: int = 1, width: int = 640, height: int = 480,
                   camera: str = "oblique", seed: int = 0) -> int:
    """A PNG of a baseline episode (one period): `frames` frames spread over it, side by side;
    returns the frames written."""
    from cspr_gym.core.outputs import check_output_file
    from cspr_gym.plant.rendering import save_png

    check_output_file(out, "--out", suffixes=(".png",))
    check_int("--frames", frames, low=1, high=MAX_FRAMES)
    import cspr_gym  # noqa: F401

    env = gym.make(env_id, render_mode="rgb_array", width=width, height=height, camera=camera, periods=1)
    env.reset(seed=seed)
    n = env.unwrapped.n_steps
    picks = set(np.linspace(0, n - 1, frames).astype(int)[1:]) if frames > 1 else set()
    images = [env.render()]
    zero = np.zeros(6, np.float32)
    for k in range(n):
        env.step(zero)
        if k in picks:
            images.append(env.render())
    env.close()
    save_png(out, np.concatenate(images, axis=1))
    return len(images)
