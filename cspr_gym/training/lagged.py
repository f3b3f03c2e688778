"""PPO with a policy lag of one rollout (`cspr: policy_lag: 1`): each rollout's update runs in a
learner process of its own while the next rollout is collected beside it, with the weights from
before that update, as APPO and Sample Factory run PPO. The collector and the learner then share
no GIL, so a run on the batched env uses both cores of a 2-core machine for most of its time.

The order, with theta_k the weights and Adam's state after k updates and R_k the k-th rollout:

    R_0 collected with theta_0
    R_{k+1} collected with theta_k, beside the learner's update of theta_k on R_k (theta_{k+1})
    after the last rollout: its update, alone (the run learns from every rollout, as PPO does)

So the behaviour policy of each update is one update older than the weights it starts from;
PPO's ratio and clipping are to the behaviour policy's stored log-probabilities, as in any
off-by-one pipeline. Each update is SB3's own PPO.train, in the learner process, on the arrays of
the rollout it is sent (tests/test_lagged.py checks it bit for bit against an in-process
sequence of PPO.train calls). It is another algorithm than plain PPO: not bit for bit the same
run, and it is off by default (policy_lag: 0); docs/benchmarks.md holds the seeds it was
compared on.

`cspr: lag_correction: decoupled` (DecoupledLaggedPPO) corrects for the lag as decoupled PPO does
(Hilton, Cobbe and Schulman 2021, "Batch size-invariance for policy optimization"; AReaL 2025):
the ratio is clipped about the proximal policy, the weights the update starts from (theta_{k+1} for
R_{k+1}), not about the behaviour policy that collected the rollout (theta_k), and each sample's
term is weighted by pi_prox / pi_behav. The objective, with r = pi_theta / pi_prox and A the
advantage normalised per minibatch as PPO normalises it,

    E_behav[ w * min(r A, clip(r, 1 - eps, 1 + eps) A) ],  w = pi_prox / pi_behav (0 above WEIGHT_CAP),

is SB3's own PPO.train on the rollout with its log-probabilities replaced by pi_prox's and each
minibatch's normalised advantages multiplied by w (w > 0 comes out of the min). Plain lagged PPO
(`none`, the default) clips about pi_behav, so a sample that the last update already moved to
the clip's edge gives no gradient from the first epoch on.

The collector's state at any moment is theta_k and R_k (sent, and not yet in theta_k). A
checkpoint saves both (R_k as pending_rollout_STEPS.npz beside the model), and a resumed run
sends R_k to its learner first, so it goes on with the same pipeline; the rollout that was being
collected is dropped, as plain PPO drops it. The learner process ignores Ctrl-C and SIGTERM (its
parent decides), ends when its parent ends (the pipe closes), and is killed if it does not end
when told.
"""

from __future__ import annotations

import contextlib
import io
import multiprocessing as mp
import os
import pathlib
import signal
import time
import traceback

import numpy as np
from stable_baselines3 import PPO

from cspr_gym.core.atomic import atomic_write
from cspr_gym.core.errors import check_int
from cspr_gym.core.files import load_npz
from cspr_gym.training.collector import LeanCollector

ROLLOUT_FIELDS = ("observations", "actions", "rewards", "returns", "episode_starts", "values", "log_probs",
                  "advantages")  # a RolloutBuffer's arrays that PPO's update reads
WEIGHT_CAP = 5.0  # a sample whose pi_prox / pi_behav is above this is left out of the update (AReaL's cap)
POLL_S = 1.0  # how often the collector, waiting for an answer, checks that the learner is alive
STOP_WAIT_S = 10.0  # how long a learner told to end may take before it is killed


def _weighted_advantages(cls):
    """A subclass of the rollout buffer class `cls` whose minibatches carry decoupled PPO's
    advantages: normalised per minibatch as PPO.train normalises them (when the buffer's
    `normalize`), times each sample's behaviour weight `weight` (flattened as the buffer flattens
    its arrays; decouple sets it for each rollout)."""

    def _get_samples(self, batch_inds, env=None):
        samples = cls._get_samples(self, batch_inds, env)
        a = samples.advantages
        if self.normalize and len(a) > 1:  # PPO.train's own normalisation, bit for bit
            a = (a - a.mean()) / (a.std() + 1e-8)
        return samples._replace(advantages=a * self.to_torch(self.weight[batch_inds].flatten()))

    return type(f"Decoupled{cls.__name__}", (cls,), {"_get_samples": _get_samples})


def fill_buffer(buffer, arrays: dict) -> None:
    """A rollout's arrays (ROLLOUT_FIELDS) into `buffer`, which is then full, as collect_rollouts
    leaves it (reset first: the last update flattened its arrays)."""
    buffer.reset()
    for name in ROLLOUT_FIELDS:
        getattr(buffer, name)[...] = arrays[name]
    buffer.full, buffer.pos = True, buffer.buffer_size


def decoupled_buffer(model):
    """`model`'s rollout buffer made anew, once, as decoupled PPO's: of the weighting subclass of
    its class (_weighted_advantages), with the arguments OnPolicyAlgorithm gives it, and with
    PPO.train's advantage normalisation moved into it (`normalize`, the model's
    normalize_advantage, which is then off: the weights multiply the normalised advantages).
    Returns the buffer, which is now model.rollout_buffer."""
    buffer = _weighted_advantages(model.rollout_buffer_class)(
        model.n_steps, model.observation_space, model.action_space, device=model.device, gamma=model.gamma,
        gae_lambda=model.gae_lambda, n_envs=model.n_envs, **model.rollout_buffer_kwargs)
    buffer.normalize, model.normalize_advantage = bool(model.normalize_advantage), False
    model.rollout_buffer = buffer
    return buffer


def decouple(model, buffer) -> dict:
    """Decoupled PPO's rollout (this module's docstring), in place: `buffer` (one that
    decoupled_buffer made) has its log-probabilities (the behaviour policy's) replaced by those of
    `model`'s policy as it is (the proximal policy), and its weights set to pi_prox / pi_behav (0
    above WEIGHT_CAP). Returns what it logs: the behaviour policy's KL from the proximal one
    (E_behav[w - 1 - log w], SB3's estimator of approx_kl, never negative), the largest weight
    and the fraction left out."""
    import torch

    if not hasattr(buffer, "normalize"):
        raise TypeError(f"decouple needs a buffer that decoupled_buffer made; got a {type(buffer).__name__}")
    obs, actions = buffer.observations, buffer.actions
    n = obs.shape[0] * obs.shape[1]
    with torch.no_grad():
        _, log_prob, _ = model.policy.evaluate_actions(
            torch.as_tensor(obs.reshape(n, *obs.shape[2:]), device=model.device),
            torch.as_tensor(actions.reshape(n, *actions.shape[2:]).astype(np.float32, copy=False), device=model.device))
    prox = log_prob.cpu().numpy().reshape(buffer.log_probs.shape).astype(buffer.log_probs.dtype)
    log_w = prox.astype(np.float64) - buffer.log_probs
    weight = np.exp(log_w)
    left_out = weight > WEIGHT_CAP
    weight[left_out] = 0.0
    buffer.log_probs[...] = prox
    buffer.weight = buffer.swap_and_flatten(weight.astype(np.float32))  # (n_steps * n_envs, 1), as log_probs
    return {"train/behaviour_kl": float(np.mean(np.expm1(log_w) - log_w)),  # PPO.train's approx_kl estimator
            "train/behaviour_weight_max": float(weight.max()), "train/behaviour_left_out": float(np.mean(left_out))}


def _learner_main(blob: bytes, seed, torch_threads: int, conn, correction: str = "none", nice: int = 0) -> None:
    """The learner process: the model from its SB3 archive (`blob`, made in memory by the collector,
    never a file), seeded as a new model of that seed is; for each rollout it is sent, PPO.train
    on it (decoupled first when `correction` is 'decoupled') and back the weights, Adam's state,
    the update count and what train() logged. None ends it. nice: added to the process's niceness
    first (0: none), so that the collector's threads come first where both want a core."""
    if nice:
        os.nice(nice)
    for sig in (signal.SIGINT, signal.SIGTERM):  # a Ctrl-C reaches the whole process group: the parent decides
        signal.signal(sig, signal.SIG_IGN)
    try:
        import torch
        from stable_baselines3.common.logger import Logger
        from stable_baselines3.common.utils import set_random_seed

        torch.set_num_threads(torch_threads)
        model = PPO.load(io.BytesIO(blob), device="cpu")
        if seed is not None:
            set_random_seed(seed)  # numpy's generator orders the minibatches
        model.set_logger(Logger(None, []))
        buffer = decoupled_buffer(model) if correction == "decoupled" else model.rollout_buffer
        conn.send(("ready", None))
        while (message := conn.recv()) is not None:
            arrays, progress_remaining = message
            fill_buffer(buffer, arrays)
            model._current_progress_remaining = progress_remaining
            t0 = time.perf_counter()
            if correction == "decoupled":
                for key, value in decouple(model, buffer).items():
                    model.logger.record(key, value)
            model.train()
            logged = [(k, v, model.logger.name_to_excluded.get(k)) for k, v in model.logger.name_to_value.items()]
            model.logger.name_to_value.clear()
            model.logger.name_to_excluded.clear()
            conn.send(("update", ({k: v.clone() for k, v in model.policy.state_dict().items()},
                                  model.policy.optimizer.state_dict(), int(model._n_updates), logged,
                                  time.perf_counter() - t0)))
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the collector ended: so does its learner
    except BaseException:  # noqa: BLE001 (all of it goes back to the collector, which raises it)
        with contextlib.suppress(OSError):
            conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


class LaggedPPO(PPO):
    """SB3's PPO, with learn() run as a one-rollout-lagged pipeline (this module's docstring).
    `pending_rollout`: the rollout sent to the learner and not yet in the model's weights (None:
    the weights have learnt from every rollout); a checkpoint saves it. `hold`: a context manager
    (train's SaveHold) under which the weights and Adam's state are replaced, so that a signal
    never stops the replacement halfway."""

    policy_lag = 1
    lag_correction = "none"  # DecoupledLaggedPPO: "decoupled"
    learner_nice = 0  # added to the learner process's niceness (its timing only: the same updates, bit for bit)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.pending_rollout: tuple[dict, float] | None = None
        self.hold = contextlib.nullcontext
        self.update_seconds: list[float] = []  # each update's seconds in the learner process

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "pending_rollout", "hold", "update_seconds", "_conn", "_learner"]

    # ------------------------------------------------------------------ the learner process

    def _start_learner(self):
        check_int("LaggedPPO.learner_nice", self.learner_nice, low=0, high=19)  # niceness only goes up
        buf = io.BytesIO()
        self.save(buf)  # weights, Adam's state and every setting, as SB3 keeps them
        import torch

        ctx = mp.get_context("spawn")  # never fork a process with torch's and the envs' threads
        ours, theirs = ctx.Pipe()
        learner = ctx.Process(target=_learner_main, args=(buf.getvalue(), self.seed, torch.get_num_threads(), theirs,
                                                           self.lag_correction, self.learner_nice),
                              daemon=True, name="cspr-lagged-learner")
        learner.start()
        theirs.close()  # the learner's end is its own: a learner that ends closes the pipe (EOFError)
        self._conn, self._learner = ours, learner
        kind, _ = self._answer()
        if kind != "ready":
            raise RuntimeError(f"the learner process did not start (it answered {kind!r})")

    def _answer(self):
        """The learner's next message, waited for as long as it lives; an error naming it if it ended or failed."""
        conn, learner = self._conn, self._learner
        while not conn.poll(POLL_S):
            if not learner.is_alive():
                break
        try:
            kind, body = conn.recv()
        except (EOFError, ConnectionError):
            learner.join(timeout=STOP_WAIT_S)
            raise RuntimeError(f"the learner process ended (exit code {learner.exitcode}) before it answered; "
                               "the model keeps the weights of its last update") from None
        if kind == "error":
            raise RuntimeError(f"the learner process failed:\n{body}")
        return kind, body

    def _stop_learner(self) -> None:
        conn, learner = getattr(self, "_conn", None), getattr(self, "_learner", None)
        if learner is None:
            return
        with contextlib.suppress(OSError):
            conn.send(None)
        learner.join(timeout=STOP_WAIT_S)
        if learner.is_alive():  # it ignores SIGTERM (terminate): the parent decides
            learner.kill()
            learner.join()
        conn.close()
        self._conn = self._learner = None

    def _send(self, arrays: dict, progress_remaining: float) -> None:
        self._conn.send((arrays, float(progress_remaining)))
        self.pending_rollout = (arrays, float(progress_remaining))

    def _receive(self) -> None:
        """The pending rollout's update into the model: its weights, Adam's state, its count and its log."""
        _, (policy_state, optimizer_state, n_updates, logged, seconds) = self._answer()
        with self.hold():  # a signal from here waits for the whole state to be in place
            self.policy.load_state_dict(policy_state)
            self.policy.optimizer.load_state_dict(optimizer_state)
            self._n_updates = n_updates
            self.pending_rollout = None
        self.update_seconds.append(seconds)
        for key, value, exclude in logged:
            self.logger.record(key, value, exclude=exclude)

    # ------------------------------------------------------------------ learn

    def learn(self, total_timesteps: int, callback=None, log_interval: int = 1, tb_log_name: str = "PPO",
              reset_num_timesteps: bool = True, progress_bar: bool = False):
        """OnPolicyAlgorithm.learn, with each update in the learner process beside the next rollout."""
        iteration = 0
        total_timesteps, callback = self._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name,
                                                      progress_bar)
        callback.on_training_start(locals(), globals())
        try:
            self._start_learner()
            if self.pending_rollout is not None:  # a checkpoint's: its update beside the first rollout
                self._conn.send(self.pending_rollout)
            while self.num_timesteps < total_timesteps:
                if not self.collect_rollouts(self.env, callback, self.rollout_buffer, n_rollout_steps=self.n_steps):
                    break
                iteration += 1
                self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
                if self.pending_rollout is not None:
                    self._receive()
                if log_interval is not None and iteration % log_interval == 0:
                    self.dump_logs(iteration)
                self._send({name: getattr(self.rollout_buffer, name).copy() for name in ROLLOUT_FIELDS},
                           self._current_progress_remaining)
            if self.pending_rollout is not None:  # the last rollout's update (or the one beside a stopped rollout)
                self._receive()
        finally:
            self._stop_learner()
        callback.on_training_end()
        return self


class DecoupledLaggedPPO(LaggedPPO):
    """LaggedPPO with decoupled PPO's correction for the lag (`cspr: lag_correction: decoupled`;
    this module's docstring)."""

    lag_correction = "decoupled"


class LeanLaggedPPO(LeanCollector, LaggedPPO):
    """LaggedPPO with collector.py's rollouts (`cspr: collector: lean`, the default)."""


class LeanDecoupledLaggedPPO(LeanCollector, DecoupledLaggedPPO):
    """DecoupledLaggedPPO with collector.py's rollouts (`cspr: collector: lean`, the default)."""


# ---------------------------------------------------------------------- a checkpoint's pending rollout


def save_pending_rollout(model, path: pathlib.Path) -> None:
    """A LaggedPPO's pending rollout as an npz of plain arrays, written atomically."""
    arrays, progress_remaining = model.pending_rollout
    atomic_write(str(path), lambda f: np.savez(f, progress_remaining=np.asarray(progress_remaining), **arrays),
                 binary=True)


def load_pending_rollout(model, path: pathlib.Path) -> None:
    """A checkpoint's pending rollout into `model` (a LaggedPPO made for this config): each array's
    shape and dtype checked from its header against the model's rollout buffer before any is read."""
    buffer = model.rollout_buffer
    spec = {name: (getattr(buffer, name).shape, "f") for name in ROLLOUT_FIELDS}
    spec["progress_remaining"] = ((), "f")
    d = load_npz(path, "pending rollout", spec)
    progress = float(d.pop("progress_remaining"))
    if not 0.0 <= progress <= 1.0:
        raise ValueError(f"pending rollout {str(path)!r}: progress_remaining must be in [0, 1]; got {progress!r}")
    model.pending_rollout = ({name: d[name] for name in ROLLOUT_FIELDS}, progress)
