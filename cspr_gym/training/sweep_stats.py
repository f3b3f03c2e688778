"""`cspr sweep`'s aggregate: every grid point over its seeds with rliable (mean, IQM and 95%
stratified bootstrap CIs over seeds, stratified by validation plant), as sweep.md, sweep.csv,
sweep.json and sweep_curves.png."""

from __future__ import annotations

import csv
import io
import json
import pathlib
import warnings

import numpy as np

from cspr_gym.core.atomic import atomic_json, atomic_write
from cspr_gym.core.files import read_json
from cspr_gym.training.agent_files import MANIFEST
from cspr_gym.training.sweep_grid import SweepError


def trial_state(trial_dir: str | pathlib.Path) -> dict:
    """A trial's state on disk: finished (the whole run done, or stopped by its max_wall_time_s:
    a completed run), resumable (a run folder, not done) or new; with its steps and wall time."""
    d = pathlib.Path(trial_dir)
    state = {"status": "new", "num_timesteps": 0, "wall_time_s": 0.0}

    def record(name: str, keys: tuple) -> dict:
        doc = read_json(d / name, "trial record")
        if not isinstance(doc, dict) or not all(isinstance(doc.get(k), (int, float)) for k in keys):
            raise SweepError(f"trial record {str(d / name)!r} is damaged (it must hold {', '.join(keys)})")
        return doc

    if (d / "progress.json").is_file():
        p = record("progress.json", ("num_timesteps", "wall_time_s"))
        state.update(num_timesteps=int(p["num_timesteps"]), wall_time_s=float(p["wall_time_s"]))
    if (d / "config.yaml").is_file():
        state["status"] = "resumable"
    if (d / MANIFEST).is_file():
        m = record(MANIFEST, ("num_timesteps", "total_timesteps"))
        done = int(m["num_timesteps"]) >= int(m["total_timesteps"]) or m.get("stopped_by_wall_time_limit") is True
        if not m.get("interrupted") and done:
            state.update(status="finished", num_timesteps=int(m["num_timesteps"]),
                         wall_time_s=float(m.get("wall_time_s") or state["wall_time_s"]))
    return state


METRICS = (  # (column, heading, what it is)
    ("final_reward", "final reward", "the validation reward at the last evaluation"),
    ("best_reward", "best reward", "the best validation reward of the run"),
    ("final_ratio", "final RMS ratio", "the validation RMS position error at the last evaluation, as a ratio to the "
     "feedforward baseline's on the same plants and noise"),
    ("ratio_at_best", "RMS ratio at best", "that ratio for the best-reward model, the one `cspr ship` takes"),
)


def trial_scores(trial: dict) -> dict | None:
    """Per trial: the final and best validation reward and RMS ratio, per validation plant and
    pooled (None before its first evaluation)."""
    from cspr_gym.training.runs import final_history, read_evaluations

    d = pathlib.Path(trial["dir"])
    if not (d / "eval" / "evaluations.npz").is_file():
        return None
    rec = read_evaluations(d)
    steps = np.asarray(rec["timesteps"])
    keep = final_history(steps)
    results = np.asarray(rec["results"], float)[keep]
    ratios = np.asarray(rec["ratio_rms_position_episodes"], float)[keep]
    pooled = np.asarray(rec["ratio_rms_position"], float)[keep]
    means = results.mean(axis=1)
    best = int(np.argmax(means))
    state = trial_state(d)
    return {"steps": steps[keep], "wall_time_s": np.asarray(rec["wall_time_s"], float)[keep],
            "reward": results, "ratio": ratios, "pooled_ratio": pooled, "best": best, "state": state,
            "row": {"final_reward": float(means[-1]), "best_reward": float(means[best]),
                    "final_ratio": float(pooled[-1]), "ratio_at_best": float(pooled[best]),
                    "best_step": int(steps[keep][best]), "num_timesteps": state["num_timesteps"],
                    "wall_time_s": state["wall_time_s"], "status": state["status"]}}


def _scores_at(score: dict, key: str, i: int) -> np.ndarray:
    """One trial's evaluation i on each validation plant: "reward", or "ratio" (the pooled ratio
    where an older record lacks the per-plant one)."""
    if key == "reward":
        return score["reward"][i]
    per = score["ratio"][i]
    return per if np.all(np.isfinite(per)) else np.array([score["pooled_ratio"][i]])


def _per_plant(score: dict, metric: str) -> np.ndarray:
    """A trial's scores on each validation plant for a METRICS column."""
    i = -1 if metric.startswith("final") else score["best"]
    return _scores_at(score, "reward" if metric.endswith("reward") else "ratio", i)


def interval_estimates(matrices: dict[str, np.ndarray], reps: int, seed: int = 0):
    """rliable's mean and IQM with 95% stratified bootstrap CIs (runs resampled within each
    validation plant): {name: (mean, iqm, (mean_lo, mean_hi), (iqm_lo, iqm_hi))}."""
    from rliable import library as rly
    from rliable import metrics

    def func(x):
        return np.array([metrics.aggregate_mean(x), metrics.aggregate_iqm(x)])

    with warnings.catch_warnings():  # arch (under rliable) deprecates the RandomState rliable hands it
        warnings.simplefilter("ignore", FutureWarning)
        point, ci = rly.get_interval_estimates(matrices, func, reps=reps, random_state=np.random.RandomState(seed))
    return {k: (float(point[k][0]), float(point[k][1]), (float(ci[k][0][0]), float(ci[k][1][0])),
                (float(ci[k][0][1]), float(ci[k][1][1]))) for k in matrices}


def aggregate(folder: pathlib.Path, trials: list[dict], reps: int = 2000) -> dict:
    """sweep.csv (a row per trial), sweep.json and sweep.md (each grid point over its seeds), and
    sweep_curves.png (IQM learning curves with 95% CI bands)."""
    folder = pathlib.Path(folder)
    scores = {id(t): trial_scores(t) for t in trials}
    rows = []
    for t in trials:
        s = scores[id(t)]
        rows.append({"point": t["point"], "seed": t["seed"], "settings": json.dumps(t["settings"]),
                     **(s["row"] if s else {"status": trial_state(t["dir"])["status"]})})
    columns = ["point", "seed", "settings", "status", "num_timesteps", "wall_time_s", "best_step",
               *[m[0] for m in METRICS]]

    def write_csv(f):
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})

    atomic_write(str(folder / "sweep.csv"), write_csv)
    points: dict[str, dict] = {}
    for t in trials:
        p = points.setdefault(t["point"], {"settings": t["settings"], "trials": [], "seeds": []})
        if scores[id(t)] is not None:
            p["trials"].append(scores[id(t)])
            p["seeds"].append(t["seed"])
    summary = {}
    for metric, _, _ in METRICS:
        matrices = {}
        for name, p in points.items():
            per = [_per_plant(s, metric) for s in p["trials"]]
            if per and len({len(x) for x in per}) == 1:
                matrices[name] = np.stack(per)  # runs x validation plants
        est = interval_estimates(matrices, reps) if matrices else {}
        for name, (mean, iqm, mean_ci, iqm_ci) in est.items():
            summary.setdefault(name, {})[metric] = {"mean": mean, "iqm": iqm, "mean_ci95": list(mean_ci),
                                                    "iqm_ci95": list(iqm_ci), "runs": int(matrices[name].shape[0]),
                                                    "plants": int(matrices[name].shape[1])}
    record = {"folder": str(folder), "bootstrap": f"rliable stratified bootstrap, {reps} resamples, 95% percentile "
              "CIs; runs (seeds) resampled within each validation plant",
              "points": {n: {"settings": p["settings"], "seeds": p["seeds"], **summary.get(n, {})}
                         for n, p in points.items()},
              "trials": rows}
    atomic_json(record, folder / "sweep.json")
    atomic_write(str(folder / "sweep.md"), lambda f: f.write(_markdown(record)))
    _plot_curves(folder, points, reps=max(200, reps // 4))
    return record


def _markdown(record: dict) -> str:
    out = [f"# Sweep {record['folder']}", "", f"Aggregates over seeds: {record['bootstrap']}. IQM: the mean of the "
           "middle half of the (seed, plant) scores.", ""]
    out += [f"- {heading}: {what}" for _, heading, what in METRICS]
    out += ["",
           "| grid point | seeds | " + " | ".join(f"{w} (IQM [95% CI]; mean)" for _, w, _ in METRICS) + " |",
           "|---|---|" + "---|" * len(METRICS)]
    for name, p in record["points"].items():
        cells = []
        for metric, _, _ in METRICS:
            m = p.get(metric)
            cells.append(f"{m['iqm']:.4g} [{m['iqm_ci95'][0]:.4g}, {m['iqm_ci95'][1]:.4g}]; {m['mean']:.4g}"
                         if m else "-")
        seeds = ",".join(str(s) for s in p["seeds"]) or "-"
        out.append(f"| {name} | {seeds} | " + " | ".join(cells) + " |")
    out += ["", "| grid point | seed | status | steps | wall time (s) | best at step | "
            + " | ".join(w for _, w, _ in METRICS) + " |", "|---|---|---|---|---|---|" + "---|" * len(METRICS)]
    for r in record["trials"]:
        vals = [f"{r[m]:.4g}" if m in r else "-" for m, _, _ in METRICS]
        out.append(f"| {r['point']} | {r['seed']} | {r['status']} | {r.get('num_timesteps', 0)} | "
                   f"{r.get('wall_time_s', 0.0):.0f} | {r.get('best_step', '-')} | " + " | ".join(vals) + " |")
    return "\n".join(out) + "\n"


def _plot_curves(folder: pathlib.Path, points: dict, reps: int) -> None:
    """Validation reward and RMS ratio against steps: per grid point the IQM over seeds (and
    plants) with a 95% stratified bootstrap band, on the steps every seed evaluated."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    axes = fig.subplots(1, 2)
    drawn = False
    for name, p in points.items():
        if not p["trials"]:
            continue
        common = sorted(set.intersection(*[set(s["steps"].tolist()) for s in p["trials"]]))
        if not common:
            continue
        for ax, key in zip(axes, ("reward", "ratio")):
            mats = []
            for step in common:
                per = []
                for s in p["trials"]:
                    per.append(_scores_at(s, key, int(np.nonzero(s["steps"] == step)[0][-1])))
                if len({len(x) for x in per}) != 1:
                    break
                mats.append(np.stack(per))
            if len(mats) != len(common):
                continue
            est = interval_estimates({str(k): m for k, m in zip(common, mats)}, reps)
            iqm = np.array([est[str(k)][1] for k in common])
            lo = np.array([est[str(k)][3][0] for k in common])
            hi = np.array([est[str(k)][3][1] for k in common])
            line, = ax.plot(common, iqm, label=f"{name} ({len(p['trials'])} seeds)")
            ax.fill_between(common, lo, hi, color=line.get_color(), alpha=0.2)
            drawn = True
    if not drawn:
        return
    axes[0].set(xlabel="env steps", ylabel="validation reward (IQM, 95% CI)")
    axes[1].set(xlabel="env steps", ylabel="validation RMS ratio to feedforward (IQM, 95% CI)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write(str(folder / "sweep_curves.png"), lambda f: f.write(buf.getvalue()), binary=True)
