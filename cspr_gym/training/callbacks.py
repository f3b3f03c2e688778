"""The training run's callbacks: validation on held-out plants (the whole record, the best
model), resumable checkpoints, and the progress clock. train() makes them (train._callbacks)."""

from __future__ import annotations

import contextlib
import math
import pathlib
import shutil

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import sync_envs_normalization

from cspr_gym.control.controllers import FEEDFORWARD
from cspr_gym.core.atomic import atomic_json, atomic_write
from cspr_gym.training.agent_files import (
    NormStats,
    read_manifest,
    replace_folder,
    save_agent,
    staging_folder,
)
from cspr_gym.training.algorithms import ActingPolicy
from cspr_gym.training.runs import (
    EVALUATIONS,
    PROGRESS,
    VALIDATION_NOISE_SEED,
    make_env,
    read_evaluations,
    save_checkpoint,
)


def validation_episodes(env, n_episodes: int, seed: int, policy_step, normalised_reward: bool):
    """n_episodes episodes of one env, the same plants and noise every time (env seeded with
    `seed`): (returns, lengths, pooled RMS position error, RMS per episode). normalised_reward:
    env is a VecNormalize whose original reward is the one to sum."""
    env.seed(seed)
    obs = env.reset()
    reset = getattr(policy_step, "reset", lambda: None)  # a recurrent policy starts each episode afresh
    reset()
    errors, returns, lengths, per_episode, ret, n = [], [], [], [], 0.0, 0
    while len(returns) < n_episodes:
        obs, reward, done, info = env.step(policy_step(obs))
        errors.append(info[0]["position_error_mm"])
        ret += float(env.get_original_reward()[0] if normalised_reward else reward[0])
        n += 1
        if done[0]:
            returns.append(ret)
            lengths.append(n)
            per_episode.append(math.sqrt(float(np.mean(np.square(errors[-n:])))))
            ret, n = 0.0, 0
            reset()
    return returns, lengths, math.sqrt(float(np.mean(np.square(errors)))), np.asarray(per_episode)


def zero_residual_validation(cfg: dict, feedforward: bool = False):
    """A run's validation episodes (its plants and noise) with a zero residual: its base
    controller alone, or with feedforward=True the analytic baseline; (returns, pooled RMS
    position error, RMS per episode). What a run's validation curve starts from and is a ratio to."""
    from cspr_gym.evaluation.scoreboard import feedforward_env_kwargs

    env_kwargs = cfg["zoo"].get("env_kwargs") or {}
    if feedforward:
        env_kwargs = feedforward_env_kwargs(env_kwargs)
    seed = int(cfg["cspr"]["seed"]) + VALIDATION_NOISE_SEED
    env = make_env(cfg["env_id"], 1, env_kwargs, seed, "dummy", "validation")
    zero = np.zeros((1, 6), np.float32)
    try:
        returns, _, rms, per_episode = validation_episodes(env, cfg["cspr"]["eval_episodes"], seed, lambda obs: zero,
                                                           False)
    finally:
        env.close()
    return returns, rms, per_episode


def best_reward(best: pathlib.Path) -> float:
    """The validation reward of the model best/ holds, as its manifest records it (-inf with no
    complete best/): what a new evaluation must beat. Taken from best/ itself, not from the
    record, so a best/ that a kill left behind the record is rewritten by the next evaluation."""
    try:
        reward = read_manifest(best).get("validation_mean_reward")
    except (OSError, ValueError):
        return -math.inf
    return float(reward) if isinstance(reward, (int, float)) and math.isfinite(reward) else -math.inf


class SaveHold:
    """Whether the run is writing its files (a checkpoint; a validation's best/ and its row of the
    record; progress.json). train._learn's signal handler lets a Ctrl-C or a `kill` that comes
    during a write wait for the write's end (pending), and the write's end raises it. Raised
    inside a write, the interrupt could be lost: torch's zip writer, stopped halfway, raises its
    own error from its __exit__ (a RuntimeError, "unexpected pos"), which replaced the
    KeyboardInterrupt and ended the run with exit 1 and no checkpoint of its step. A write takes
    milliseconds; the rest of a validation (its episodes) stays interruptible at once."""

    def __init__(self):
        self.depth = 0
        self.pending: str | None = None  # the signal that came during a write

    @contextlib.contextmanager
    def __call__(self):
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1
        if self.depth == 0 and self.pending is not None:
            name, self.pending = self.pending, None
            raise KeyboardInterrupt(name)


class Validation(BaseCallback):
    """Every eval_freq env steps: the deterministic policy on the validation plants; the whole
    run's record in eval/evaluations.npz; a new best goes to best/.

    An evaluation that a Ctrl-C or SIGTERM cuts short leaves `cut_short` at its step; the run's
    checkpoint at that step then says so (validation_due), and the resumed run (due=True)
    evaluates that model first, so no step of the evaluation grid is missing from the record."""

    def __init__(self, cfg: dict, out: pathlib.Path, eval_env, clock, due: bool = False, segment: int = 0,
                 hold: SaveHold | None = None):
        super().__init__()
        self.cfg, self.out, self.eval_env, self.clock, self.due = cfg, out, eval_env, clock, bool(due)
        self.hold = hold if hold is not None else SaveHold()  # its writes: whole (SaveHold)
        self.segment = int(segment)  # which segment of the run this is (runs.run_segment)
        self.cs = cfg["cspr"]
        self.noise_seed = int(self.cs["seed"]) + VALIDATION_NOISE_SEED
        self.cut_short = None  # the step of an evaluation begun and not yet in the record

    def _episodes(self, env, policy_step, normalised_reward: bool):
        return validation_episodes(env, self.cs["eval_episodes"], self.noise_seed, policy_step, normalised_reward)

    def _init_callback(self):
        self.record = {k: list(v) for k, v in read_evaluations(self.out).items()}
        self.best = best_reward(self.out / "best")
        # the feedforward baseline on the same plants and noise (a classical base's own env with
        # a zero action would be that base, not the baseline)
        _, self.baseline_rms, self.baseline_episodes = zero_residual_validation(self.cfg, feedforward=True)
        base = (self.cfg["zoo"].get("env_kwargs") or {}).get("base_controller", FEEDFORWARD)
        if base != FEEDFORWARD and not self.record.get("timesteps"):  # the base alone: where a curve starts from
            _, base_rms, _ = zero_residual_validation(self.cfg)
            print(f"validation of the base controller {base!r} alone (a zero residual): RMS ratio to the baseline "
                  f"{base_rms / self.baseline_rms:.3f}", flush=True)
        self.every = max(1, self.cs["eval_freq"] // int(self.cfg["zoo"].get("n_envs", 1)))

    def _on_training_start(self) -> None:
        steps = self.record.get("timesteps", [])
        if self.due and (not steps or int(steps[-1]) != int(self.num_timesteps)):
            self.validate()  # the evaluation the last segment's interrupt cut short, of the same model
        self.due = False

    def _on_step(self) -> bool:
        if self.n_calls % self.every == 0:
            self.validate()
        return True

    def validate_last(self) -> None:
        """A run stopped by its wall time ends off the evaluation grid: its last model is
        validated too (once), so `cspr ship` can take the model at the end of the budget."""
        steps = self.record.get("timesteps", [])
        if self.model is not None and (not steps or int(steps[-1]) != int(self.num_timesteps)):
            self.validate()

    def validate(self) -> None:
        """The model now on the validation plants: a row of the record; best/ if it is the best."""
        self.cut_short = int(self.num_timesteps)  # until this step's row is on disk
        sync_envs_normalization(self.training_env, self.eval_env)
        print(f"validation at step {self.num_timesteps}", flush=True)
        returns, lengths, rms, per_episode = self._episodes(self.eval_env, ActingPolicy(self.model), True)
        row = {"timesteps": self.num_timesteps, "segment": self.segment, "wall_time_s": self.clock(),
               "results": returns, "ep_lengths": lengths, "rms_position_mm": rms,
               "ratio_rms_position": rms / self.baseline_rms,
               "ratio_rms_position_episodes": per_episode / self.baseline_episodes}
        mean = float(np.mean(returns))
        self.logger.record("eval/mean_reward", mean)
        self.logger.record("eval/ratio_rms_position", row["ratio_rms_position"])
        with self.hold():  # a signal from here waits for the row to be on disk
            if mean > self.best:  # best/ first, whole: a kill before the record's row re-scores it on resume
                self.best = mean
                best, staged = self.out / "best", staging_folder(self.out / "best")
                try:
                    save_agent(self.model, NormStats.of(self.model.get_vec_normalize_env()), staged,
                               self.cfg["text"], {"num_timesteps": int(self.num_timesteps),
                                                  "validation_mean_reward": mean,
                                                  "validation_ratio_rms_position": row["ratio_rms_position"],
                                                  "wall_time_to_this_model_s": row["wall_time_s"]})
                except BaseException:
                    shutil.rmtree(staged, ignore_errors=True)
                    raise
                replace_folder(staged, best)
            for k, v in row.items():
                self.record.setdefault(k, []).append(v)
            arrays = {k: np.asarray(v) for k, v in self.record.items()}
            atomic_write(str(self.out.joinpath(*EVALUATIONS)), lambda f: np.savez(f, **arrays), binary=True)
            self.cut_short = None
            print(f"validation at step {self.num_timesteps}: reward {mean:.4g}, RMS ratio to the baseline "
                  f"{row['ratio_rms_position']:.3f}{' (best so far)' if mean >= self.best else ''}", flush=True)


class UnstoredStep(BaseCallback):
    """An off-policy learner (SB3's collect_rollouts) counts a step (num_timesteps), then runs
    on_step (the validation among them), then stores the step's transition in its replay buffer.
    A Ctrl-C or SIGTERM in between leaves the count one step ahead of the buffer, and a checkpoint
    of that pair is refused on resume (load_replay_buffer: "the buffer is not this checkpoint's").
    First of the callbacks, this marks each step counted and not yet stored; complete(), after an
    interrupt, stores that step's transition as SB3 would have next (the callbacks' locals are
    this step's), or gives the count back where the interrupt came before the step's on_step."""

    def __init__(self):
        super().__init__()
        self.mark = None  # (num_timesteps, buffer position, full) when the last on_step began

    def _on_step(self) -> bool:
        b = self.model.replay_buffer
        self.mark = (int(self.num_timesteps), int(b.pos), bool(b.full))
        return True

    def complete(self) -> None:
        """The model's count and buffer made one pair again (nothing to do where they are)."""
        model, b = self.model, self.model.replay_buffer
        steps, n = int(model.num_timesteps), int(b.n_envs)
        if self.mark == (steps, int(b.pos), bool(b.full)):
            loc = self.locals
            model._update_info_buffer(loc["infos"], loc["dones"])
            model._store_transition(b, loc["buffer_actions"], loc["new_obs"], loc["rewards"], loc["dones"],
                                    loc["infos"])
            return
        first = self.mark is None and not b.full and int(b.pos) * n == steps - n  # before the segment's 1st on_step
        if first or (self.mark is not None and self.mark[0] == steps - n):
            model.num_timesteps = steps - n


class Checkpoint(BaseCallback):
    """A resumable checkpoint every `every` calls (checkpoint_freq env steps over the envs).

    An off-policy learner calls on_step after counting a step and before storing its transition
    in the replay buffer (SB3's collect_rollouts), so its checkpoint waits for the end of that
    rollout: the buffer it saves then holds exactly the transitions of its step count."""

    def __init__(self, every: int, folder: pathlib.Path, total_timesteps: int, clock, segment: int = 0,
                 hold: SaveHold | None = None):
        super().__init__()
        self.every, self.folder, self.total_timesteps, self.clock = max(1, every), folder, total_timesteps, clock
        self.segment = int(segment)
        self.due = False
        self.hold = hold if hold is not None else SaveHold()  # its writes: whole (SaveHold)

    def _save(self) -> None:
        with self.hold():
            save_checkpoint(self.model, self.model.get_vec_normalize_env(), self.folder, self.total_timesteps,
                            self.clock(), segment=self.segment)

    def _on_step(self) -> bool:
        if self.n_calls % self.every == 0:
            if getattr(self.model, "replay_buffer", None) is not None:
                self.due = True
            else:
                self._save()
        return True

    def _on_rollout_end(self) -> None:
        if self.due:
            self.due = False
            self._save()


class Progress(BaseCallback):
    """progress.json after every rollout, at most every `every_s` seconds (an off-policy learner
    ends a rollout every few env steps): a kill loses at most one rollout or `every_s` of wall time."""

    def __init__(self, out: pathlib.Path, clock, every_s: float = 5.0, hold: SaveHold | None = None):
        super().__init__()
        self.path, self.clock, self.every_s, self.last = out / PROGRESS, clock, float(every_s), -math.inf
        self.hold = hold if hold is not None else SaveHold()  # its writes: whole (SaveHold)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        now = self.clock()
        if now - self.last >= self.every_s:
            with self.hold():
                atomic_json({"num_timesteps": int(self.num_timesteps), "wall_time_s": now}, self.path)
            self.last = now


class WallTimeLimit(BaseCallback):
    """Ends learning once the run's active wall time (every segment's) reaches `limit_s`, at the
    end of a rollout: the run then finishes as a completed one (checkpoint, agent, curve)."""

    def __init__(self, clock, limit_s: float):
        super().__init__()
        self.clock, self.limit_s, self.reached = clock, float(limit_s), False

    def _on_step(self) -> bool:
        return not self.reached

    def _on_rollout_end(self) -> None:
        if self.clock() >= self.limit_s:
            self.reached = True


class UpdateGuard(BaseCallback):
    """Whether the learner is in its update: from a rollout's end to the next rollout's start (PPO's
    epochs over the rollout, an off-policy learner's gradient steps). train._learn's signal handler
    lets a Ctrl-C or a `kill` that comes then wait for the update to end (pending): stopped halfway,
    the checkpoint would hold weights, and Adam's moments, updated for some minibatches (some
    parameters) and not others, a state that no run reaches and a resumed one would go on from.
    The next rollout's start raises it; after the run's last update, train._learn reads it. Last in
    the callbacks, so that the others' work at a rollout's end (validation, checkpoints) can still
    be stopped by a signal at once."""

    def __init__(self, hold: SaveHold | None = None):
        super().__init__()
        self.updating = False
        self.pending: str | None = None  # the signal that came during an update
        self.hold = hold if hold is not None else SaveHold()  # the other callbacks' writes (SaveHold)

    def defer(self, name: str) -> bool:
        """Whether a signal that comes now waits (train._learn's handler asks): during the update
        until it ends, during a write of the run's files until that write ends (SaveHold)."""
        if self.updating:
            self.pending = self.pending or name
        elif self.hold.depth:
            self.hold.pending = self.hold.pending or name
        else:
            return False
        return True

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.updating = True

    def _on_rollout_start(self) -> None:
        self.updating = False
        if self.pending is not None:
            raise KeyboardInterrupt(self.pending)
