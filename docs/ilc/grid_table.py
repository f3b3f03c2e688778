"""The table of the learning-law study (docs/ilc.md, "Learning laws"): one row per `cspr
learn-ilc ... --json` log in a folder (docs/ilc/grid/*.log, written by docs/ilc/grid.sh).

The choice is made on training plants: the RMS of the last 8 batches (the same training plants
for every setting of one seed, since the batches are drawn from the seed in the same order; the
norm-optimal law draws its identification plants first). Validation figures are reported beside
it, never used to choose.

    python docs/ilc/grid_table.py docs/ilc/grid
"""

import json
import math
import pathlib
import sys


def record(path: pathlib.Path) -> dict | None:
    text = path.read_text()
    start = text.find("\n{")
    return None if start < 0 else json.loads(text[start:])  # None: still running, or not run with --json


def row(name: str, rec: dict) -> str:
    s, curve = rec["settings"], rec["curve"]
    batches = [r["training"]["rms_position_mm"] for r in curve if "training" in r][-8:]
    train = math.sqrt(sum(b * b for b in batches) / len(batches))
    val = [r for r in curve if "validation" in r]
    first, last = val[0]["validation"], val[-1]["validation"]
    law = (f"p_type gain {s['gain']:g}, lead {s['lead']}, Q {s['smoothing']:g}" if s["law"] == "p_type" else
           f"norm_optimal gain {s['gain']:g}, weight {s['weight']:g}, Q {s['smoothing']:g}, {s['taps']} taps")
    scale = rec["env_kwargs"].get("action_scale_mm", 10)
    return (f"| {name} | {scale:g} | {law} | {rec['training_episodes']} | {train:.3f} | "
            f"{first['rms_position_mm']:.3f} -> {last['rms_position_mm']:.3f} | {last['slack_time_s']:.2f} | "
            f"{100 * curve[-1]['table_at_bound']:.1f}% | {rec['wall_time_s']:.0f} |")


def main(folder: str) -> int:
    logs = sorted(pathlib.Path(folder).glob("*.log"))
    print("| run | action scale [mm] | law | training episodes | last 8 batches RMS [mm] (training plants: "
          "the choice) | validation RMS [mm], start -> end | validation slack [s] | table at bound | wall [s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for p in logs:
        rec = record(p)
        print(row(p.stem, rec) if rec else f"| {p.stem} | (no record yet) |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "docs/ilc/grid"))
