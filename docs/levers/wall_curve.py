"""Validation curves of groups of `cspr train` runs (their validation records), set side by side at
equal wall time: is a trainer that makes more steps a second but worse steps worth it?

    python docs/levers/wall_curve.py LABEL=RUN[,RUN...] LABEL=RUN[,RUN...] [--rate LABEL=X ...]
        [--window 3] [--every 5] [--boot 2000]

Each group is one trainer, its runs its seeds; the first group is the reference. A run's curve is
the RMS ratio to the baseline at each validation (`ratio_rms_position` of its validation record,
eval/evaluations.npz, read as `cspr train` reads it on resume, so a run still in progress counts
too: the same validation plants at every evaluation, few episodes each, so each point is smoothed
over `--window` consecutive evaluations). `--rate LABEL=X` is the group's training rate relative to the
others (env steps per second, measured side by side: benchmarks/bench_policy_lag.py); groups not
named have rate 1. Wall time is steps / rate, so the curves are compared at steps x rate.

Printed: each group's mean curve against steps [95% bootstrap CI over seeds]; the same at equal
wall time; and the break-even rate: the step at which the reference's mean curve first reaches
the group's end figure, and so how much faster than the reference the group must run to be worth
its cost in wall time (above 1: the reference gets there sooner at equal rate).

The run folders are read, never written.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

from cspr_gym.core.errors import check_int
from cspr_gym.training.runs import final_history, read_evaluations

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from lever_table import parse_lever  # noqa: E402  (the lever table's LABEL=RUN[,RUN...])


def read_curve(run: pathlib.Path) -> tuple[np.ndarray, np.ndarray]:
    """(timesteps, ratio) of a run's validation record, in step order, on the run's final history
    (a step a resumed segment evaluated again keeps its last evaluation). The record is checked
    from its arrays' headers before it is read (read_evaluations). Refused by name: no record, a
    record with no RMS ratio at some step (an older cspr_gym's)."""
    record = read_evaluations(run)
    if not record:
        raise ValueError(f"run {str(run)!r} has no validation record (eval/evaluations.npz of a cspr train "
                         f"run folder, from its first evaluation on)")
    keep = final_history(record["timesteps"])
    steps, ratio = np.asarray(record["timesteps"])[keep].astype(int), np.asarray(record["ratio_rms_position"])[keep]
    missing = steps[~np.isfinite(ratio)]
    if len(missing):
        raise ValueError(f"run {str(run)!r}: its validation record has no RMS ratio to the baseline at step(s) "
                         f"{missing[:5].tolist()} (a record of an older cspr_gym)")
    order = np.argsort(steps, kind="stable")
    return steps[order], ratio[order]


def group_curves(runs: list[pathlib.Path], window: int) -> tuple[np.ndarray, np.ndarray]:
    """(steps, curves [seed, evaluation]) over the steps every run of the group evaluated at,
    each run's curve smoothed by a running mean over `window` evaluations (the first window-1
    points left out)."""
    curves = [read_curve(r) for r in runs]
    common = sorted(set.intersection(*(set(s.tolist()) for s, _ in curves)))
    if len(common) < window:
        raise ValueError(f"runs {[str(r) for r in runs]!r} share {len(common)} evaluation steps; "
                         f"--window {window} needs at least that many")
    kernel = np.ones(window) / window
    smoothed = []
    for steps, ratio in curves:
        keep = np.isin(steps, common)
        smoothed.append(np.convolve(ratio[keep], kernel, mode="valid"))
    return np.array(common[window - 1:]), np.array(smoothed)


def boot_mean(values: np.ndarray, rng: np.random.Generator, boot: int) -> tuple[float, float, float]:
    """Mean over the first axis (seeds) with a 95% percentile bootstrap CI over seeds."""
    idx = rng.integers(0, len(values), size=(boot, len(values)))
    means = values[idx].mean(axis=1)
    return float(values.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def first_reach(steps: np.ndarray, mean_curve: np.ndarray, level: float) -> float:
    """The step at which a mean curve first comes down to `level`, interpolated between
    evaluations (nan: never)."""
    below = np.nonzero(mean_curve <= level)[0]
    if not len(below):
        return float("nan")
    i = below[0]
    if i == 0:
        return float(steps[0])
    x0, x1, y0, y1 = steps[i - 1], steps[i], mean_curve[i - 1], mean_curve[i]
    return float(x0 + (y0 - level) / (y0 - y1) * (x1 - x0))


def parse_group(text: str) -> tuple[str, list[pathlib.Path]]:
    label, runs = parse_lever(text)
    return label, [pathlib.Path(r) for r in runs]


def parse_rate(text: str, labels: list[str]) -> tuple[str, float]:
    label, sep, value = text.partition("=")
    if label not in labels:
        raise ValueError(f"--rate {text!r}: {label!r} is not a group; groups are {labels!r}")
    try:
        rate = float(value) if sep else float("nan")
    except ValueError:
        rate = float("nan")
    if not np.isfinite(rate) or rate <= 0:
        raise ValueError(f"--rate {text!r}: expected LABEL=X with X a positive number")
    return label, rate


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("groups", nargs="+", metavar="LABEL=RUN[,RUN...]")
    ap.add_argument("--rate", action="append", default=[], metavar="LABEL=X",
                    help="a group's training rate relative to the others (default 1)")
    ap.add_argument("--window", type=int, default=3, help="evaluations each point is smoothed over (1-20)")
    ap.add_argument("--every", type=int, default=5, help="print every Nth smoothed evaluation (1-100)")
    ap.add_argument("--boot", type=int, default=2000, help="bootstrap resamples (100-100000)")
    args = ap.parse_args(argv)
    if len(args.groups) < 2:
        ap.error(f"at least two groups are needed (the first is the reference); got {len(args.groups)}")
    try:
        check_int("--window", args.window, low=1, high=20)
        check_int("--every", args.every, low=1, high=100)
        check_int("--boot", args.boot, low=100, high=100000)
        groups = dict(parse_group(g) for g in args.groups)
        if len(groups) != len(args.groups):
            raise ValueError(f"group labels must differ; got {[parse_group(g)[0] for g in args.groups]!r}")
        rates = {label: 1.0 for label in groups}
        rates.update(parse_rate(r, list(groups)) for r in args.rate)
        curves = {label: group_curves(runs, args.window) for label, runs in groups.items()}
    except ValueError as e:
        ap.error(str(e))
    rng = np.random.default_rng(0)
    labels = list(groups)
    ref = labels[0]
    print(f"RMS ratio to the baseline on the runs' validation plants, each point the mean of {args.window} "
          f"evaluations, mean over seeds [95% bootstrap CI over seeds]")
    print("seeds: " + ", ".join(f"{g} {len(groups[g])}" for g in labels)
          + "; rates: " + ", ".join(f"{g} {rates[g]:g}" for g in labels))

    def cell(label: str, step: float) -> str:
        """The group's seeds at `step`, linear between its evaluations ("-" outside them)."""
        steps, c = curves[label]
        if not steps[0] <= step <= steps[-1]:
            return "-"
        at = np.array([np.interp(step, steps, seed) for seed in c])
        m, lo, hi = boot_mean(at, rng, args.boot)
        return f"{m:.3f} [{lo:.3f}, {hi:.3f}]"

    tables = [("against steps", "steps", {g: 1.0 for g in labels})]
    if any(r != 1.0 for r in rates.values()):
        tables.append(("at equal wall time (wall time in steps of a rate-1 trainer; each group at wall x its rate)",
                       "wall", rates))
    for heading, axis, scale in tables:
        print(f"\n{heading}")
        print(f"| {axis} | " + " | ".join(labels) + " |")
        print("|---|" + "---|" * len(labels))
        ref_steps = curves[ref][0]
        for step in ref_steps[::-1][::args.every][::-1]:
            wall = step / scale[ref]
            print(f"| {wall:,.0f} | " + " | ".join(cell(g, wall * scale[g]) for g in labels) + " |")

    print(f"\nbreak-even against {ref}: the step at which {ref}'s mean curve first reaches each group's end figure")
    print(f"| group | end step | end figure | {ref} reaches it at | rate needed over {ref} | rate given |")
    print("|---|---|---|---|---|---|")
    ref_steps, ref_c = curves[ref]
    for label in labels[1:]:
        if groups[label] == groups[ref]:  # the same runs at another rate: at equal steps they are the reference
            print(f"| {label} | the runs of {ref} | - | - | - | {rates[label] / rates[ref]:.2f} |")
            continue
        steps, c = curves[label]
        end = c[:, -1]
        reach = first_reach(ref_steps, ref_c.mean(axis=0), float(end.mean()))
        idx_r = rng.integers(0, len(ref_c), size=(args.boot, len(ref_c)))
        idx_g = rng.integers(0, len(end), size=(args.boot, len(end)))
        need = np.array([steps[-1] / first_reach(ref_steps, ref_c[ir].mean(axis=0), float(end[ig].mean()))
                         for ir, ig in zip(idx_r, idx_g)])
        reached = np.isfinite(need)
        lo_need, hi_need = np.percentile(need[reached], [2.5, 97.5]) if reached.any() else (np.nan, np.nan)
        need_txt = "below 1: never reached" if not np.isfinite(reach) else (
            f"{steps[-1] / reach:.2f} [{lo_need:.2f}, {hi_need:.2f}]"
            + ("" if reached.all() else f" ({(~reached).sum()} of {args.boot} resamples never reached)"))
        m, lo, hi = boot_mean(end, rng, args.boot)
        print(f"| {label} | {steps[-1]:,} | {m:.3f} [{lo:.3f}, {hi:.3f}] | "
              f"{'-' if not np.isfinite(reach) else f'{reach:,.0f}'} | {need_txt} | {rates[label] / rates[ref]:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
