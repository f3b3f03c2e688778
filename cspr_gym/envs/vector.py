"""The batched env: N copies of the tracking env stepped together, spread over the machine's
cores by threads.

Each copy's step is a short stretch of Python (the drive set-points, the observation, the
reward) around the compiled drive loop, which runs MuJoCo's mj_step with the GIL released
(`cspr_gym.plant.drive_loop`, numba `nogil`). So threads overlap one copy's physics with
another's Python, and on two cores the physics of two copies runs at once. Each thread steps a
fixed set of copies in order, and every copy is the single env itself, so the batched env
equals N single envs bit for bit (tests/test_vector.py): same keywords, spaces, reward terms,
info, termination, seeding (`reset(seed=s)` seeds copy i with s + i) and autoreset
(Gymnasium's NEXT_STEP: the step after a copy's episode ends resets it, with reward 0).

    gym.make_vec("cspr_gym/Combined-v0", num_envs=8, vectorization_mode="vector_entry_point",
                 base_controller="task_pi")

`cspr_gym.training.runs.ThreadedVecEnv` is the same stepping for Stable-Baselines3 (`vec_env:
batched` in a config); this module imports no learning library.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.vector.utils import concatenate

from cspr_gym.core.errors import check_int, short_repr
from cspr_gym.core.files import physical_memory
from cspr_gym.envs.tracking import CsprTrackingEnv

MAX_ENVS = 1024  # copies of one batched env (each holds its own MuJoCo model and tables)
TABLE_ROW_BYTES = 900  # what one drive step of a copy's reference tables holds (measured: 880 bytes)
MEMORY_SHARE = 0.25  # the batch's tables may take at most this share of the machine's memory


def check_batch_memory(num_envs: int, rows: int) -> None:
    """Refuse copies x episode length whose tables would exceed MEMORY_SHARE of the machine's
    memory, before the second copy is made (each copy alone is bounded by MAX_TABLE_ROWS)."""
    total, memory = num_envs * rows * TABLE_ROW_BYTES, physical_memory()
    if memory is not None and total > MEMORY_SHARE * memory:
        raise ValueError(f"num_envs={num_envs} copies of an episode of {rows:,} drive steps need about "
                         f"{total / 2**30:.1f} GiB of reference tables, over {MEMORY_SHARE:.0%} of this machine's "
                         f"{memory / 2**30:.1f} GiB: fewer copies or a shorter episode (periods)")


def default_threads(num_envs: int) -> int:
    """One thread per core this process may use, at most one per copy."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(num_envs, cores))


class Stepper:
    """Runs fn(i) for every copy i, thread k taking copies k, k + T, k + 2T, ... in order: a
    fixed split, so a copy is always stepped by the same code in the same order."""

    def __init__(self, num_envs: int, n_threads: int):
        self.groups = [list(range(k, num_envs, n_threads)) for k in range(n_threads)]
        self.pool = ThreadPoolExecutor(n_threads - 1, thread_name_prefix="cspr-vector") if n_threads > 1 else None

    def run(self, fn) -> None:
        """fn(i) for every copy, the groups at once; a copy's exception is raised here."""
        if self.pool is None:
            for i in self.groups[0]:
                fn(i)
            return
        futures = [self.pool.submit(lambda g=g: [fn(i) for i in g]) for g in self.groups[1:]]
        try:
            for i in self.groups[0]:  # the calling thread steps the first group: one wake-up fewer
                fn(i)
        finally:
            for f in futures:
                f.result()  # re-raises a copy's exception (a bad action, say) here

    def close(self) -> None:
        """End the threads (again is harmless)."""
        if self.pool is not None:
            self.pool.shutdown(wait=True)
            self.pool = None


class CsprVectorEnv(SyncVectorEnv):
    """N tracking envs stepped by threads over the cores; otherwise Gymnasium's SyncVectorEnv
    (its reset, autoreset and info merging), so it can replace `vectorization_mode="sync"`.

    num_envs: copies (1 to 1024); n_threads: threads (default: one per core, at most num_envs);
    autoreset_mode: Gymnasium's (NEXT_STEP by default, as SyncVectorEnv); every other keyword
    is the single env's, given to each copy. `reset(options={"plant_seed": [s_0, ..., s_N-1]})`
    gives each copy its plant (an int gives all copies the same one)."""

    def __init__(self, num_envs: int = 1, n_threads: int | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP, **env_kwargs):
        check_int("num_envs", num_envs, low=1, high=MAX_ENVS)
        if n_threads is not None:
            check_int("n_threads", n_threads, low=1, high=num_envs)
        first = CsprTrackingEnv(**env_kwargs)  # checks every keyword, and sizes one copy's tables
        check_batch_memory(num_envs, len(first.table.t))
        fns = [lambda: first] + [lambda: CsprTrackingEnv(**env_kwargs) for _ in range(num_envs - 1)]
        super().__init__(fns, copy=True, autoreset_mode=autoreset_mode)
        self._stepper = Stepper(num_envs, n_threads or default_threads(num_envs))
        self._results: list = [None] * num_envs

    def _check_actions(self, actions) -> np.ndarray:
        """The batch of actions, refused as a whole (before any copy steps) unless real numbers of
        shape (num_envs, 6), finite and in [-1, 1]."""
        arr = np.asarray(actions)
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"actions must be real numbers (float or int); got {short_repr(actions)} of dtype "
                             f"{arr.dtype}")
        if arr.shape != (self.num_envs, 6):
            raise ValueError(f"actions must have shape (num_envs, 6) = ({self.num_envs}, 6); got {arr.shape}")
        bad = ~(np.abs(arr.astype(np.float64)) <= 1.0).all(axis=1)  # True for NaN too
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            what = "finite" if not np.isfinite(arr[i]).all() else "in the action space [-1, 1]^6"
            raise ValueError(f"actions of copies {np.flatnonzero(bad).tolist()[:10]} must be {what}; copy {i} got "
                             f"{arr[i].tolist()} (no copy was stepped)")
        if self.autoreset_mode == AutoresetMode.DISABLED and self._autoreset_envs.any():
            raise RuntimeError(f"step() with autoreset_mode DISABLED while copies "
                               f"{np.flatnonzero(self._autoreset_envs).tolist()[:10]} have ended their episodes; "
                               "reset them first (options={'reset_mask': ...}); no copy was stepped")
        return arr

    def _per_copy(self, name: str, value) -> list:
        """A reset option given once for all copies, or as a list of one per copy."""
        if isinstance(value, (list, tuple, np.ndarray)):
            if len(value) != self.num_envs:
                raise ValueError(f"options[{name!r}] must be one seed or a list of num_envs = {self.num_envs} "
                                 f"seeds; got {len(value)}: {short_repr(value)}")
            return list(value)
        return [value] * self.num_envs

    def _check_reset(self, seed, options):
        """(seeds, options of each copy, mask): every argument of reset checked for every copy
        before any copy is reset, so a refused reset leaves them all as they were."""
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            check_int("seed", seed, low=0)
            seeds = [int(seed) + i for i in range(self.num_envs)]
        elif isinstance(seed, (list, tuple, np.ndarray)):
            if len(seed) != self.num_envs:
                raise ValueError(f"seed must be one seed or a list of num_envs = {self.num_envs}; got "
                                 f"{short_repr(seed)}")
            seeds = [None if s is None else check_int(f"seed[{i}]", s, low=0) for i, s in enumerate(seed)]
        else:
            raise ValueError(f"seed must be None, a whole number >= 0 or a list of num_envs = {self.num_envs}; got "
                             f"{short_repr(seed)}")
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"reset options must be a dict or None; got {short_repr(options)}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(self.num_envs, np.bool_)
        else:
            arr = np.asarray(mask)
            if arr.shape != (self.num_envs,) or arr.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be {self.num_envs} booleans, one per copy; got "
                                 f"{short_repr(mask)} (shape {arr.shape}, dtype {arr.dtype})")
            if not arr.any():
                raise ValueError("options['reset_mask'] resets no copy; set at least one True")
            mask = arr.copy()
        columns = {k: self._per_copy(k, v) for k, v in options.items() if k in ("plant_seed", "trajectory_seed")}
        per_copy = []
        for i in range(self.num_envs):
            one = {**options, **{k: col[i] for k, col in columns.items()}}
            try:
                per_copy.append(self.envs[i].unwrapped.check_reset_options(one) if mask[i] else None)
            except ValueError as e:
                raise ValueError(f"copy {i}: {e} (no copy was reset)") from None
        return seeds, per_copy, mask

    def reset(self, *, seed=None, options=None):
        """As SyncVectorEnv.reset (seed s gives copy i the seed s + i; options['reset_mask']
        resets only some copies); options['plant_seed'] and ['trajectory_seed'] may also be
        lists, one seed per copy. Checked as a whole first: a refused reset resets no copy."""
        seeds, per_copy, mask = self._check_reset(seed, options)
        infos = {}
        for i in np.flatnonzero(mask):
            self._env_obs[i], info = self.envs[i].reset(seed=seeds[i], options=per_copy[i] or None)
            infos = self._add_info(infos, info, i)
        self._terminations[mask] = self._truncations[mask] = self._autoreset_envs[mask] = False
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        return self._observations.copy(), infos

    def step(self, actions):
        """Every copy's step at once (NEXT_STEP: a copy whose episode ended is reset instead)."""
        actions = self._check_actions(actions)
        next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
        same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        results = self._results

        def one(i):
            if next_step and self._autoreset_envs[i]:
                obs, info = self.envs[i].reset()
                results[i] = (obs, 0.0, False, False, info, None)
                return
            if self.autoreset_mode == AutoresetMode.DISABLED:
                assert not self._autoreset_envs[i], f"{self._autoreset_envs=}"
            obs, reward, terminated, truncated, info = self.envs[i].step(actions[i])
            final = None
            if same_step and (terminated or truncated):
                final = {"final_obs": obs, "final_info": info}
                obs, info = self.envs[i].reset()
            results[i] = (obs, reward, terminated, truncated, info, final)

        self._stepper.run(one)
        infos = {}
        for i, (obs, reward, terminated, truncated, info, final) in enumerate(results):
            self._env_obs[i] = obs
            self._rewards[i], self._terminations[i], self._truncations[i] = reward, terminated, truncated
            if final is not None:
                infos = self._add_info(infos, final, i)
            infos = self._add_info(infos, info, i)
        self._observations = concatenate(self.single_observation_space, self._env_obs, self._observations)
        self._autoreset_envs = np.logical_or(self._terminations, self._truncations)
        return (self._observations.copy(), np.copy(self._rewards), np.copy(self._terminations),
                np.copy(self._truncations), infos)

    def close_extras(self, **kwargs):
        """Close the copies and end the threads."""
        self._stepper.close()
        super().close_extras(**kwargs)
