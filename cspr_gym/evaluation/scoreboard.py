"""Controllers side by side on the same held-out plants with the same noise, and how sure each
comparison is.

Every controller runs the same episodes: the same plant seeds and the same observation-noise
seeds. The feedforward baseline is the env with a zero action (exactly the analytic baseline,
tests/test_envs.py); a classical controller acts through the policy's interface on that env
(which is what `base_controller=NAME` with a zero action does, bit for bit). A comparison of
controller A with B is paired over plants: the bootstrap (scipy.stats.bootstrap, BCa) resamples
plants, never samples within an episode.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor

import gymnasium as gym
import numpy as np

from cspr_gym.control.controllers import CONTROLLERS, FEEDFORWARD, default_gains, make_controller, unavailable
from cspr_gym.control.rollout import tracking_metrics
from cspr_gym.core.errors import check_int
from cspr_gym.envs.tracking import PLANT_SEED_SETS
from cspr_gym.plant.config import CONDITIONS, condition_flags
from cspr_gym.workers import die_with_parent, usable_cores

POLICY = "policy"  # the agent being evaluated
AGAINST = "against"  # another agent on the same plants (`cspr evaluate --against`)


def classical() -> tuple[str, ...]:
    """The columns of the controllers that need no reinforcement learning: every entry of
    CONTROLLERS, read when asked (a controller registered in-process is a column too)."""
    return tuple(CONTROLLERS)


def columns() -> dict[str, str | None]:
    """The registry of scoreboard columns, in their order, with each one's colour in every plot:
    the feedforward baseline, each entry of CONTROLLERS (its class's `color`), the policy and
    another agent. Evaluate, compare, robustness, tuning and every plot ask it."""
    return {FEEDFORWARD: "tab:gray", **{n: getattr(cls, "color", None) for n, cls in CONTROLLERS.items()},
            POLICY: "tab:blue", AGAINST: "tab:cyan"}


def column_color(name: str) -> str | None:
    """The plot colour of a scoreboard column (None: matplotlib's next)."""
    return columns().get(name)

METRIC_KEYS = ("rms_position_mm", "max_position_mm", "rms_orientation_deg", "tension_min_N", "tension_max_N",
               "slack_time_s", "slack_time_transition_s", "control_effort_N")
_RECORD = ("t", "position_error_mm", "orientation_error_deg", "tension_min_N", "tension_max_N", "slack_time_s",
           "control_effort_N", "tension_N", "residual_limited_time_s", "saturated_time_s")
_METRIC_SAMPLES = ("position_error_mm", "orientation_error_deg", "tension_min_N", "tension_max_N", "slack_time_s",
                   "saturated_time_s", "control_effort_N")  # tracking_metrics' arguments


def held_out_plant_seeds(episodes: int, seed: int, plant_set: str = "test") -> list[int]:
    """`episodes` plant seeds of the test or validation set (training never draws either)."""
    if plant_set not in ("test", "validation"):
        raise ValueError(f"plant set must be 'test' or 'validation' (training never draws either); got {plant_set!r}")
    check_int("episodes", episodes, low=1)
    check_int("seed", seed, low=0)
    lo, hi = PLANT_SEED_SETS[plant_set]
    if (seed + 1) * episodes > hi - lo:  # seed k takes the k-th block of `episodes` plants
        raise ValueError(f"seed {seed} with episodes {episodes} asks for the {plant_set} plants "
                         f"{seed * episodes}..{(seed + 1) * episodes - 1}, but the {plant_set} set holds {hi - lo} "
                         f"(seeds {lo}..{hi - 1}); past that they would repeat plants already scored: need "
                         f"(seed + 1) x episodes <= {hi - lo}")
    return [lo + seed * episodes + i for i in range(episodes)]


def held_out_trajectory_pairs(env_kwargs: dict, episodes: int, seed: int, plant_set: str):
    """(env keywords, trajectory seeds) of a held-out scoreboard: for an env that draws its
    trajectory, test plant i with test trajectory i of the same set (None where the env tracks
    one trajectory, its nominal included)."""
    from cspr_gym.core.distributions import held_out_trajectory_seeds

    if env_kwargs.get("trajectory_distribution") is None or env_kwargs.get("trajectory_nominal"):
        return env_kwargs, None
    return {**env_kwargs, "trajectory_seeds": plant_set}, held_out_trajectory_seeds(episodes, seed, plant_set)


def run_episode(env, policy, plant_seed: int, noise_seed: int, trajectory_seed: int | None = None) -> dict:
    """One episode of `policy` (obs -> action; its reset() is called first if it has one) on the
    plant of `plant_seed` (None: the env's fixed plant) and, for an env with a trajectory
    distribution, the trajectory of `trajectory_seed`."""
    options = {} if plant_seed is None else {"plant_seed": plant_seed}
    if trajectory_seed is not None:
        options["trajectory_seed"] = trajectory_seed
    obs, _ = env.reset(seed=noise_seed, options=options or None)
    if hasattr(policy, "reset"):
        policy.reset()
    rec = {k: [] for k in _RECORD}
    done = False
    reason = None
    while not done:
        obs, _, term, trunc, info = env.step(policy(obs))
        for k in rec:
            rec[k].append(info[k])
        done = term or trunc
        reason = info["termination_reason"]
    out = {k: np.asarray(v) for k, v in rec.items()}
    out["termination_reason"] = reason
    return out


MAX_WORKERS = 256  # processes of one scoreboard's episodes
_FORKED_JOBS: list = []  # in a forked worker, the episodes its pool runs (set by _start_forked_worker)


def default_workers() -> int:
    """One worker process per core this process may use on Linux, where forking a process that
    holds MuJoCo, numba and torch is safe; elsewhere 1 (macOS's system libraries are not safe
    after a fork: give `workers` there at your own risk)."""
    return min(usable_cores(), MAX_WORKERS) if sys.platform.startswith("linux") else 1


def check_workers(workers) -> int:
    """workers: a whole number in [1, MAX_WORKERS]; more than one needs forked processes."""
    check_int("workers", workers, low=1, high=MAX_WORKERS)
    if workers > 1 and "fork" not in multiprocessing.get_all_start_methods():
        raise ValueError(f"workers={workers} runs episodes in forked processes, which this platform cannot "
                         f"make (start methods {multiprocessing.get_all_start_methods()}); give workers=1")
    return int(workers)


def _start_forked_worker(parent: int, jobs: list) -> None:
    """A forked worker's start: it dies with its parent, and holds its pool's jobs (handed over
    at the fork as they are, never pickled; the parent keeps no global of them, so scoreboards
    run at once from several threads each give their workers their own)."""
    global _FORKED_JOBS
    die_with_parent(parent)
    _FORKED_JOBS = jobs


def _forked_episode(i: int) -> dict:
    return run_episode(*_FORKED_JOBS[i])


def run_episodes(jobs: list, workers: int = 1) -> list[dict]:
    """run_episode(env, policy, plant_seed, noise_seed, trajectory_seed) of each job, in order.
    With workers > 1, on that many processes forked from this one: each inherits the envs and
    policies as they are (nothing is pickled but the job's number and its episode's record), and
    an episode depends only on its seeds (each starts with a reset of the env and the policy), so
    the records are the same as one after another in this process (tests/test_classical.py)."""
    return list(iter_episodes(jobs, workers))


def iter_episodes(jobs: list, workers: int = 1):
    """run_episodes' records one by one, in the jobs' order, each as soon as it and those before
    it are done (for a caller that reports as it goes)."""
    workers = min(check_workers(workers), len(jobs))
    if workers <= 1:
        yield from (run_episode(*job) for job in jobs)
        return
    # with fork, a pool's processes are all made at its first submit, each with the initializer's
    # arguments as they are in this process (not pickled)
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"),
                               initializer=_start_forked_worker, initargs=(os.getpid(), list(jobs)))
    try:
        futures = [pool.submit(_forked_episode, i) for i in range(len(jobs))]
        for f in futures:
            yield f.result()  # a worker that dies raises BrokenProcessPool here
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def summary(episodes: list[dict], transition_s: float = 0.0) -> dict:
    """The metrics of a set of episodes, errors pooled over every sample of every episode."""
    pooled = {k: np.concatenate([e[k] for e in episodes]) for k in _RECORD if k not in ("t", "tension_N")}
    return {
        **tracking_metrics(**{k: pooled[k] for k in _METRIC_SAMPLES}),
        "slack_time_transition_s": float(sum(e["slack_time_s"][e["t"] <= transition_s + 1e-9].sum()
                                             for e in episodes)),
        "residual_limited_time_s": float(pooled["residual_limited_time_s"].sum()),
        "terminated_episodes": int(sum(e["termination_reason"] is not None for e in episodes)),
        "per_episode_rms_position_mm": [float(math.sqrt(np.mean(e["position_error_mm"] ** 2))) for e in episodes],
        "per_episode_rms_orientation_deg": [float(math.sqrt(np.mean(e["orientation_error_deg"] ** 2)))
                                            for e in episodes],
        "per_episode_slack_time_s": [float(e["slack_time_s"].sum()) for e in episodes],
    }


def _bootstrap(data: tuple, statistic, seed: int) -> list[float] | None:
    from scipy.stats import bootstrap

    if len(data[0]) < 2:
        return None
    res = bootstrap(data, statistic, paired=True, vectorized=True, axis=-1, n_resamples=9999,
                    confidence_level=0.95, method="BCa", rng=np.random.default_rng(seed))
    lo, hi = res.confidence_interval
    if not (np.isfinite(lo) and np.isfinite(hi)):  # degenerate resamples (e.g. every difference 0)
        res = bootstrap(data, statistic, paired=True, vectorized=True, axis=-1, n_resamples=9999,
                        confidence_level=0.95, method="percentile", rng=np.random.default_rng(seed))
        lo, hi = res.confidence_interval
    return [float(lo), float(hi)]


def compare(a: list[dict], b: list[dict], seed: int = 0) -> dict:
    """Controller A against B on the same episodes: the ratio of their RMS position errors (errors
    pooled over the plants, as rms_position_mm) with its 95% CI, the fraction of plants where A's
    RMS is lower, and the paired difference of slack time summed over the plants with its CI."""
    ssa = np.array([np.sum(e["position_error_mm"] ** 2) for e in a])
    na = np.array([len(e["position_error_mm"]) for e in a], float)
    ssb = np.array([np.sum(e["position_error_mm"] ** 2) for e in b])
    nb = np.array([len(e["position_error_mm"]) for e in b], float)
    sla = np.array([e["slack_time_s"].sum() for e in a])
    slb = np.array([e["slack_time_s"].sum() for e in b])

    def ratio(ssa, na, ssb, nb, axis=-1):
        return np.sqrt((ssa.sum(axis) / na.sum(axis)) / (ssb.sum(axis) / nb.sum(axis)))

    def slack_sum(da, axis=-1):
        return da.sum(axis)

    rms_a, rms_b = np.sqrt(ssa / na), np.sqrt(ssb / nb)
    return {
        "ratio_rms_position": float(ratio(ssa, na, ssb, nb)),
        "ratio_rms_position_ci95": _bootstrap((ssa, na, ssb, nb), ratio, seed),
        "fraction_of_plants_better": float(np.mean(rms_a < rms_b)),
        "slack_time_difference_s": float(np.sum(sla - slb)),
        "slack_time_difference_ci95": _bootstrap((sla - slb,), slack_sum, seed),
        "plants": len(a),
    }


def classical_policy(name: str, env, gains: dict | None = None):
    """A classical controller for `env` (a feedforward env) with its tuned gains, as a policy.
    On an env that draws its trajectory per episode, the controller is made again on each
    episode's reference (its context), with the same gains."""
    traj = env.reference.trajectory.name
    gains = {**default_gains(name, traj), **(gains or {})}
    if getattr(env, "distribution", None) is None:
        return make_controller(name, env.control_context(), **gains)
    return _PerEpisodeController(name, env, gains)


class _PerEpisodeController:
    """A classical controller remade on the env's reference at every reset (drawn trajectories)."""

    def __init__(self, name: str, env, gains: dict):
        self.name, self.env, self.gains = name, env, gains
        self.controller = make_controller(name, env.control_context(), **gains)

    def reset(self):
        """Make the controller on the episode's reference (called after env.reset)."""
        self.controller = make_controller(self.name, self.env.control_context(), **self.gains)

    def __call__(self, obs):
        return self.controller(obs)


# keywords of the residual policy alone: the baseline and every controller column run without them
# (a controller acts with the whole correction bound, not the residual's share of it)
RESIDUAL_KEYWORDS = ("base_controller", "base_controller_kwargs", "residual_scale")


def feedforward_env_kwargs(env_kwargs: dict) -> dict:
    """The same env on the bare analytic baseline: no classical base under the policy, and the
    whole correction bound for the controller that acts on it."""
    return {k: v for k, v in env_kwargs.items() if k not in RESIDUAL_KEYWORDS}


def run_controllers(env_id: str, env_kwargs: dict, names, plant_seeds, noise_seeds, extra=None,
                    trajectory_seeds=None, skipped: dict | None = None, workers: int = 1) -> tuple:
    """Episodes of the feedforward baseline and of the classical controllers `names`, plus any
    `extra` {name: (env, policy)}, on the same plants, noise (and drawn trajectories, one per
    plant, for an env with a trajectory distribution); returns (runs, transition_s). A
    controller that cannot run on this env (an ILC without a table for it) is refused, or, with
    a `skipped` dict given, left out with its reason recorded there. workers: processes for the
    episodes (run_episodes; the same records with any number)."""
    import cspr_gym  # noqa: F401

    check_workers(workers)

    env = gym.make(env_id, **feedforward_env_kwargs(env_kwargs)).unwrapped
    zero = np.zeros(6, np.float32)
    policies = {}
    for name in names:
        if name == FEEDFORWARD:
            policies[name] = (env, lambda obs: zero)
        elif name in CONTROLLERS:
            why = unavailable(name, env)
            if why is None:
                policies[name] = (env, classical_policy(name, env))
            elif skipped is None:
                raise ValueError(f"controller {name!r} cannot run on this env: {why}")
            else:
                skipped[name] = why
        else:
            raise ValueError(f"unknown controller {name!r}; choose from {[FEEDFORWARD, *classical()]}")
    policies.update(extra or {})
    trajs = [None] * len(plant_seeds) if trajectory_seeds is None else list(trajectory_seeds)
    jobs = [(e, pol, s, n, tr) for e, pol in policies.values() for s, n, tr in zip(plant_seeds, noise_seeds, trajs)]
    records, k = run_episodes(jobs, workers), len(plant_seeds)
    runs = {name: records[j * k:(j + 1) * k] for j, name in enumerate(policies)}
    transition_s = env.reference.duration
    env.close()
    return runs, transition_s


def scoreboard(runs: dict, transition_s: float, subject: str | None = None, seed: int = 0) -> dict:
    """Every controller's metrics; the subject (the policy, or each classical controller when
    there is none) against every other controller."""
    out = {"controllers": {name: summary(eps, transition_s) for name, eps in runs.items()}, "comparisons": {}}
    pairs = ([(subject, other) for other in runs if other != subject] if subject is not None else
             [(name, FEEDFORWARD) for name in runs if name != FEEDFORWARD])
    for a, b in pairs:
        out["comparisons"][f"{a}_vs_{b}"] = compare(runs[a], runs[b], seed)
    return out


def format_scoreboard(board: dict) -> str:
    """The metrics as a table with a column per controller, then one line per comparison."""
    names = list(board["controllers"])
    rows = [("",) + tuple(names)]
    for k in METRIC_KEYS:
        rows.append((k,) + tuple(f"{board['controllers'][n][k]:.4g}" for n in names))
    w = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.rjust(w[i]) if i else c.ljust(w[i]) for i, c in enumerate(r)) for r in rows]
    for key, c in board["comparisons"].items():
        ci = c["ratio_rms_position_ci95"]
        sci = c["slack_time_difference_ci95"]
        lines.append(f"{key}: RMS ratio {c['ratio_rms_position']:.3f}"
                     + (f" [95% CI {ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")
                     + f", better on {100 * c['fraction_of_plants_better']:.0f}% of {c['plants']} plants"
                     + f", slack {c['slack_time_difference_s']:+.3f} s"
                     + (f" [{sci[0]:+.3f}, {sci[1]:+.3f}]" if sci else ""))
    return "\n".join(lines)


def _condition_kwargs(condition: str) -> dict:
    """The env keywords of an error-budget condition (cspr_gym.plant.config.CONDITION_SOURCES)."""
    flags = condition_flags(condition)
    return {"fidelity": "ideal"} if flags is None else flags


def controller_budget(trajectory: str, trajectory_params: dict | None, transition_periods: int, periods: int,
                      seed: int | None, conditions=CONDITIONS) -> dict:
    """The error budget of every controller: on the plant of each condition (as `cspr baseline`,
    drawn by `seed`, or the default parameters for None), one episode of each controller through
    the env (observation noise included; errors at the policy rate)."""
    out = {}
    for cond in conditions:
        kwargs = {"trajectory": trajectory, "trajectory_params": trajectory_params,
                  "transition_periods": transition_periods, "periods": periods, **_condition_kwargs(cond)}
        fixed = seed is None or cond == "ideal"
        if seed is None:
            kwargs["randomize"] = False
        elif not fixed:
            kwargs["plant_seeds"] = [seed]
        runs, transition_s = run_controllers("cspr_gym/Tracking-v0", kwargs, (FEEDFORWARD, *classical()),
                                             [None if fixed else seed], [0], skipped={})
        out[cond] = {name: {k: m[k] for k in ("rms_position_mm", "rms_orientation_deg", "slack_time_s")}
                     for name, m in ((n, summary(e, transition_s)) for n, e in runs.items())}
    return out
