"""What PPO's updates logged in `cspr train` runs (their TensorBoard log, `RUN/tb/`): for each run
and tag, how many updates logged it and its median, 90th percentile and largest value. Used for
the policy-lag records in docs/benchmarks.md (how far the lag moves the behaviour policy, and how
much of each update the clip takes).

    python docs/levers/train_log.py RUN [RUN ...] [--tags TAG,TAG,...]

(default tags: train/approx_kl, train/clip_fraction, train/behaviour_kl,
train/behaviour_weight_max, train/behaviour_left_out)

A tag a run did not log (the behaviour_* tags come only from `lag_correction: decoupled`) is shown
as "-"; a tag no run logged is refused by name.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

DEFAULT_TAGS = ("train/approx_kl", "train/clip_fraction", "train/behaviour_kl", "train/behaviour_weight_max",
                "train/behaviour_left_out")


def scalars(run: pathlib.Path) -> dict[str, np.ndarray]:
    """tag -> the values a run's TensorBoard log holds for it, in step order (every events file under RUN/tb/)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    found: dict[str, list] = {}
    for events in sorted((run / "tb").glob("**/events.out.tfevents.*")):
        log = EventAccumulator(str(events), size_guidance={"scalars": 0})
        log.Reload()
        for tag in log.Tags()["scalars"]:
            found.setdefault(tag, []).extend((e.step, e.value) for e in log.Scalars(tag))
    return {tag: np.array([v for _, v in sorted(pairs)]) for tag, pairs in found.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="cspr train run folders")
    ap.add_argument("--tags", default=",".join(DEFAULT_TAGS), help="comma-separated TensorBoard scalar tags")
    args = ap.parse_args(argv)
    tags = [t for t in args.tags.split(",") if t]
    if not tags:
        ap.error(f"--tags must name at least one tag; got {args.tags!r}")
    runs = [pathlib.Path(r) for r in args.runs]
    for run in runs:
        if not run.is_dir() or not list((run / "tb").glob("**/events.out.tfevents.*")):
            ap.error(f"run {str(run)!r} has no TensorBoard log under {str(run / 'tb')!r} (a cspr train run folder)")
    logs = {run: scalars(run) for run in runs}
    missing = [t for t in tags if not any(t in log for log in logs.values())]
    if missing:
        have = sorted(set().union(*logs.values()))
        ap.error(f"--tags: no run logged {missing!r}; they logged {have!r}")
    print("| run | tag | updates logged | median | p90 | max |")
    print("|---|---|---|---|---|---|")
    for run, log in logs.items():
        for tag in tags:
            v = log.get(tag)
            if v is None or not len(v):
                print(f"| {run} | {tag} | 0 | - | - | - |")
                continue
            print(f"| {run} | {tag} | {len(v)} | {np.median(v):.4f} | {np.percentile(v, 90):.4f} | {v.max():.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
