"""`cspr tune`: choose a classical controller's gains on training plants only.

A grid search: every candidate runs the same training plants with the same noise as the
feedforward baseline; the chosen gains are those with the lowest RMS position error among the
candidates whose slack time is at most `max_slack_ratio` (default 4) times the baseline's on
those plants: every feedback gain that reduces the error also lengthens the slack
(docs/controllers.md), and past about 4x the extra accuracy is bought by letting cables go
slack for several percent of the episode. Where no candidate meets the limit, the one with the
least slack is chosen. Every candidate is printed.
The repetitive controller is tuned on top of the task-space PI's chosen gains.
"""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np

from cspr_gym.control.controllers import CONTROLLERS, default_gains
from cspr_gym.envs.keywords import check_settable
from cspr_gym.envs.tracking import PLANT_SEED_SETS
from cspr_gym.evaluation.scoreboard import check_workers, classical_policy, iter_episodes, summary

MAX_TUNING_PLANTS = 1000  # each candidate runs every plant: more would take days, not a better choice


def training_plants(n: int) -> list[int]:
    """The first n seeds of the training set: never a validation or test plant."""
    lo, _ = PLANT_SEED_SETS["train"]
    if isinstance(n, bool) or int(n) != n or not 1 <= n <= MAX_TUNING_PLANTS:
        raise ValueError(f"--plants must be a whole number in [1, {MAX_TUNING_PLANTS}]; got {n!r}")
    return list(range(lo, lo + int(n)))


def tune(controller: str, env_id: str, plants: int = 8, max_slack_ratio: float = 4.0, base_gains: dict | None = None,
         env_kwargs: dict | None = None, log=print, workers: int = 1) -> dict:
    """Grid-search `controller`'s gains (its class's tuning_grid) on `plants` training plants, on
    top of base_gains (default: the tuned gains of the controller its class names as `tuned_on`,
    if any); returns the choice and every candidate's RMS ratio and slack time against the
    feedforward baseline. workers: processes for the episodes of the whole grid (run_episodes;
    the same figures with any number)."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; choose one of {sorted(CONTROLLERS)}")
    if not CONTROLLERS[controller].tuning_grid:
        raise ValueError(f"controller {controller!r} has no gains to grid-search: it is learned across trials "
                         f"(`cspr learn-ilc TRAJECTORY --out FILE.json`)")
    if not (isinstance(max_slack_ratio, (int, float)) and math.isfinite(max_slack_ratio) and max_slack_ratio > 0):
        raise ValueError(f"--max-slack-ratio must be a number > 0; got {max_slack_ratio!r}")
    import cspr_gym  # noqa: F401

    check_settable(env_kwargs or {}, "tune's env keywords (--set)")
    check_workers(workers)
    seeds = training_plants(plants)
    env = gym.make(env_id, **(env_kwargs or {})).unwrapped
    under = getattr(CONTROLLERS[controller], "tuned_on", None)  # the repetitive controller: the tuned PI's gains
    if under is not None and base_gains is None:
        base_gains = default_gains(under, env.reference.trajectory.name)
    zero = np.zeros(6, np.float32)
    grid = CONTROLLERS[controller].tuning_grid
    tries = [{**(base_gains or {}), **dict(zip(grid, values))} for values in itertools.product(*grid.values())]
    policies = [lambda obs: zero, *(classical_policy(controller, env, gains) for gains in tries)]
    # the baseline's and every candidate's episodes at once, over the workers, each on the same plants;
    # a candidate is printed as soon as its episodes are in
    k = len(seeds)
    records = iter_episodes([(env, pol, s, i, None) for pol in policies for i, s in enumerate(seeds)], workers)
    score = lambda: summary([next(records) for _ in range(k)], env.reference.duration)  # noqa: E731
    ff = score()
    log(f"{env_id}: {controller} on training plants {seeds[0]}..{seeds[-1]}; feedforward RMS "
        f"{ff['rms_position_mm']:.3f} mm, slack {ff['slack_time_s']:.3f} s; slack allowed "
        f"{max_slack_ratio:g} x {ff['slack_time_s']:.3f} s")
    candidates = []
    for gains in tries:
        m = score()
        row = {"gains": gains, "ratio_rms_position": m["rms_position_mm"] / ff["rms_position_mm"],
               "slack_time_s": m["slack_time_s"], "rms_orientation_deg": m["rms_orientation_deg"]}
        candidates.append(row)
        log(f"  {gains}: RMS ratio {row['ratio_rms_position']:.3f}, slack {row['slack_time_s']:.3f} s, "
            f"orientation {row['rms_orientation_deg']:.3f} deg")
    records.close()
    env.close()
    allowed = [c for c in candidates if c["slack_time_s"] <= max_slack_ratio * ff["slack_time_s"]]
    chosen = (min(allowed, key=lambda c: c["ratio_rms_position"]) if allowed else
              min(candidates, key=lambda c: c["slack_time_s"]))
    log(f"chosen: {chosen['gains']} (RMS ratio {chosen['ratio_rms_position']:.3f}, slack "
        f"{chosen['slack_time_s']:.3f} s{'' if allowed else '; no candidate met the slack limit'})")
    return {"controller": controller, "env_id": env_id, "plant_seeds": seeds, "feedforward": ff,
            "max_slack_ratio": max_slack_ratio, "candidates": candidates, "chosen": chosen,
            "met_slack_limit": bool(allowed)}
