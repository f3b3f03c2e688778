"""MuJoCo's own batching (mujoco.rollout, the installed MuJoCo's multi-threaded rollouts of many
models and states) beside the batched env, side by side in one run: the measurement the batched
env's design was to be chosen by.

What mujoco.rollout can and cannot carry: it steps each copy's model from a state, open loop,
with controls given in advance. The drive loop changes, every drive step (every n_substeps
physics steps): the actuators' controls (from the drive's measured state), the cables' elastic
bias (actuator_biasprm, a *model* field, from the paid-out length) and the swivel pulleys'
mocap quaternions. A rollout call cannot change the model between its steps, so a drive loop on
rollout is one call per drive step for all copies, with the drive's work between calls. This
script times what such a loop could at best be, with no drive work at all, and the open-loop
best case, against the batched env that does all of the work:
  - batched env:           CsprVectorEnv's step of N copies (drive loop, observation, reward),
                           small random actions; on T threads (T: the cores) and on one;
  - rollout per drive step: mujoco.rollout of the N copies' models, one call of n_substeps steps
                           per drive step (drive_steps calls per env step), the controls frozen,
                           each call starting from the last one's state; on T threads and on one;
  - rollout per env step:  one call of drive_steps x n_substeps steps per env step (open loop:
                           what MuJoCo's batching makes when nothing has to happen in between);
  - raw mj_step:           the same physics by mj_step, one copy after another on this thread;
all in rounds taken in turn (the host's load moves within seconds), medians of the rounds, as env
steps per second of all copies together. First, a check that the rollout times the env's physics:
one env step's substeps of copy 0 by rollout against mj_step from the same state and controls.

    python benchmarks/bench_mujoco_rollout.py [--env-id cspr_gym/Combined-v1] [--num-envs 8] [--rounds 20]
                                              [--round-steps 50]
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import mujoco
import numpy as np
from mujoco import rollout

import cspr_gym  # noqa: F401  (registers the ids)
from cspr_gym.envs.vector import CsprVectorEnv

FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
CTRL = mujoco.mjtState.mjSTATE_CTRL.value


class RawLoop:
    """The N copies' physics by mj_step on this thread, one copy after another, drive_steps x
    n_substeps steps per env step from the same states and controls as RolloutLoop: the bare
    physics on one core."""

    def __init__(self, models, datas, nstep: int):
        self.models, self.nstep = list(models), nstep
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.start = []
        for m, d, src in zip(self.models, self.datas, datas):
            s = np.empty(mujoco.mj_stateSize(m, FULL))
            mujoco.mj_getState(m, src, s, FULL)
            self.start.append(s)
            d.ctrl[:] = src.ctrl
        self.restart()

    def restart(self) -> None:
        for m, d, s in zip(self.models, self.datas, self.start):
            mujoco.mj_setState(m, d, s, FULL)

    def step(self, env_steps: int) -> None:
        for _ in range(env_steps):
            for m, d in zip(self.models, self.datas):
                mujoco.mj_step(m, d, nstep=self.nstep)

    def finite(self) -> bool:
        return all(np.isfinite(d.qpos).all() for d in self.datas)

    def close(self) -> None:
        pass


class RolloutLoop:
    """The N copies' physics on mujoco.rollout: `calls` calls of `nstep` steps per env step, each
    from the last call's final state, with the copies' controls as they were at the start."""

    def __init__(self, models, datas, nthread: int, nstep: int, calls: int):
        self.models, self.nstep, self.calls = list(models), nstep, calls
        n = len(self.models)
        m = self.models[0]
        self.scratch = [mujoco.MjData(m) for _ in range(max(1, nthread))]
        self.pool = rollout.Rollout(nthread=nthread)
        self.state0 = np.empty((n, mujoco.mj_stateSize(m, FULL)))
        for i, (mi, di) in enumerate(zip(self.models, datas)):
            mujoco.mj_getState(mi, di, self.state0[i], FULL)
        self.start = self.state0.copy()  # each round starts here (restart): the controls stay those of this state
        ctrl = np.stack([d.ctrl.copy() for d in datas])
        self.control = np.ascontiguousarray(np.repeat(ctrl[:, None, :], nstep, axis=1))
        self.state = np.empty((n, nstep, self.state0.shape[1]))
        self.sensordata = np.empty((n, nstep, m.nsensordata))

    def step(self, env_steps: int) -> None:
        for _ in range(env_steps * self.calls):
            self.pool.rollout(self.models, self.scratch, self.state0, self.control, control_spec=CTRL,
                              skip_checks=True, nstep=self.nstep, state=self.state, sensordata=self.sensordata)
            self.state0[...] = self.state[:, -1]

    def restart(self) -> None:
        self.state0[...] = self.start

    def finite(self) -> bool:
        return bool(np.isfinite(self.state0).all())

    def close(self) -> None:
        self.pool.close()


def _check(env) -> float:
    """max |state difference| after one env step's substeps of env's copy: rollout against mj_step."""
    m, d = env.model, env.data
    substeps = env.drive_steps * env.plant.n_substeps
    state0 = np.empty(mujoco.mj_stateSize(m, FULL))
    mujoco.mj_getState(m, d, state0, FULL)
    ctrl = d.ctrl.copy()
    with rollout.Rollout(nthread=0) as pool:
        states, _ = pool.rollout(m, mujoco.MjData(m), state0[None], np.repeat(ctrl[None, None], substeps, axis=1))
    d2 = mujoco.MjData(m)
    mujoco.mj_setState(m, d2, state0, FULL)
    d2.ctrl[:] = ctrl
    mujoco.mj_step(m, d2, nstep=substeps)
    direct = np.empty_like(state0)
    mujoco.mj_getState(m, d2, direct, FULL)
    return float(np.max(np.abs(states[0, -1] - direct)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-id", default="cspr_gym/Combined-v1")
    ap.add_argument("--num-envs", type=int, default=8, help="copies (default 8)")
    ap.add_argument("--rounds", type=int, default=20, help="rounds, each side once per round (default 20)")
    ap.add_argument("--round-steps", type=int, default=50,
                    help="env steps of every copy per side per round (default 50)")
    args = ap.parse_args()
    for name, value in (("--num-envs", args.num_envs), ("--rounds", args.rounds), ("--round-steps", args.round_steps)):
        if value < 1:
            raise SystemExit(f"{name} must be a whole number >= 1; got {value}")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    n, steps = args.num_envs, args.round_steps
    venvs = {t: CsprVectorEnv(num_envs=n, n_threads=t, **gym.spec(args.env_id).kwargs) for t in sorted({1, cores})}
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (steps, n, 6)).astype(np.float32)
    for v in venvs.values():
        v.reset(seed=0)
        v.step(actions[0])  # compile and start the threads outside the timing
    copies = venvs[cores]._copies
    env0 = copies[0]
    per_drive, drive_steps = env0.plant.n_substeps, env0.drive_steps
    print(f"{args.env_id}: {n} copies, {drive_steps} drive steps of {per_drive} physics steps per env step; "
          f"{cores} cores; MuJoCo {mujoco.__version__}")
    print(f"check: one env step's physics of copy 0, mujoco.rollout against mj_step from the same state and "
          f"controls: max |state difference| {_check(env0):.1e}")
    models, datas = [c.model for c in copies], [c.data for c in copies]
    sides = {}
    for t in sorted({cores, 1}):
        sides[f"batched env, {t} thread(s)"] = ("env", venvs[t])
    for t in sorted({cores, 1}):
        sides[f"rollout per drive step, {t} thread(s)"] = ("physics", RolloutLoop(models, datas, 0 if t == 1 else t,
                                                                                  per_drive, drive_steps))
    for t in sorted({cores, 1}):
        sides[f"rollout per env step, {t} thread(s)"] = ("physics", RolloutLoop(models, datas, 0 if t == 1 else t,
                                                                                per_drive * drive_steps, 1))
    sides["raw mj_step, 1 thread(s)"] = ("physics", RawLoop(models, datas, per_drive * drive_steps))
    for _, side in sides.values():
        if isinstance(side, RolloutLoop):
            side.step(1)  # untimed
    rates = {name: [] for name in sides}
    for _ in range(args.rounds):
        for name, (kind, side) in sides.items():
            if kind == "physics":  # a physics loop: each round from the same states
                side.restart()
            t0 = time.perf_counter()
            if kind == "env":
                for k in range(steps):
                    side.step(actions[k])
            else:
                side.step(steps)
            rates[name].append(n * steps / (time.perf_counter() - t0))
    finite = all(side.finite() for kind, side in sides.values() if kind == "physics")
    for _, side in sides.values():
        side.close()
    ref = float(np.median(rates[f"batched env, {cores} thread(s)"]))
    print(f"medians of {args.rounds} rounds of {steps} env steps of every copy, env steps/s of all copies "
          f"(each round of a rollout from the same states; their last states {'finite' if finite else 'NOT finite'}):")
    for name, r in rates.items():
        med = float(np.median(r))
        q1, q3 = np.percentile(r, [25, 75])
        print(f"  {name:<34} {med:9,.0f} (quartiles {q1:,.0f}-{q3:,.0f}); x batched env on {cores}: {med / ref:.2f}")
    for kind in ("batched env", "rollout per drive step", "rollout per env step"):
        if cores > 1:
            many = float(np.median(rates[f"{kind}, {cores} thread(s)"]))
            one = float(np.median(rates[f"{kind}, 1 thread(s)"]))
            print(f"  {kind}: {cores} threads make {many / one:.2f}x one")


if __name__ == "__main__":
    main()
