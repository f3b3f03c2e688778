"""Issue 30's three-seed table: each seed's best model (runs/NAME_sK/best, `cspr train
configs/NAME.yaml --seed K --out runs/NAME_sK`) against the ILC on the same plants and noise,
first on 20 validation plants (the choice), then on 50 test plants (what is reported, for every
seed: the spread a reader can expect of the recipe). The seed shipped is, of those whose model
leaves the cables slack no longer than the ILC on the validation plants, the one with the lowest
RMS position error there (the lowest overall where none is).

    python docs/levers/ilc_base/seeds.py [--jobs 2] [NAME ...]   (default: combined_ilc ellipse_ilc)

Prints the markdown table and writes it (docs/levers/ilc_base/seeds.md) with every figure
(docs/levers/ilc_base/seeds.json).
"""

import argparse
import json
import pathlib
import sys
from concurrent.futures import ProcessPoolExecutor

from cspr_gym.core.atomic import atomic_write
from cspr_gym.core.outputs import begins_with, check_output_file
from cspr_gym.evaluation.evaluate import evaluate

ROOT = pathlib.Path(__file__).resolve().parents[3]
OUT = ROOT / "docs" / "levers" / "ilc_base" / "seeds"
SEEDS = (0, 1, 2)


def score(run: str, plant_set: str, episodes: int) -> dict:
    rep = evaluate(run, episodes=episodes, plant_set=plant_set, controllers=["ilc", "policy"])
    c = rep["comparisons"]["policy_vs_ilc"]
    pol, ilc = rep["controllers"]["policy"], rep["controllers"]["ilc"]
    return {"run": run, "plant_set": plant_set, "plants": episodes, "ratio": c["ratio_rms_position"],
            "ci95": c["ratio_rms_position_ci95"], "slack_difference_s": c["slack_time_difference_s"],
            "policy": {k: pol[k] for k in ("rms_position_mm", "rms_orientation_deg", "slack_time_s")},
            "ilc": {k: ilc[k] for k in ("rms_position_mm", "rms_orientation_deg", "slack_time_s")}}


def _is_seed_table(path: pathlib.Path) -> bool:
    """Whether path holds this script's JSON ({recipe: {"validation", "test", "shipped_seed"}})."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(doc, dict) and bool(doc) and all(
        isinstance(v, dict) and {"validation", "test", "shipped_seed"} <= set(v) for v in doc.values())


def choose(rows: list[dict]) -> int:
    """The index of the seed to ship: lowest validation RMS among those no slacker than the ILC."""
    calm = [i for i, r in enumerate(rows) if r["slack_difference_s"] <= 0] or list(range(len(rows)))
    return min(calm, key=lambda i: rows[i]["policy"]["rms_position_mm"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", default=["combined_ilc", "ellipse_ilc"])
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    runs = {n: [str(ROOT / "runs" / f"{n}_s{k}" / "best") for k in SEEDS] for n in args.names}
    missing = [r for rs in runs.values() for r in rs if not (pathlib.Path(r) / "agent.json").is_file()]
    if missing:
        ap.error(f"no best model at {missing}: train it with the command above")
    # the writing rule: only over this script's own table
    check_output_file(OUT.with_suffix(".json"), "the seed table", own=_is_seed_table)
    check_output_file(OUT.with_suffix(".md"), "the seed table", own=lambda p: begins_with(p, b"| recipe | seed |"))
    jobs = [(r, s, e) for rs in runs.values() for r in rs for s, e in (("validation", 20), ("test", 50))]
    with ProcessPoolExecutor(args.jobs) as pool:
        done = list(pool.map(score, *zip(*jobs)))
    by = {(d["run"], d["plant_set"]): d for d in done}
    lines = ["| recipe | seed | env steps of the model | validation (20 plants): RMS ratio to the ILC [95% CI], "
             "slack difference | test (50 plants): RMS ratio to the ILC [95% CI], slack difference | test RMS "
             "[mm] policy / ILC |", "|---|---|---|---|---|---|"]
    record = {}
    for name, rs in runs.items():
        val = [by[(r, "validation")] for r in rs]
        test = [by[(r, "test")] for r in rs]
        pick = choose(val)
        record[name] = {"validation": val, "test": test, "shipped_seed": SEEDS[pick]}
        for k, (v, t) in enumerate(zip(val, test)):
            steps = json.loads((pathlib.Path(rs[k]) / "agent.json").read_text()).get("num_timesteps")
            mark = " (shipped)" if k == pick else ""
            lines.append(f"| configs/{name}.yaml | {SEEDS[k]}{mark} | {steps:,} | {v['ratio']:.3f} "
                         f"[{v['ci95'][0]:.3f}, {v['ci95'][1]:.3f}], {v['slack_difference_s']:+.2f} s | "
                         f"{t['ratio']:.3f} [{t['ci95'][0]:.3f}, {t['ci95'][1]:.3f}], "
                         f"{t['slack_difference_s']:+.2f} s | "
                         f"{t['policy']['rms_position_mm']:.3f} / {t['ilc']['rms_position_mm']:.3f} |")
    text = "\n".join(lines)
    print(text)
    atomic_write(str(OUT.with_suffix(".md")), lambda f: f.write(text + "\n"))
    atomic_write(str(OUT.with_suffix(".json")), lambda f: json.dump(record, f, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
