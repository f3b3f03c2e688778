"""The batched env: N copies of the tracking env stepped together, spread over the machine's
cores by threads.

A copy's step is `CsprTrackingEnv.advance`: one compiled call that holds no GIL (the correction
and its ramp, the drive loop with MuJoCo's mj_step, `cspr_gym.plant.drive_loop`, the
observation, the reward, the info's numbers, the base controller's step and the termination
rules, `tracking._advance`). The batch makes one such call per thread for all the copies that
thread steps (advance_copies), on the arguments each copy holds (CsprTrackingEnv.held, kept
natively in a numba typed List: HeldArguments), and each copy writes its observation and its
numbers into row i of the batch's arrays; the batch reads the rewards, terminations,
truncations and the info (Gymnasium's dict of arrays) off them once. The actions are checked
once per batch in the calling thread; each copy's observation noise is drawn in the compiled
call from its own generator. Python runs per copy only where a copy resets, ends its episode or
logs MuJoCo's warnings. A thread done with its own copies takes those another thread has not
reached (each copy claimed by an atomic compare-and-swap). In a common step (no copy resets)
no worker takes the GIL: each waits for the batch, steps its share and says it is done in one
compiled loop (_serve, Stepper.run_compiled). Every copy is the single env itself, and which
thread steps it changes nothing, so the batched env equals N single envs bit for bit
(tests/test_vector.py): same keywords, spaces, reward terms, info, termination, seeding
(`reset(seed=s)` seeds copy i with s + i) and autoreset (Gymnasium's NEXT_STEP by default: the
step after a copy's episode ends resets it, with reward 0; SAME_STEP and DISABLED too).

    gym.make_vec("cspr_gym/Combined-v0", num_envs=8, vectorization_mode="vector_entry_point",
                 base_controller="task_pi")

`cspr_gym.training.runs.ThreadedVecEnv` is the same stepping for Stable-Baselines3 (`vec_env:
batched` in a config); this module imports no learning library.
"""

from __future__ import annotations

import functools
import threading
import time
from collections import deque
from itertools import chain

import numba
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from numba import typed, types
from numba.extending import intrinsic

from cspr_gym.core.errors import check_int, short_repr
from cspr_gym.core.files import physical_memory
from cspr_gym.envs.tracking import (
    INFO_COLUMNS,
    R_CABLE_SLACK,
    R_REWARD,
    R_STATUS,
    R_T,
    R_TENSION,
    R_TRUNCATED,
    R_WARNINGS,
    ROW,
    CsprTrackingEnv,
    advance_held,
)
from cspr_gym.kernel_cache import PackageLocator  # noqa: F401  (numba's cache of the kernels checked against the whole package)
from cspr_gym.workers import usable_cores

# the keys of a step's info (CsprTrackingEnv.step_info), their masks' keys, and the rows of the
# batch's numbers that hold each plain number
_INFO_KEYS = (*INFO_COLUMNS, "plant_seed", "termination_reason", "t")
_NUMBER_KEYS = tuple((key, "_" + key, c) for key, c in {**INFO_COLUMNS, "t": R_T}.items()
                     if key not in ("tension_N", "cable_slack_time_s", "mujoco_warnings"))
_MASK_KEYS = tuple(k for _, k, _ in _NUMBER_KEYS) + tuple("_" + k for k in _INFO_KEYS if k not in
                                                          {key for key, _, _ in _NUMBER_KEYS})
_NUMBER_COLUMNS = np.array([c for _, _, c in _NUMBER_KEYS], np.intp)
_NUMBER_PAIRS = tuple(k for key, mkey, _ in _NUMBER_KEYS for k in (key, mkey))  # each number's key, then its mask's
MAX_ENVS = 1024  # copies of one batched env (each holds its own MuJoCo model and tables)
TABLE_ROW_BYTES = 900  # what one drive step of a copy's reference tables holds (measured: 880 bytes)
MEMORY_SHARE = 0.25  # the batch's copies may take at most this share of the machine's memory


def copy_bytes(env: CsprTrackingEnv) -> tuple[int, int]:
    """What one copy like `env` holds: (its reference tables, its MuJoCo model and data) in bytes.
    The data is counted twice: a plant whose configs change keeps a scratch MjData for
    mj_setConst (CablePlant.set_config)."""
    plant = env.plant
    return len(env.table.t) * TABLE_ROW_BYTES, int(plant.model.nbuffer) + 2 * int(plant.data.nbuffer)


def check_batch_memory(num_envs: int, env: CsprTrackingEnv, name: str = "num_envs") -> None:
    """Refuse num_envs copies like `env` (the first, already made) whose tables and MuJoCo models
    and data would exceed MEMORY_SHARE of the machine's memory, before the second copy is made
    (each copy's tables alone are bounded by MAX_TABLE_ROWS). name: the count's name in the
    refusal (a training config's n_envs)."""
    tables, mujoco_bytes = (num_envs * b for b in copy_bytes(env))
    total, memory = tables + mujoco_bytes, physical_memory()
    if memory is not None and total > MEMORY_SHARE * memory:
        raise ValueError(f"{name}={num_envs} copies of an episode of {len(env.table.t):,} drive steps need about "
                         f"{total / 2**30:.1f} GiB ({tables / 2**30:.1f} GiB of reference tables, "
                         f"{mujoco_bytes / 2**30:.1f} GiB of MuJoCo models and data), over {MEMORY_SHARE:.0%} of "
                         f"this machine's {memory / 2**30:.1f} GiB: fewer copies or a shorter episode (periods)")


def default_threads(num_envs: int) -> int:
    """One thread per core this process may use, at most one per copy."""
    return max(1, min(num_envs, usable_cores()))


def check_actions(actions, num_envs: int, out: np.ndarray | None = None) -> np.ndarray:
    """The batch of actions as float64, refused as a whole (before any copy steps) unless real
    numbers of shape (num_envs, 6), finite and in [-1, 1]. out: a float64 (num_envs, 6) array to
    convert them into (an env's own buffer, which its threads read), else a new one; refused
    actions leave it holding them, unread until the next batch writes it again."""
    arr = np.asarray(actions)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"actions must be real numbers (float or int); got {short_repr(actions)} of dtype "
                         f"{arr.dtype}")
    if arr.shape != (num_envs, 6):
        raise ValueError(f"actions must have shape (num_envs, 6) = ({num_envs}, 6); got {arr.shape}")
    if out is None:
        a = arr.astype(np.float64)
    else:
        a = out
        np.copyto(a, arr, casting="unsafe")  # as astype converts
    if _first_bad_row(a) >= 0:
        bad = ~(np.abs(a) <= 1.0).all(axis=1)  # True for NaN too
        i = int(np.flatnonzero(bad)[0])
        what = "finite" if not np.isfinite(a[i]).all() else "in the action space [-1, 1]^6"
        raise ValueError(f"actions of copies {np.flatnonzero(bad).tolist()[:10]} must be {what}; copy {i} got "
                         f"{arr[i].tolist()} (no copy was stepped)")
    return a


@numba.njit(cache=True)  # one call where numpy takes four: the batch's serial part runs with cold caches
def _first_bad_row(a):
    """The first row with an entry not in [-1, 1] (NaN included), or -1."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not abs(a[i, j]) <= 1.0:
                return i
    return -1


@numba.njit(cache=True)
def _read_rows(rows, claimed, rewards, terminations, truncations, ended, after):
    """The batch's rewards, terminations and truncations off its rows (R_REWARD, R_STATUS,
    R_TRUNCATED) and which copies' episodes ended (either), in one pass; the copies that stepped
    (claimed[i] > 0) with MuJoCo warnings or an episode's end, for CsprTrackingEnv.after_advance
    (into `after`, a view of it returned)."""
    n = 0
    for i in range(rows.shape[0]):
        rewards[i] = rows[i, R_REWARD]
        terminations[i] = rows[i, R_STATUS] != 0.0
        truncations[i] = rows[i, R_TRUNCATED] > 0.0
        ended[i] = terminations[i] or truncations[i]
        if claimed[i] > 0 and (terminations[i] or truncations[i] or rows[i, R_WARNINGS] != 0.0):
            after[n] = i
            n += 1
    return after[:n]


@numba.njit(cache=True)
def _info_arrays(rows, stepped, columns, n_masks, plant_seeds):
    """The info's arrays off the batch's rows, zero where a copy did not step: the plain numbers
    (one row per column of `columns`), n_masks rows of the stepped mask, the tensions and slack
    times (N, 6), MuJoCo's warnings and the plant seeds (int64)."""
    n = rows.shape[0]
    cols, masks = np.empty((columns.shape[0], n)), np.empty((n_masks, n), np.bool_)
    tension, slack, warnings = np.empty((n, 6)), np.empty((n, 6)), np.empty(n, np.int64)
    seeds = np.empty(n, np.int64)
    for i in range(n):
        s = stepped[i]
        seeds[i] = plant_seeds[i] if s else 0
        for j in range(columns.shape[0]):
            cols[j, i] = rows[i, columns[j]] if s else 0.0
        for j in range(n_masks):
            masks[j, i] = s
        for j in range(6):
            tension[i, j] = rows[i, R_TENSION + j] if s else 0.0
            slack[i, j] = rows[i, R_CABLE_SLACK + j] if s else 0.0
        warnings[i] = np.int64(rows[i, R_WARNINGS]) if s else 0
    return cols, masks, tension, slack, warnings, seeds


@intrinsic
def _load_acquire(typingctx, array, index):
    """array[index] (int64) read with an atomic acquire load: a spin on it sees the other
    thread's store, where a plain load could be hoisted out of the loop."""
    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        return builder.load_atomic(builder.gep(ary.data, [args[1]]), ordering="acquire", align=8)

    return types.int64(array, index), codegen


@intrinsic
def _claim(typingctx, array, index, value):
    """Whether this call set array[index] (int64) from 0 to value, atomically (compare and swap):
    a copy whose slot held 0 is the caller's to step, and its slot then says who stepped it, so
    that every copy is stepped exactly once whichever threads reach it."""
    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        zero = context.get_constant(types.int64, 0)
        pair = builder.cmpxchg(builder.gep(ary.data, [args[1]]), zero, args[2], "acq_rel", "monotonic")
        return builder.extract_value(pair, 1)

    return types.boolean(array, index, types.int64), codegen


@intrinsic
def _store_release(typingctx, array, index, value):
    """array[index] = value (int64) with an atomic release store: a thread that reads it with
    _load_acquire also sees every store this thread made before it (a copy's row, its
    observation)."""
    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        builder.store_atomic(args[2], builder.gep(ary.data, [args[1]]), ordering="release", align=8)
        return context.get_dummy_value()

    return types.void(array, index, types.int64), codegen


@numba.njit(nogil=True, cache=True)
def advance_copies(order, claimed, who, held, actions, obs, rows, draws, codes):
    """The steps of a batch's copies, in one call without the GIL: each copy i of `order` not yet
    claimed (claimed[i] == 0) is claimed (claimed[i] = who) and stepped as its own env would step
    it: its observation noise drawn from its own generator into draws[i] (what advance() draws:
    numba's standard_normal is NumPy's, draw for draw), then advance_held on held[i], into row i
    of the batch's arrays; codes[i] its code. Threads that run this over the same claimed array
    at once step every copy exactly once."""
    for j in range(order.shape[0]):
        i = order[j]
        if _claim(claimed, i, who):
            h = held[i]
            generator = h[4]
            for c in range(draws.shape[1]):
                draws[i, c] = generator.standard_normal()
            codes[i] = advance_held(actions[i], obs[i], rows[i], draws[i], h[0], h[1], h[2], h[3])


@numba.njit(nogil=True, cache=True)
def _spin(flags, index, value, equal, spins):
    """Wait, without the GIL, until flags[index] == value (equal) or != value (not equal), for at
    most `spins` reads; whether it came."""
    for _ in range(spins):
        if (_load_acquire(flags, index) == value) == equal:
            return True
    return False


@numba.njit(cache=True)  # keeps the GIL: a store per worker
def _publish(flags, value):
    """flags[1:] = value, each a release store: a worker that sees its flag with _load_acquire
    (in _spin or _serve) also sees everything the calling thread stored before (the batch's
    kind, actions and claims), on any CPU (a plain store from numpy orders nothing on ARM)."""
    for k in range(1, flags.shape[0]):
        _store_release(flags, k, value)


@numba.njit(cache=True)
def _acquired(flags, index):
    """flags[index], read with an acquire load (see _publish)."""
    return _load_acquire(flags, index)


@numba.njit(cache=True)
def _release(flags, index, value):
    """flags[index] = value, a release store (see _publish): a worker's done after its share."""
    _store_release(flags, index, value)


# what a worker is to do with a batch (_Batches.kinds): run the batch's Python task, or step its
# copies with the bound arguments (Stepper.run_compiled: in its compiled loop, _serve), or the same
# with arguments bound anew (which a worker takes in Python, so its loop gets them)
PYTHON_TASK, COMPILED, COMPILED_REBOUND = 0, 1, 2


@numba.njit(nogil=True, cache=True)
def _serve(go, done, kinds, k, seen, spins, min_spins, limit_spins,
           order, claimed, held, actions, obs, rows, draws, codes):
    """Worker k's loop without the GIL: wait for a batch (go[k] != seen) spinning for at most
    `spins` reads; a COMPILED batch it steps here (advance_copies over its order, as thread k + 1
    of the batch) and says done (done[k], a release store), then waits for the next, spinning as
    worker_spins would from the gap before this one (in reads: twice it, between min_spins and
    limit_spins; none from limit_spins on). Returns (seen, spins, came, spun): the last batch it
    stepped, the next spin, whether a batch that needs Python has come (go[k], and a kind other
    than COMPILED, or an end: the caller handles it) or else the spin ran out (the caller sleeps),
    and the reads of that last spin. With spins at 0 after a batch, the next spin runs out at once."""
    while True:
        n = 0
        while n < spins and _load_acquire(go, k) == seen:
            n += 1
        if n >= spins:
            return seen, 0, False, n
        spins = max(min_spins, min(limit_spins, 2 * n)) if n < limit_spins else 0
        batch = _load_acquire(go, k)
        if batch < 0 or kinds[k] != COMPILED:
            return seen, spins, True, n
        advance_copies(order, claimed, k + 1, held, actions, obs, rows, draws, codes)
        _store_release(done, k, batch)
        seen = batch


SPINS = 250_000  # reads a waiting thread spins for at least (0.2 ms on the 2-core machine of docs/benchmarks.md)
WAKE_S = 0.0002  # how often the calling thread, asleep after its spin ran out, looks whether the batch is done
SPIN_LIMIT_S = 0.003  # the longest a thread spins before it sleeps (waking one: benchmarks/bench_spin.py)


@functools.cache
def _spin_seconds() -> float:
    """How long SPINS reads take on this machine (once per process: the least of 5 timings, as
    a thread the host preempts during one would make every spin that much shorter)."""
    flags = np.zeros(1, np.int64)
    _spin(flags, 0, 1, True, 10)  # compiled
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        _spin(flags, 0, 1, True, SPINS)
        times.append(time.perf_counter() - t0)
    return min(times)


def _spins_for(seconds: float) -> int:
    """The reads a spin of that long takes (at least SPINS)."""
    return max(SPINS, int(SPINS * seconds / max(_spin_seconds(), 1e-9)))


def worker_spins(gap_s: float, limit_s: float = SPIN_LIMIT_S) -> int:
    """A worker's spin before its next batch, from the gap before this one: batches that come
    less than limit_s apart (a training run's learner between two steps is about a millisecond)
    are waited for spinning, twice the last gap at most; farther apart (a learner's update, an
    idle env), the worker sleeps straight away and takes no core."""
    return _spins_for(min(limit_s, 2.0 * gap_s)) if gap_s < limit_s else 0


class _Batches:
    """What the calling thread and the workers share (and not the Stepper, so that a stepper
    nobody holds is collected, and its __del__ ends the threads)."""

    def __init__(self, groups):
        self.groups = groups
        self.go = np.zeros(len(groups), np.int64)  # the batch each worker is to step (-1: end)
        self.done = np.zeros(len(groups), np.int64)  # the last batch each worker finished
        self.errors: list = [None] * len(groups)
        self.cond = threading.Condition()
        self.fn = None
        self.task = None  # what a thread runs of a batch: _step_copies or _run_share
        self.queues: list = []  # each group's copies not yet taken in this batch
        self.spin_limit_s = SPIN_LIMIT_S  # the longest a worker spins between batches (worker_spins)
        self.kinds = np.zeros(len(groups), np.int64)  # what each worker is to do with the batch
        self.bound = None  # each thread's arguments of advance_copies (Stepper.run_compiled)


def _step_copies(shared: _Batches, k: int) -> None:
    """Thread k's share of a batch: its own group's copies in order, then, from the back, copies
    of groups whose threads have not taken them yet (a thread that its core lost for a while,
    on a machine shared with other work, is not waited for). deque's popleft and pop are atomic
    under the GIL, so every copy is taken exactly once."""
    fn, queues = shared.fn, shared.queues
    own = queues[k]
    while True:
        try:
            i = own.popleft()
        except IndexError:
            break
        fn(i)
    for j in range(1, len(queues)):
        other = queues[(k + j) % len(queues)]
        while True:
            try:
                i = other.pop()
            except IndexError:
                break
            fn(i)


def _run_share(shared: _Batches, k: int) -> None:
    """Thread k's share of a batch run by Stepper.run_shares: fn(k), once."""
    shared.fn(k)


def _work(shared: _Batches, k: int) -> None:
    """Worker k: wait for a batch (spinning, then asleep), step its group, say it is done. It
    spins while batches come close together (worker_spins: up to twice the last gap, at most
    SPIN_LIMIT_S), as a training run's steps come between its learner's inference; batches
    farther apart (a learner's update, an idle env) it waits for asleep, so that it takes no
    core from the learner or another run. Once the stepper has bound the copies' arguments
    (Stepper.run_compiled), it waits in the compiled loop (_serve) and steps the COMPILED
    batches there, holding no GIL from one batch to the next; it comes back to Python to sleep
    and for a batch that needs Python."""
    seen, spins = 0, SPINS
    while True:
        t0 = time.perf_counter()
        gap_rule = True  # the next spin from this wait's gap (worker_spins); _serve sets it itself
        if shared.bound is not None and spins:
            try:
                seen, spins, came, spun = _serve(shared.go, shared.done, shared.kinds, k, seen, spins, SPINS,
                                                 _spins_for(shared.spin_limit_s), *shared.bound[k])
            except BaseException as e:  # a COMPILED batch's error, raised by Stepper.run in the calling thread
                _say_done(shared, k, int(_acquired(shared.go, k)), e)
                continue
            gap_rule = not came
            if not came:  # the spin ran out: the gap counted from its start
                t0 = time.perf_counter() - spun * _spin_seconds() / SPINS
        else:
            came = bool(spins) and _spin(shared.go, k, seen, False, spins)
        if not came:
            with shared.cond:
                while shared.go[k] == seen:
                    shared.cond.wait()
        if gap_rule:
            spins = worker_spins(time.perf_counter() - t0, shared.spin_limit_s)
        seen = int(_acquired(shared.go, k))
        if seen < 0:
            return
        error = None
        try:
            if shared.kinds[k] == PYTHON_TASK:
                shared.task(shared, k)
            else:  # a compiled batch come to Python (asleep before it, or its arguments bound anew)
                order, claimed, *rest = shared.bound[k]
                advance_copies(order, claimed, k + 1, *rest)
        except BaseException as e:  # raised by Stepper.run in the calling thread
            error = e
        _say_done(shared, k, seen, error)


def _say_done(shared: _Batches, k: int, batch: int, error: BaseException | None) -> None:
    """Worker k has done `batch` (its error, if any, for the calling thread to raise)."""
    if error is not None:
        shared.errors[k] = error
    _release(shared.done, k, batch)
    with shared.cond:
        shared.cond.notify_all()


class Stepper:
    """Runs fn(i) for every copy i, thread k taking copies k, k + T, k + 2T, ... in order: a
    fixed split, so that a copy mostly stays with one thread (and its MuJoCo data in that core's
    caches: taking copies in turn from a shared counter measured slower), and a thread done
    with its own takes the copies another has not reached yet (_step_copies). run_shares is the
    same split for a compiled step of many copies in one call (advance_copies over thread k's
    order, self.orders[k]: its own group, then the others' from the back). The copies' steps
    are independent (each copy has its own MuJoCo data, tables and random generator), so the
    thread that steps a copy changes nothing in its result.

    The T - 1 worker threads live as long as the stepper. Between batches a worker waits for
    the next one spinning without the GIL while batches come at most SPIN_LIMIT_S apart (as in a
    training run, its learner's inference between two steps), else asleep (_work); the calling
    thread waits for the workers' last copies spinning, for up to SPIN_LIMIT_S, then asleep,
    looking every WAKE_S. A sleeping thread takes 0.16-0.5 ms to wake on a virtual machine, once
    per batch per thread, which the spin saves (docs/benchmarks.md). run_compiled's batches a
    worker waits for and steps in its compiled loop (_serve), holding no GIL from one batch to the
    next: a worker that took the GIL after its wait and after its share waited for it while the
    calling thread held it (docs/benchmarks.md, 2026-12-24)."""

    def __init__(self, num_envs: int, n_threads: int):
        self.groups = [list(range(k, num_envs, n_threads)) for k in range(n_threads)]
        # thread k's order of the copies for advance_copies: its own group in order, then the other
        # groups from the back (what _step_copies takes)
        self.orders = [np.array(self.groups[k] + [i for j in range(1, n_threads)
                                                  for i in reversed(self.groups[(k + j) % n_threads])], np.int64)
                       for k in range(n_threads)]
        self._shared = _Batches(self.groups)
        self._bound = None  # the arguments of run_compiled the workers hold
        self._batch = 0
        self.set_spin_limit(SPIN_LIMIT_S)
        self._threads = [threading.Thread(target=_work, args=(self._shared, k), name=f"cspr-vector-{k}", daemon=True)
                         for k in range(1, n_threads)]
        for t in self._threads:
            t.start()

    def set_spin_limit(self, seconds: float, wait_s: float | None = None) -> None:
        """The longest a worker spins between batches before it sleeps, and (wait_s, by default
        the same) the calling thread for the workers' last copies: SPIN_LIMIT_S both. The
        benchmarks (bench_spin.py, bench_train.py) also run the one SPINS spin of the rule
        before 2026-12-21."""
        self._shared.spin_limit_s = float(seconds)
        self._wait_spins = _spins_for(seconds if wait_s is None else wait_s)

    def run(self, fn) -> None:
        """fn(i) for every copy, the groups at once; a copy's exception is raised here."""
        if self._batch >= 0 and not self._threads:
            for i in self.groups[0]:
                fn(i)
            return
        self._run(fn, _step_copies)

    def run_shares(self, fn) -> None:
        """fn(k) once in each thread k (0: the calling thread), at once: a thread's share of the
        batch, as fn takes it (advance_copies over self.orders[k]); an exception is raised here."""
        if self._batch >= 0 and not self._threads:
            fn(0)
            return
        self._run(fn, _run_share)

    def run_compiled(self, claimed, held, actions, obs, rows, draws, codes) -> None:
        """advance_copies over every thread's order (self.orders[k], as thread k + 1), at once, on
        these arguments: the whole batch compiled, the workers stepping their shares in their
        compiled loop (_serve) without taking the GIL. The arguments are bound to the workers
        (each thread's order with them) until other arrays come; the caller keeps the same
        arrays from batch to batch and writes each batch's actions into `actions` in place."""
        args = (claimed, held, actions, obs, rows, draws, codes)

        def own_share(k):  # the calling thread's, as thread 1
            advance_copies(self.orders[0], claimed, 1, held, actions, obs, rows, draws, codes)

        if self._batch >= 0 and not self._threads:
            own_share(0)
            return
        kind = COMPILED
        if self._bound is None or any(a is not b for a, b in zip(args, self._bound)):
            self._bound, kind = args, COMPILED_REBOUND  # the workers take them in Python
            self._shared.bound = [(order, *args) for order in self.orders]
        self._run(own_share, _run_share, kind)

    def _run(self, fn, task, kind: int = PYTHON_TASK) -> None:
        if self._batch < 0:
            raise RuntimeError("the batched env's threads have ended (close() was called)")
        shared = self._shared
        self._batch += 1
        b, shared.fn, shared.task = self._batch, fn, task
        if task is _step_copies:
            shared.queues = [deque(group) for group in self.groups]
        shared.kinds[1:] = kind
        _publish(shared.go, b)  # after the kind, the actions and the claims: a worker that sees the batch sees them
        with shared.cond:
            shared.cond.notify_all()  # a worker that fell asleep
        try:
            task(shared, 0)  # the calling thread's share: the first group
        finally:
            for k in range(1, len(self.groups)):  # the rest of a copy's step, spinning: this thread has nothing else
                if not _spin(shared.done, k, b, True, self._wait_spins):
                    with shared.cond:  # a worker's compiled loop tells no condition: looked at every 0.2 ms
                        while _acquired(shared.done, k) != b:
                            shared.cond.wait(WAKE_S)
            shared.fn = None
        errors = [e for e in shared.errors if e is not None]
        shared.errors = [None] * len(self.groups)
        if errors:
            raise errors[0]  # a copy's exception (a bad action, say)

    def close(self) -> None:
        """End the threads (again is harmless)."""
        if self._batch >= 0 and self._threads:
            self._shared.go[1:] = -1
            with self._shared.cond:
                self._shared.cond.notify_all()
            for t in self._threads:
                t.join()
        self._batch = -1

    def __del__(self):
        self.close()


class HeldArguments:
    """The copies' compiled-step arguments (CsprTrackingEnv.held) in one numba typed List, which
    advance_copies takes in one call: held natively, so that a batch unboxes none of them. A
    copy's reset (or a generator set on it) makes it a new tuple; current() takes it in before
    the next batch."""

    def __init__(self, copies):
        self._copies = copies
        self._seen: list = []
        self._list = None

    def current(self):
        """The typed List, with every copy's tuple as the copy now holds it."""
        copies, seen = self._copies, self._seen
        if self._list is None:
            self._seen = seen = [c.held for c in copies]
            self._list = _held_list(len(seen), *seen[0])
            for i in range(1, len(seen)):
                _held_set(self._list, i, *seen[i])
            return self._list
        for i, c in enumerate(copies):
            if c.held is not seen[i]:
                seen[i] = c.held
                _held_set(self._list, i, *seen[i])
        return self._list


# the typed List's making and setting, compiled once into numba's cache (its own methods, called
# from Python, would be compiled anew in every process: seconds for a tuple this size). Each takes
# a copy's tuple (CsprTrackingEnv.held: its clocks, its arguments, its base's, its generator) as
# its five parts and makes the tuple itself: numba's dispatcher types arrays and tuples of them in
# C, but a tuple that holds the generator in Python, item by item (about 2 ms a tuple here, more
# than the copy's reset that made it; benchmarks/profile_batch.py, docs/benchmarks.md 2026-12-22)
@numba.njit(cache=True)
def _held_list(n, clock, base_clock, arguments, base_arguments, generator):
    """A typed List of n items, each the tuple of those parts."""
    out = typed.List()
    for _ in range(n):
        out.append((clock, base_clock, arguments, base_arguments, generator))
    return out


@numba.njit(cache=True)
def _held_set(held, i, clock, base_clock, arguments, base_arguments, generator):
    held[i] = (clock, base_clock, arguments, base_arguments, generator)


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
        check_batch_memory(num_envs, first)
        fns = [lambda: first] + [lambda: CsprTrackingEnv(**env_kwargs) for _ in range(num_envs - 1)]
        super().__init__(fns, copy=True, autoreset_mode=autoreset_mode)
        self._stepper = Stepper(num_envs, n_threads or default_threads(num_envs))
        self._copies = [env.unwrapped for env in self.envs]
        self._rows = np.zeros((num_envs, ROW))  # each copy's numbers of the last step (CsprTrackingEnv.advance)
        self._reasons: list = [None] * num_envs
        self._noise = np.zeros((num_envs, 18))  # each copy's observation-noise draws of the step (advance_copies)
        self._actions = np.zeros((num_envs, 6))  # the step's checked actions, where the workers read them
        self._all_stepped = np.ones(num_envs, np.bool_)  # read only
        self._held = HeldArguments(self._copies)
        self._claimed = np.zeros(num_envs, np.int64)  # who stepped each copy in the batch (advance_copies)
        self._codes = np.zeros(num_envs, np.int64)  # each copy's code of the step (_advance)
        self._after = np.zeros(num_envs, np.int64)  # _read_rows's copies with more to do
        self._any_reason = False  # a copy's last step ended its episode (self._reasons)
        self._no_resets = tuple(() for _ in self._stepper.orders)
        self._all_reset = False  # every copy has been reset once (_check_actions)
        # each copy's plant seed, kept at its resets (None throughout where plants are not randomised)
        self._seeded = self._copies[0].randomize
        self._plant_seeds = np.zeros(num_envs, np.int64) if self._seeded else np.full(num_envs, None, object)
        self._no_seeds = np.zeros(num_envs, np.int64)  # what _info_arrays reads where plants are not randomised

    def _check_actions(self, actions) -> np.ndarray:
        """check_actions, no step before every copy's first reset (as SyncVectorEnv's copies refuse
        it), and no step while a copy's episode is over with autoreset DISABLED."""
        arr = check_actions(actions, self.num_envs, out=self._actions)
        if not self._all_reset:
            never = [i for i, c in enumerate(self._copies) if c._episode_over == "before reset()"]
            if never:
                raise RuntimeError(f"step() called before reset() of copies {never[:10]}; call reset() first "
                                   "(no copy was stepped)")
            self._all_reset = True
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
            self._observations[i], info = self._copies[i].reset(seed=seeds[i], options=per_copy[i] or None)
            self._env_obs[i] = self._observations[i]
            self._plant_seeds[i] = self._copies[i].plant_seed
            infos = self._add_info(infos, info, i)
        self._terminations[mask] = self._truncations[mask] = self._autoreset_envs[mask] = False
        return self._observations.copy(), infos

    def step(self, actions):
        """Every copy's step at once (NEXT_STEP: a copy whose episode ended is reset instead).

        Each thread makes one compiled call without the GIL (advance_copies) for all the copies
        it steps, each as its own env would (CsprTrackingEnv.advance), its observation and its
        numbers into row i of the batch's arrays; the reward, termination, truncation and info
        are then read off those arrays once for the batch. Python runs per copy only for a copy
        that resets (on its group's thread, before that thread's call), whose step had MuJoCo
        warnings or ended its episode (CsprTrackingEnv.after_advance), and in Gymnasium's
        merging of the info of a copy that resets."""
        actions = self._check_actions(actions)
        mode = self.autoreset_mode
        obs, rows, reasons, special = self._observations, self._rows, self._reasons, {}
        resetting = self._autoreset_envs if mode == AutoresetMode.NEXT_STEP else None
        noise = self._noise
        held, claimed, codes, copies = self._held.current(), self._claimed, self._codes, self._copies
        orders = self._stepper.orders
        if self._any_reason:
            reasons[:] = [None] * self.num_envs
        claimed[:] = 0
        resets = self._no_resets  # thread k resets the copies of its own group
        if resetting is not None and resetting.any():
            resets = [[] for _ in resets]
            for i in np.flatnonzero(resetting):
                claimed[i] = -1  # a copy that resets takes no step
                resets[i % len(resets)].append(i)

        def reset(i):
            env = copies[i]
            obs[i], info = env.reset()
            self._plant_seeds[i] = env.plant_seed
            rows[i, R_REWARD] = rows[i, R_TRUNCATED] = rows[i, R_STATUS] = 0.0
            special[i] = (None, info)

        def share(k):
            for i in resets[k]:
                reset(i)
            advance_copies(orders[k], claimed, k + 1, held, actions, obs, rows, noise, codes)

        if resets is self._no_resets:  # the common step: no Python on any thread
            self._stepper.run_compiled(claimed, held, actions, obs, rows, noise, codes)
        else:
            self._stepper.run_shares(share)
        if copies[0].render_mode == "human":  # each copy that stepped, before a SAME_STEP reset
            for i in np.flatnonzero(claimed > 0):
                copies[i].render()
        # the rewards, terminations, truncations and copies to reset, and the copies Python has
        # more to do for
        any_reason = False
        for i in _read_rows(rows, claimed, self._rewards, self._terminations, self._truncations,
                            self._autoreset_envs, self._after):
            env = copies[i]
            reason = reasons[i] = env.after_advance(int(codes[i]), rows[i])
            any_reason = any_reason or reason is not None
            if mode == AutoresetMode.SAME_STEP and (reason is not None or rows[i, R_TRUNCATED]):
                final = {"final_obs": obs[i].copy(), "final_info": env.step_info(rows[i], reason)}
                obs[i], info = env.reset()
                self._plant_seeds[i] = env.plant_seed
                special[i] = (final, info)
        self._any_reason = any_reason
        stepped = self._all_stepped
        if special:
            stepped = stepped.copy()
            stepped[list(special)] = False
        infos = self._step_infos(stepped) if stepped.any() else {}
        for i in sorted(special):
            final, info = special[i]
            if final is not None:
                infos = self._add_info(infos, final, i)
            infos = self._add_info(infos, info, i)
        return (obs.copy(), np.copy(self._rewards), np.copy(self._terminations), np.copy(self._truncations), infos)

    def _step_infos(self, stepped: np.ndarray) -> dict:
        """The step infos of the copies in `stepped`, as Gymnasium's merging of their dicts makes
        them (an array per key, zero or None where a copy has none, and its mask), from the rows."""
        # a few arrays for the batch from one compiled call, each key a row of one (the batch's
        # serial part runs after the copies' steps, its caches cold, where each line of Python costs)
        seeded = self._seeded
        cols, masks, tension, slack, warnings, seeds = _info_arrays(
            self._rows, stepped, _NUMBER_COLUMNS, len(_INFO_KEYS), self._plant_seeds if seeded else self._no_seeds)
        infos = dict(zip(_NUMBER_PAIRS, chain.from_iterable(zip(cols, masks))))
        infos["tension_N"], infos["cable_slack_time_s"], infos["mujoco_warnings"] = tension, slack, warnings
        infos["plant_seed"] = seeds if seeded else np.empty(self.num_envs, object)  # None throughout
        infos["termination_reason"] = np.empty(self.num_envs, object)
        if any(self._reasons):
            infos["termination_reason"][stepped] = [v for v, s in zip(self._reasons, stepped) if s]
        infos.update(zip(_MASK_KEYS[len(_NUMBER_KEYS):], masks[len(_NUMBER_KEYS):]))
        return infos

    def close_extras(self, **kwargs):
        """Close the copies and end the threads."""
        self._stepper.close()
        super().close_extras(**kwargs)
