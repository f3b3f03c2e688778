"""Iterative learning control (ILC): a feedforward table learned from one trial to the next.

The paper's motions repeat, so what a feedback controller leaves repeats too. ILC (Bristow,
Tharayil & Alleyne, IEEE Control Systems Magazine 2006) learns a correction u(k) per control
step of the episode from trial to trial,

    u_{j+1} = Q [u_j + L e_j],

with e_j the cable-length error of trial j, L a learning filter and Q a zero-phase low-pass.
Here u is added to the tuned task-space PI's output; the PI stays in the loop for what each
plant does on its own. The table is learned on training plants (cspr_gym.training.ilc,
`cspr learn-ilc`), frozen, and played back: it is the waveform common to the plants.

Two learning laws are implemented (docs/ilc.md compares them):
- `p_type_update`: L = gain x a lead of m steps (the drives and the platform answer a
  set-point change with a lag), Q a Gaussian of `smoothing` steps;
- `norm_optimal_update`: L from an identified model G of how the error answers a change of
  the table (a time-invariant 6x6 FIR in cable coordinates, `fit_fir`, lifted to the episode),
  the minimiser of |e + G du|^2 + weight |du|^2, a step of `gain` of it, then Q.

A table is a JSON file (numbers only: nothing in it runs) with the env setting it belongs to,
the PI gains it was learned with, the reference it was learned on and a SHA-256 of its
numbers; `load_table` refuses one whose setting or reference differs from the env's, naming
the mismatch.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pathlib

import numpy as np

from cspr_gym.control.classical import (
    _NO_INDEX,
    _NO_PERIODIC,
    _POSE_SCALE,
    BASE_ILC,
    ControlContext,
    TaskSpacePI,
    _cable_errors,
)
from cspr_gym.core.atomic import atomic_write
from cspr_gym.core.errors import check_int, check_range

FORMAT = "cspr_gym.ilc_table/1"
MAX_TABLE_BYTES = 16_000_000  # a shipped table is about 150 kB; refused before parsing above this
MAX_TABLE_STEPS = 200_000  # control steps of one table (about an hour at 50 Hz)
# the env setting a table belongs to (ControlContext.setting): another value is refused by name
SETTING_KEYS = ("trajectory", "control_dt", "drive_dt", "physics_dt", "action_scale_m")
PI_GAINS = ("kp", "ki", "kd", "tension_floor_N", "rate_filter")
REFERENCE_TOLERANCE_M = 1e-9
MAX_LIFTED_STEPS = 2_000  # the norm-optimal law's lifted matrix is (6 steps)^2 float64s: 1.15 GB at this size
SHIPPED = pathlib.Path(__file__).resolve().parent.parent / "data" / "agents" / "ilc"  # agents/ilc in the repo


def table_digest(correction: np.ndarray) -> str:
    """SHA-256 of a table's numbers (float64, little-endian, row-major)."""
    return hashlib.sha256(np.ascontiguousarray(correction, "<f8").tobytes()).hexdigest()


def save_table(path: str | os.PathLike, correction: np.ndarray, context: ControlContext, gains: dict,
               record: dict) -> None:
    """Write a table atomically: correction (N, 6) [m] for the env of `context`, learned with the PI
    `gains`; `record` (how it was learned, its curve) is kept beside it."""
    correction = np.asarray(correction, float)
    doc = {"format": FORMAT, "setting": context.setting, "gains": {k: gains.get(k) for k in PI_GAINS if k in gains},
           "steps": int(len(correction)), "reference_m": np.round(context.p_ref[:len(correction) + 1], 12).tolist(),
           "correction_m": correction.tolist(), "sha256": table_digest(correction), "record": record}
    atomic_write(str(path), lambda f: json.dump(doc, f))


def _load_json(path: pathlib.Path) -> dict:
    if not path.is_file():
        raise FileNotFoundError(f"ILC table {str(path)!r} does not exist; make one with `cspr learn-ilc TRAJECTORY "
                                "--out FILE.json`")
    size = path.stat().st_size
    if size > MAX_TABLE_BYTES:
        raise ValueError(f"ILC table {str(path)!r} is {size:,} bytes; at most {MAX_TABLE_BYTES:,} are read")
    try:
        doc = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise ValueError(f"ILC table {str(path)!r} is not valid JSON: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"ILC table {str(path)!r} is not a cspr_gym ILC table (format {FORMAT!r})")
    return doc


def _array(path, doc, key, width) -> np.ndarray:
    rows = doc.get(key)
    if not isinstance(rows, list) or not 1 <= len(rows) <= MAX_TABLE_STEPS + 1:
        raise ValueError(f"ILC table {str(path)!r}: {key} must be a list of 1 to {MAX_TABLE_STEPS + 1} rows")
    try:
        arr = np.array(rows, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"ILC table {str(path)!r}: {key} must hold numbers only") from None
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"ILC table {str(path)!r}: {key} must have {width} columns; got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"ILC table {str(path)!r}: {key} holds a non-finite number")
    return arr


def read_table(path: str | os.PathLike) -> dict:
    """A table file's contents, checked: format, size, numbers finite, digest. No env check."""
    path = pathlib.Path(path)
    doc = _load_json(path)
    corr = _array(path, doc, "correction_m", 6)
    ref = _array(path, doc, "reference_m", 3)
    if len(ref) != len(corr) + 1 or doc.get("steps") != len(corr):
        raise ValueError(f"ILC table {str(path)!r}: steps {doc.get('steps')!r}, {len(corr)} correction rows and "
                         f"{len(ref)} reference rows do not agree (need steps rows and steps + 1)")
    if doc.get("sha256") != table_digest(corr):
        raise ValueError(f"ILC table {str(path)!r}: its numbers do not match its sha256 (damaged or edited)")
    setting, gains = doc.get("setting"), doc.get("gains")
    if not isinstance(setting, dict) or set(setting) != set(SETTING_KEYS):
        raise ValueError(f"ILC table {str(path)!r}: setting must have the keys {list(SETTING_KEYS)}")
    if not isinstance(gains, dict) or not set(gains) <= set(PI_GAINS):
        raise ValueError(f"ILC table {str(path)!r}: gains must be some of {list(PI_GAINS)}")
    return {"correction_m": corr, "reference_m": ref, "setting": setting, "gains": gains,
            "record": doc.get("record") if isinstance(doc.get("record"), dict) else {}, "path": str(path)}


def check_table_for(table: dict, context: ControlContext) -> None:
    """Refuse a table learned for another env setting or reference than `context`'s, naming the mismatch."""
    where = f"ILC table {table['path']!r}"
    if context.setting is None:
        raise ValueError(f"{where}: this controller's context has no env setting to check the table against")
    for key in SETTING_KEYS:
        mine, theirs = context.setting.get(key), table["setting"][key]
        same = (mine == theirs if isinstance(mine, str) or isinstance(theirs, str) else
                mine is not None and theirs is not None and math.isclose(float(mine), float(theirs), rel_tol=1e-9))
        if not same:
            raise ValueError(f"{where} was learned for {key}={theirs!r}; this env has {key}={mine!r} (learn one for "
                             f"it with `cspr learn-ilc`)")
    ref = table["reference_m"]
    n = min(len(ref), len(context.p_ref))
    gap = float(np.max(np.abs(ref[:n] - context.p_ref[:n])))
    if gap > REFERENCE_TOLERANCE_M:
        raise ValueError(f"{where} was learned on another reference than this env's (positions up to {1000 * gap:.3g} "
                         f"mm apart): another trajectory_params or transition_periods")


def shipped_table_for(context: ControlContext) -> dict:
    """The shipped table (read_table's contents) that matches `context`'s env setting and
    reference; refused naming the command that makes one where none does."""
    reasons = []
    for path in sorted(SHIPPED.glob("*.json")):
        table = read_table(path)
        try:
            check_table_for(table, context)
            return table
        except ValueError as e:
            if table["setting"]["trajectory"] == (context.setting or {}).get("trajectory"):
                reasons.append(str(e))  # the near misses: this trajectory's tables
    s = context.setting or {}
    raise ValueError(f"no shipped ILC table for trajectory {s.get('trajectory')!r} at action_scale_mm "
                     f"{1000 * s.get('action_scale_m', float('nan')):g}, control step {s.get('control_dt')!r} s, "
                     f"physics step {s.get('physics_dt')!r} s and this reference; learn one with `cspr learn-ilc "
                     f"TRAJECTORY --set KEY=VALUE --out FILE.json` and pass base_controller_kwargs={{'table': "
                     f"'FILE.json'}}" + (f" (shipped tables: {'; '.join(reasons)})" if reasons else ""))


def extend_by_period(correction: np.ndarray, steps: int, period_steps: float) -> np.ndarray:
    """The table over `steps` control steps: beyond its end, the entry one (or more) whole
    periods earlier (the periodic motion repeats); cut where the episode is shorter."""
    n = len(correction)
    if steps <= n:
        return correction[:steps]
    k = np.arange(steps)
    back = np.ceil((k - (n - 1)) / period_steps).clip(0)
    src = np.rint(k - back * period_steps).astype(np.int64)
    if src.min() < 0:
        raise ValueError(f"an ILC table of {n} steps has less than one period ({period_steps:.1f} steps) to repeat")
    return correction[src]


class IterativeLearningControl(TaskSpacePI):
    """The task-space PI plus a feedforward table learned across trials (`cspr learn-ilc`).

    table: a table file (JSON) or None, the shipped table for this env's setting. Its PI gains
    are the ones it was learned with, and gains given here must agree with them. During
    learning, `correction_m` (an array) replaces the file. The episode's cable-length errors are
    kept in `errors` (the learning signal)."""

    name = "ilc"
    color = "tab:red"
    gain_names = ("table", "correction_m", *PI_GAINS)
    one_trajectory = True  # its table belongs to one reference: no base of an env that draws trajectories
    tuning_grid: dict = {}  # learned across trials by `cspr learn-ilc`, not grid-searched

    def __init__(self, context: ControlContext, table: str | None = None, correction_m: np.ndarray | None = None,
                 **gains):
        if table is not None and correction_m is not None:
            raise ValueError("give an ILC controller a table file or a correction array, not both")
        if correction_m is None:
            if table is not None and not isinstance(table, (str, os.PathLike)):
                raise ValueError(f"table must be the path of an ILC table file (JSON) or None; got {table!r}")
            if table is None:
                loaded = shipped_table_for(context)
            else:
                loaded = read_table(table)
                check_table_for(loaded, context)
            path = loaded["path"]
            clash = {k: (v, loaded["gains"].get(k)) for k, v in gains.items() if loaded["gains"].get(k) != v}
            if clash:
                raise ValueError(f"ILC table {str(path)!r} was learned with the PI gains {loaded['gains']}; the gains "
                                 f"given differ: {clash} (learn a table with them instead)")
            gains, correction_m = dict(loaded["gains"]), loaded["correction_m"]
            self.table_path = str(path)
        else:
            self.table_path = None
        unknown = sorted(set(gains) - set(PI_GAINS))
        if unknown:
            raise ValueError(f"unknown gain(s) {unknown} for controller 'ilc'; allowed: {sorted(PI_GAINS)} and table")
        super().__init__(context, **gains)
        self.gains = dict(gains)
        steps = len(context.p_ref) - 1
        corr = np.asarray(correction_m, float)
        if corr.ndim != 2 or corr.shape[1] != 6 or not np.isfinite(corr).all():
            raise ValueError(f"correction_m must be a finite (steps, 6) array; got shape {corr.shape}")
        self.correction = extend_by_period(corr, steps, context.period_s / context.dt)
        self.errors = np.zeros((steps + 1, 6))

    @staticmethod
    def unavailable(env) -> str | None:
        """Why no ILC runs on `env` without a table given (None: a shipped table fits it)."""
        if getattr(env, "distribution", None) is not None:
            return "ilc plays back one table for one trajectory; this env draws its trajectory per episode"
        try:
            shipped_table_for(env.control_context())
        except ValueError as e:
            return str(e)
        return None

    def reset(self) -> None:
        """A new episode: the PI's state and the recorded errors cleared (the table stays)."""
        super().reset()
        self.errors[:] = 0.0

    def record_error(self, obs: np.ndarray) -> np.ndarray:
        """The cable-length error [m] the observation at step k implies, kept in `errors[k]`
        (the rate filter's state untouched)."""
        J = self.jacobian[min(self.k, len(self.jacobian) - 1)]
        dl = np.empty(6)
        _cable_errors(np.asarray(obs, float), J, _POSE_SCALE, 1.0, np.zeros(6), dl)
        self.errors[min(self.k, len(self.errors) - 1)] = dl
        return dl

    kind = BASE_ILC

    def _schedule(self) -> tuple:
        return _NO_PERIODIC, _NO_INDEX, self.correction, self.errors

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        k = min(self.k, len(self.correction) - 1)
        out = self._step(obs, extra=self.correction[k])
        self.errors[k] = self._dl
        return out


# ------------------------------------------------------------------ learning laws


def _smooth(x: np.ndarray, smoothing: float) -> np.ndarray:
    """Q: a zero-phase Gaussian low-pass along the steps (sigma `smoothing` steps; 0: none)."""
    if smoothing <= 0:
        return x
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(x, smoothing, axis=0, mode="nearest")


def p_type_update(correction: np.ndarray, errors: np.ndarray, gain: float, lead: int, smoothing: float,
                  bound: float) -> np.ndarray:
    """u_{j+1}(k) = Q[u_j(k) - gain e_j(k + lead)], clipped to the action bound [m].

    errors: (steps + 1, 6) cable-length errors of the trial (mean over its plants), errors[k]
    observed at step k (after k actions); a change of u(k) first shows at k + 1."""
    check_range("gain", gain, low=0.0, low_open=True, high=2.0)
    check_int("lead", lead, low=1, high=100)
    n = len(correction)
    idx = np.minimum(np.arange(n) + lead, len(errors) - 1)
    return np.clip(_smooth(correction - gain * errors[idx], smoothing), -bound, bound)


def fit_fir(du: np.ndarray, de: np.ndarray, taps: int, ridge: float = 1e-6) -> np.ndarray:
    """A time-invariant 6x6 FIR H (taps, 6, 6) with de(k) = sum_i H_i du(k - 1 - i), by least squares.

    du: (trials, steps, 6) changes of the table, de: (trials, steps + 1, 6) the changes of the
    error they made (same plants and noise, so nothing else differs)."""
    check_int("taps", taps, low=1, high=500)
    du, de = np.asarray(du, float), np.asarray(de, float)
    rows, targets = [], []
    for u, e in zip(du, de):
        n = len(u)
        lagged = np.zeros((n, taps * 6))  # row k: du(k - 1), du(k - 2), ..., at error step k
        for i in range(taps):
            lagged[1 + i:, 6 * i:6 * i + 6] = u[:n - 1 - i] if n - 1 - i > 0 else 0.0
        rows.append(lagged)
        targets.append(e[:n])
    X, Y = np.concatenate(rows), np.concatenate(targets)
    A = X.T @ X
    A[np.diag_indices_from(A)] += ridge * np.trace(A) / len(A)
    theta = np.linalg.solve(A, X.T @ Y)  # (taps*6, 6): de_j = sum X[:, 6i+m] theta[6i+m, j]
    return theta.reshape(taps, 6, 6).transpose(0, 2, 1)  # H_i[j, m]


def lifted(H: np.ndarray, steps: int) -> np.ndarray:
    """The lifted (block-Toeplitz) matrix G of the FIR H: vec(de)[k] = sum G[k, l] vec(du)[l], error
    steps 1..steps against table steps 0..steps-1 (row-major: step, then cable)."""
    taps = len(H)
    G = np.zeros((steps * 6, steps * 6))
    for i in range(taps):
        for k in range(i, steps):  # error step k + 1 answers du(k - i)
            G[6 * k:6 * k + 6, 6 * (k - i):6 * (k - i) + 6] = H[i]
    return G


class NormOptimalLaw:
    """du = argmin |e + G du|^2 + weight |du|^2 (G the lifted FIR model), scaled by `gain`, then Q."""

    def __init__(self, H: np.ndarray, steps: int, weight: float, gain: float, smoothing: float):
        self.weight = check_range("weight", weight, low=0.0, low_open=True)
        self.gain = check_range("gain", gain, low=0.0, low_open=True, high=1.0)
        self.smoothing = check_range("smoothing", smoothing, low=0.0)
        if steps > MAX_LIFTED_STEPS:  # refused before the matrix is allocated
            raise ValueError(f"the norm-optimal law lifts the episode's {steps:,} control steps into a "
                             f"{6 * steps:,}-square matrix; at most {MAX_LIFTED_STEPS:,} steps (use --law p_type, or "
                             "fewer periods)")
        self.steps = steps
        G = lifted(H, steps)
        scale = float(np.mean(np.square(H).sum(axis=(1, 2))) * len(H)) or 1.0
        A = G.T @ G
        A[np.diag_indices_from(A)] += self.weight * scale
        from scipy.linalg import cho_factor

        self._chol = cho_factor(A)
        self._G = G

    def update(self, correction: np.ndarray, errors: np.ndarray, bound: float) -> np.ndarray:
        """u_{j+1} = Q[u_j + gain du], clipped to the action bound [m]."""
        from scipy.linalg import cho_solve

        e = np.asarray(errors, float)[1:self.steps + 1].reshape(-1)
        du = -cho_solve(self._chol, self._G.T @ e).reshape(self.steps, 6)
        return np.clip(_smooth(correction + self.gain * du, self.smoothing), -bound, bound)
