"""Issue 21's lever table at equal wall time: each lever's runs (one per seed, the model at the end
of the budget) and a controller that needs no reinforcement learning (`--against`, the repetitive
controller by default; `ilc` for the residuals on the ILC base) on the same validation plants with
the same noise; per lever the RMS position ratio to that controller per plant, its IQM over seeds
and plants with rliable's 95% stratified bootstrap CI (seeds resampled within each plant), the
mean orientation error, slack and env steps per second over the seeds, and the step at which
each run's validation curve leaves its base (`--leaves`: the first evaluation whose RMS ratio to
the baseline is 5% below the base controller's own on the run's validation episodes; "-" where it
never is).

    python docs/levers/lever_table.py [--plants 20] [--jobs 2] [--against repetitive] [--leaves]
        [--out docs/levers/lever_table] [LABEL=RUN[,RUN...] ...]

Without LABEL=RUN arguments it scores the equal-wall-time sweeps of docs/levers.md (their run
folders under sweeps/, which are not committed: the sweeps' commands remake them). It prints the
markdown table and writes it (OUT.md) with every per-plant figure (OUT.json).
"""

import argparse
import json
import pathlib
import sys
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from cspr_gym.core.atomic import atomic_write
from cspr_gym.core.errors import check_choice, check_int
from cspr_gym.core.outputs import check_output_file
from cspr_gym.evaluation.evaluate import all_controllers, evaluate
from cspr_gym.training.callbacks import zero_residual_validation
from cspr_gym.training.config import load_config
from cspr_gym.training.runs import read_evaluations
from cspr_gym.training.sweep import interval_estimates

NAMES = {"repetitive": "the repetitive controller", "task_pi": "the task-space PI", "ilc": "the ILC",
         "feedforward": "the feedforward baseline"}  # in the table's words
W = "max_wall_time_s=1200"
LEVERS = {  # label: run folders, one per seed
    "the recipe (PPO, MLP)": [f"sweeps/combined_wall1200/p0-w_orientation=0.5_{W}/seed{s}" for s in (0, 1)],
    "w_orientation 1.0 (shared the machine)": [f"sweeps/combined_wall1200/p1-w_orientation=1.0_{W}/seed{s}"
                                               for s in (0, 1)],
    "recurrent (RecurrentPPO, LSTM 64)": [f"sweeps/combined_lstm/p0-{W}/seed{s}" for s in (0, 1)],
    "reference preview (5, 15, 40 steps)": [f"sweeps/combined_preview/p0-{W}/seed{s}" for s in (0, 1)],
    "off-policy (SAC)": [f"sweeps/combined_sac/p0-{W}/seed{s}" for s in (0, 1)],
}


def leaves_base(run: str) -> dict:
    """Where a run's validation curve leaves its base: the base controller alone (a zero residual)
    on the run's own validation episodes, as a ratio to the baseline, and the first evaluation 5%
    below it (None where none is)."""
    folder = pathlib.Path(run)
    cfg = load_config(folder / "config.yaml")
    _, base_rms, _ = zero_residual_validation(cfg)
    _, ff_rms, _ = zero_residual_validation(cfg, feedforward=True)
    record = read_evaluations(folder)
    below = [int(t) for t, r in zip(record["timesteps"], record["ratio_rms_position"]) if r < 0.95 * base_rms / ff_rms]
    return {"base_ratio_to_baseline": base_rms / ff_rms, "leaves_base_at": below[0] if below else None,
            "best_ratio_to_baseline": float(np.min(record["ratio_rms_position"]))}


def score(run: str, plants: int, against: str = "repetitive", leaves: bool = False) -> dict:
    """One run's model and the controller `against` on the first `plants` validation plants."""
    rep = evaluate(run, episodes=plants, plant_set="validation", controllers=[against, "policy"])
    meta = json.loads((pathlib.Path(run) / "agent.json").read_text())
    pol, ref = rep["controllers"]["policy"], rep["controllers"][against]
    return {"run": run, "plant_seeds": rep["plant_seeds"], "num_timesteps": meta["num_timesteps"],
            "wall_time_s": meta["wall_time_s"], "env_steps_per_s": meta["num_timesteps"] / meta["wall_time_s"],
            "ratio": (np.asarray(pol["per_episode_rms_position_mm"])
                      / np.asarray(ref["per_episode_rms_position_mm"])).tolist(),
            "rms_orientation_deg": pol["rms_orientation_deg"], "slack_time_s": pol["slack_time_s"],
            "against": against,
            against: {k: ref[k] for k in ("rms_position_mm", "rms_orientation_deg", "slack_time_s")},
            **(leaves_base(run) if leaves else {})}


def table(levers: dict[str, list[dict]]) -> str:
    """The markdown table of the scored levers."""
    matrices = {k: np.array([r["ratio"] for r in runs]) for k, runs in levers.items()}  # (seeds, plants)
    est = interval_estimates(matrices, reps=2000)
    any_run = next(iter(levers.values()))[0]
    against = any_run.get("against", "repetitive")
    name = NAMES.get(against, f"the {against} controller")
    first = any_run[against]
    n = next(iter(matrices.values())).shape[1]
    leaves = "leaves_base_at" in any_run
    rows = [f"| lever | seeds | env steps (steps/s) | RMS ratio to {name}, IQM [95% CI] | "
            f"orientation (deg; {against} {first['rms_orientation_deg']:.4g}) | slack (s; {against} "
            f"{first['slack_time_s']:.4g}) |" + (" leaves its base at step (base; best ratio to the baseline) |"
                                                 if leaves else ""),
            "|---|---|---|---|---|---|" + ("---|" if leaves else "")]
    for k, runs in levers.items():
        _, iqm, _, (lo, hi) = est[k]
        steps = ", ".join(f"{r['num_timesteps']:,}" for r in runs)
        rate = ", ".join(f"{r['env_steps_per_s']:.0f}" for r in runs)
        row = (f"| {k} | {len(runs)} | {steps} ({rate}) | {iqm:.3f} [{lo:.3f}, {hi:.3f}] | "
               f"{np.mean([r['rms_orientation_deg'] for r in runs]):.3f} | "
               f"{np.mean([r['slack_time_s'] for r in runs]):.3f} |")
        if leaves:
            row += " " + ", ".join(f"{'-' if r['leaves_base_at'] is None else format(r['leaves_base_at'], ',')} "
                                   f"({r['base_ratio_to_baseline']:.3f}; {r['best_ratio_to_baseline']:.3f})"
                                   for r in runs) + " |"
        rows.append(row)
    seeds = any_run["plant_seeds"]
    return (f"{n} validation plants (seeds {seeds[0]}..{seeds[-1]}), the same for every run and {name}; each "
            f"run's model at the end of its budget\n\n" + "\n".join(rows))


def _is_lever_table(path: pathlib.Path) -> bool:
    """Whether path holds a lever table's JSON (this script's: {label: [{"run": ..., ...}, ...]})."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(doc, dict) and bool(doc) and all(
        isinstance(v, list) and v and all(isinstance(r, dict) and "run" in r for r in v) for v in doc.values())


def _is_lever_markdown(path: pathlib.Path) -> bool:
    """Whether path holds a lever table's markdown (this script's: a heading line, then a table)."""
    text = path.read_text(errors="replace")
    return "validation plants (seeds" in text[:300] and text.endswith("|\n")


def parse_lever(text: str) -> tuple[str, list[str]]:
    """LABEL=RUN[,RUN...] from the command line: a label and at least one run."""
    label, sep, runs = text.partition("=")
    folders = [r for r in runs.split(",") if r]
    if not sep or not label or not folders:
        raise ValueError(f"a lever is LABEL=RUN[,RUN...]; got {text!r}")
    return label, folders


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("levers", nargs="*", metavar="LABEL=RUN[,RUN...]")
    ap.add_argument("--plants", type=int, default=20, help="validation plants (at least 2)")
    ap.add_argument("--out", default="docs/levers/lever_table", help="OUT.md and OUT.json are written")
    ap.add_argument("--jobs", type=int, default=2, help="evaluations at once (processes)")
    ap.add_argument("--against", default="repetitive", help="the controller the ratios are to (a classical "
                    "controller, or ilc)")
    ap.add_argument("--leaves", action="store_true", help="also the step at which each run's curve leaves its base")
    args = ap.parse_args(argv)
    try:
        check_int("--plants", args.plants, low=2, high=1000)
        check_int("--jobs", args.jobs, low=1, high=64)
        spec = dict(parse_lever(t) for t in args.levers) if args.levers else LEVERS
        check_choice("--against", args.against, [c for c in all_controllers() if c != "policy"])
    except ValueError as e:
        ap.error(str(e))
    out = pathlib.Path(args.out)
    if out.suffix:
        ap.error(f"--out is OUT, without a suffix (OUT.md and OUT.json are written); got {args.out!r}")
    try:  # the writing rule: only over a table this script wrote, never an agent's or a run's file
        check_output_file(out.with_suffix(".json"), "--out", own=_is_lever_table)
        check_output_file(out.with_suffix(".md"), "--out", own=_is_lever_markdown)
    except (OSError, ValueError) as e:
        ap.error(str(e))
    missing = [r for runs in spec.values() for r in runs if not (pathlib.Path(r) / "agent.json").is_file()]
    if missing:
        ap.error(f"no finished run at {missing}: remake it with the sweep command of docs/levers.md")
    unique = list(dict.fromkeys(r for runs in spec.values() for r in runs))  # each run scored once
    if args.jobs == 1:
        done = [score(r, args.plants, args.against, args.leaves) for r in unique]
    else:
        with ProcessPoolExecutor(args.jobs) as pool:  # each evaluation on one core
            done = list(pool.map(score, unique, [args.plants] * len(unique), [args.against] * len(unique),
                                 [args.leaves] * len(unique)))
    by_run = dict(zip(unique, done))
    scored = {k: [by_run[r] for r in runs] for k, runs in spec.items()}
    text = table(scored)
    print(text)
    atomic_write(str(out.with_suffix(".md")), lambda f: f.write(text + "\n"))
    atomic_write(str(out.with_suffix(".json")), lambda f: json.dump(scored, f, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
