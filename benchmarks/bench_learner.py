"""Where the learner's time goes in a training run, and what the levers that need no change to
PPO's arithmetic would take off it: the learner's time per env step is what bounds a training run on the
batched env (bench_train.py: at most (env + learner) / (env / cores + learner) x the dummy run).

PPO as `cspr train` makes it from the config (n_envs in one process, VecNormalize, the config's
torch_threads), after one rollout. Timed per env step, on one core, in rounds taken in turn:
  - the rollout's policy inference: one call of the policy on a batch of n_envs observations
    (the rollout's own), as SB3's collect_rollouts makes it once per step of the vectorised env;
  - the update: PPO.train over that rollout (n_epochs x minibatches), from the same weights,
    optimiser state and minibatch order every time;
  - the rest of a rollout: a dummy rollout's wall time less its env steps and its inferences
    (SB3's rollout buffer, VecNormalize, the callbacks' and the loop's Python);
and with each lever, alone:
  - no_validation: torch.distributions without the checks of their arguments (set_default_validate_args);
  - foreach:       Adam's foreach path (one call over all parameters) instead of one per tensor;
  - branches:      each minibatch's forward and backward pass in the update as two branches at once,
                   the actor's on the main thread and the critic's on a second one (branch_train);
                   they share no parameter, so the gradients are the same bits (timed last, in
                   rounds of its own with none: see LATE_LEVERS);
  - threads:       the inference and the update on as many torch threads as this process has cores (on
                   the batched env its threads are idle during the update);
and three that change the update's last bits, not its arithmetic's meaning:
  - update_threads: the update alone on as many torch threads as cores, the inference on the config's;
  - fused:         Adam's fused CPU kernel (one kernel over all parameters, `fused=True`);
  - fast_tanh:     the policy's tanh by numpy's SIMD tanh in the forward pass, and torch's own
                   tanh_backward of the result in the backward pass (torch's CPU tanh here takes
                   several times as long as numpy's on a minibatch's 256 x 128: the script prints both);
  - all:           update_threads, fused and fast_tanh together;
and one that changes the last bits by fusing the arithmetic:
  - compile:       torch.compile (inductor, C++ on the CPU) of the policy's two MLPs, in place; its
                   first update and first inference compile (some seconds), which the medians of the
                   rounds leave out.
For each lever: its inference and update times, and whether the weights after its update are the
unlevered update's bit for bit. Then the bound of bench_train.py on these cores from this split,
with the learner as it is and with the levers that keep the bits and save time, and the learner's time per
env step that 1.6x would need.

    python benchmarks/bench_learner.py [--config configs/combined.yaml] [--rounds 5] [--calls 300]
"""

from __future__ import annotations

import argparse
import copy
import os
import pathlib
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

LEVERS = ("none", "no_validation", "foreach", "threads", "update_threads", "fused", "fast_tanh", "all", "compile")
# timed after the others, in rounds of its own with none, so that its second thread, which runs torch,
# cannot touch the other levers' rounds. (The thread levers' gain on this 2-core VM varies from run to
# run: update_threads took 59-61 us per env step in some runs and 71-74 in others, 2026-12-24.)
LATE_LEVERS = ("branches",)
_PARTS = {"all": ("update_threads", "fused", "fast_tanh")}


def branch_train(model, pool) -> None:
    """PPO.train as SB3 2.9.2 computes it, each minibatch's forward and backward pass in two
    branches at once: the actor's (its log-probabilities, entropy and clipped surrogate loss) on
    this thread and the critic's (its values and value loss) on `pool`'s one worker, each on the
    config's torch threads. The two share no parameter (separate pi and vf networks, a features
    extractor without parameters), and a sum's backward passes its gradient to each term as it
    is, so every parameter gets the gradient that `loss.backward()` of the sum gives it, bit for
    bit; the norm clipping and Adam's step follow, on both branches' gradients, as in SB3."""
    import torch as th
    import torch.nn.functional as F

    policy = model.policy
    if any(p.requires_grad for p in policy.features_extractor.parameters()) or not policy.share_features_extractor:
        raise ValueError("branch_train: the policy's features extractor has parameters, or pi and vf have one each")
    if model.clip_range_vf is not None or model.target_kl is not None:
        raise ValueError("branch_train: only PPO without clip_range_vf and target_kl")
    policy.set_training_mode(True)
    model._update_learning_rate(policy.optimizer)
    clip_range = model.clip_range(model._current_progress_remaining)

    def critic(rollout_data, features):
        values = policy.value_net(policy.mlp_extractor.forward_critic(features)).flatten()
        value_loss = F.mse_loss(rollout_data.returns, values)
        (model.vf_coef * value_loss).backward()
        return value_loss.item()

    for _ in range(model.n_epochs):
        for rollout_data in model.rollout_buffer.get(model.batch_size):
            policy.optimizer.zero_grad()
            features = policy.extract_features(rollout_data.observations, policy.pi_features_extractor)
            value_part = pool.submit(critic, rollout_data, features)
            distribution = policy._get_action_dist_from_latent(policy.mlp_extractor.forward_actor(features))
            log_prob = distribution.log_prob(rollout_data.actions)
            entropy = distribution.entropy()
            advantages = rollout_data.advantages
            if model.normalize_advantage and len(advantages) > 1:
                advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
            ratio = th.exp(log_prob - rollout_data.old_log_prob)
            clipped = advantages * th.clamp(ratio, 1 - clip_range, 1 + clip_range)
            policy_loss = -th.min(advantages * ratio, clipped).mean()
            policy_loss.item(), th.mean((th.abs(ratio - 1) > clip_range).float()).item()  # SB3's logging, timed too
            entropy_loss = -th.mean(entropy) if entropy is not None else -th.mean(-log_prob)
            entropy_loss.item()
            with th.no_grad():
                log_ratio = log_prob - rollout_data.old_log_prob
                th.mean((th.exp(log_ratio) - 1) - log_ratio).cpu().numpy()
            (policy_loss + model.ent_coef * entropy_loss).backward()
            value_part.result()
            th.nn.utils.clip_grad_norm_(policy.parameters(), model.max_grad_norm)
            policy.optimizer.step()
        model._n_updates += 1


def _numpy_tanh():
    """An nn.Module that computes tanh with numpy in the forward pass (zero-copy on a contiguous
    float32 CPU tensor) and differentiates it with torch's own tanh_backward of the result, as
    torch's autograd does for torch.tanh."""
    import torch

    class _F(torch.autograd.Function):
        @staticmethod
        def forward(ctx, x):
            y = torch.from_numpy(np.tanh(x.detach().contiguous().numpy()))
            ctx.save_for_backward(y)
            return y

        @staticmethod
        def backward(ctx, grad):
            (y,) = ctx.saved_tensors
            return torch.ops.aten.tanh_backward(grad, y)

    class NumpyTanh(torch.nn.Module):
        def forward(self, x):
            return _F.apply(x)

    return NumpyTanh


class _Lever:
    """One lever on for a block, off after it."""

    def __init__(self, model, name: str, cores: int):
        self.model, self.name, self.cores = model, name, cores
        self.parts = _PARTS.get(name, (name,))
        self.update_threads = cores if "update_threads" in self.parts else None

    def __enter__(self):
        import torch

        self._threads = torch.get_num_threads()
        self._validate = torch.distributions.Distribution._validate_args
        self._tanh = []  # (sequential, index, module) of each tanh swapped
        if "no_validation" in self.parts:
            torch.distributions.Distribution.set_default_validate_args(False)
        if "threads" in self.parts:
            torch.set_num_threads(self.cores)
        if "compile" in self.parts:  # in place: the state dict's keys stay the policy's
            self.model.policy.mlp_extractor.compile()
        if "fast_tanh" in self.parts:
            fast = _numpy_tanh()
            for seq in self.model.policy.mlp_extractor.modules():
                if isinstance(seq, torch.nn.Sequential):
                    for i, m in enumerate(seq):
                        if isinstance(m, torch.nn.Tanh):
                            self._tanh.append((seq, i, m))
                            seq[i] = fast()
        return self

    def __exit__(self, *exc):
        import torch

        torch.set_num_threads(self._threads)
        torch.distributions.Distribution.set_default_validate_args(self._validate)
        for seq, i, m in self._tanh:
            seq[i] = m
        if "compile" in self.parts:
            self.model.policy.mlp_extractor._compiled_call_impl = None  # eager again

    def set_groups(self):
        """Adam's path for this lever, set after the optimiser's state is loaded (load_state_dict
        brings back the saved groups' foreach and fused along with their hyperparameters)."""
        for g in self.model.policy.optimizer.param_groups:
            g["foreach"] = True if "foreach" in self.parts else None
            g["fused"] = True if "fused" in self.parts else None


def _weights(model):
    import torch

    return torch.cat([p.detach().flatten() for p in model.policy.parameters()])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", default="configs/combined.yaml")
    ap.add_argument("--rounds", type=int, default=5, help="rounds of each timing, taken in turn (default 5)")
    ap.add_argument("--calls", type=int, default=300, help="policy calls timed in a round (default 300)")
    args = ap.parse_args()
    if args.rounds < 1:
        raise SystemExit(f"--rounds must be a whole number >= 1; got {args.rounds}")
    if args.calls < 1:
        raise SystemExit(f"--calls must be a whole number >= 1; got {args.calls}")
    import torch
    from bench_train import _build, amdahl_bound, learner_needed, split

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    s = split(args.config, 1)  # a dummy rollout: env, update and the rest, timed inside it
    model, venv = _build(args.config, "dummy")
    per_rollout = model.n_steps * model.n_envs
    model.learn(per_rollout)  # one rollout in the buffer, the update's starting point after it
    obs = torch.as_tensor(model.rollout_buffer.observations[: args.calls].reshape(-1, model.n_envs,
                                                                                   *venv.observation_space.shape))
    start = (copy.deepcopy(model.policy.state_dict()), copy.deepcopy(model.policy.optimizer.state_dict()))

    def update(lever: _Lever) -> float:
        model.policy.load_state_dict(start[0])
        # a copy: load_state_dict keeps the state's own tensors, which the update changes in place
        model.policy.optimizer.load_state_dict(copy.deepcopy(start[1]))
        lever.set_groups()
        np.random.seed(0)  # the rollout buffer's minibatch order
        threads = torch.get_num_threads()
        if lever.update_threads:
            torch.set_num_threads(lever.update_threads)
        # the critic's thread of the branches lever lives for its update only, so no second thread
        # that ran torch is alive in another lever's update (see LATE_LEVERS)
        pool = ThreadPoolExecutor(1) if "branches" in lever.parts else None
        t0 = time.perf_counter()
        if pool is not None:
            branch_train(model, pool)
        else:
            model.train()
        dt = time.perf_counter() - t0
        if pool is not None:
            pool.shutdown()
        torch.set_num_threads(threads)
        return dt

    def inference() -> float:
        t0 = time.perf_counter()
        with torch.no_grad():
            for batch in obs:
                model.policy(batch)
        return (time.perf_counter() - t0) / len(obs)

    times = {lever: {"update": [], "inference": []} for lever in LEVERS}
    bits = {}
    for _ in range(args.rounds):
        for lever in LEVERS:
            with _Lever(model, lever, cores) as on:
                times[lever]["inference"].append(inference())
                times[lever]["update"].append(update(on))
                bits.setdefault(lever, _weights(model))
    late = {lever: {"update": [], "inference": []} for lever in ("none", *LATE_LEVERS)}
    for _ in range(args.rounds):
        for lever in late:
            with _Lever(model, lever, cores) as on:
                late[lever]["inference"].append(inference())
                late[lever]["update"].append(update(on))
                if lever != "none":
                    bits.setdefault(lever, _weights(model))
    venv.close()
    n = s["steps"]
    infer_us = {k: 1e6 * float(np.median(v["inference"])) / model.n_envs for k, v in times.items()}
    update_us = {k: 1e6 * float(np.median(v["update"])) / per_rollout for k, v in times.items()}
    env_us = 1e6 * s["env_s"] / n
    other_us = 1e6 * s["rest_s"] / n - infer_us["none"]  # the rollout's rest less its inferences
    print(f"{args.config}; {cores} cores; n_envs {model.n_envs}, {per_rollout} env steps a rollout, "
          f"torch threads {torch.get_num_threads()}; medians of {args.rounds} rounds")
    print(f"a dummy rollout, per env step: env {env_us:.0f} us, update {1e6 * s['update_s'] / n:.0f} us, "
          f"rest {1e6 * s['rest_s'] / n:.0f} us (of which policy inference {infer_us['none']:.0f} us, "
          f"buffer, normalisation and the loop {other_us:.0f} us)")
    print(f"{'lever':>14} {'inference':>10} {'update':>8} {'learner':>8} {'saved':>6}  weights after the update")
    print(f"{'':>14} {'us/step':>10} {'us/step':>8} {'us/step':>8} {'us':>6}")
    learner = {k: infer_us[k] + update_us[k] + other_us for k in LEVERS}
    for k in LATE_LEVERS:  # its saving against the none of its own rounds, taken off the table's none
        med = {j: {part: 1e6 * float(np.median(late[j][part])) / div for part, div in
                   (("inference", model.n_envs), ("update", per_rollout))} for j in ("none", k)}
        infer_us[k] = infer_us["none"] + med[k]["inference"] - med["none"]["inference"]
        update_us[k] = update_us["none"] + med[k]["update"] - med["none"]["update"]
        learner[k] = infer_us[k] + update_us[k] + other_us
    rows = (*LEVERS, *LATE_LEVERS)
    for k in rows:
        same = "the unlevered update's" if k == "none" else (
            "equal bit for bit" if torch.equal(bits[k], bits["none"]) else
            f"differ (largest {float((bits[k] - bits['none']).abs().max()):.1e})")
        print(f"{k:>14} {infer_us[k]:>10.0f} {update_us[k]:>8.0f} {learner[k]:>8.0f} "
              f"{learner['none'] - learner[k]:>6.0f}  {same}")
    late_none = 1e6 * float(np.median(late["none"]["update"])) / per_rollout
    print(f"({', '.join(LATE_LEVERS)}: timed after the others, in {args.rounds} rounds of its own with none, "
          f"whose update took {late_none:.0f} us per env step there; the row is its saving against that none, "
          "taken off the none above)")
    kept = [k for k in rows[1:] if torch.equal(bits[k], bits["none"]) and learner[k] < learner["none"]]
    best = learner["none"] - sum(learner["none"] - learner[k] for k in kept)

    def bound(learner_us: float) -> float:
        return amdahl_bound(env_us, learner_us, cores)

    need = learner_needed(env_us, cores)
    print(f"bound on {cores} cores with this env (bench_train.py's Amdahl): {bound(learner['none']):.2f}x with the "
          f"learner as it is ({learner['none']:.0f} us), {bound(best):.2f}x with the levers that keep the bits and "
          f"save time ({', '.join(kept) or 'none'}: {best:.0f} us); 1.6x needs the learner at {need:.0f} us per "
          "env step at most")
    print(f"with every lever that changes only the last bits (all: {', '.join(_PARTS['all'])}): "
          f"{bound(learner['all']):.2f}x ({learner['all']:.0f} us)")
    x = torch.randn(model.batch_size, 128)
    fast = _numpy_tanh()()
    tanh_us = {}
    for name, f in (("torch.tanh", torch.tanh), ("numpy's tanh", fast)):
        f(x)
        t0 = time.perf_counter()
        for _ in range(args.calls):
            f(x)
        tanh_us[name] = 1e6 * (time.perf_counter() - t0) / args.calls
    print(f"tanh of a {model.batch_size} x 128 float32 batch on {torch.get_num_threads()} torch thread(s): "
          + ", ".join(f"{k} {v:.1f} us" for k, v in tanh_us.items())
          + f"; largest difference {float((fast(x) - torch.tanh(x)).abs().max()):.1e}")


if __name__ == "__main__":
    main()
