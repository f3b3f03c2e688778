"""The correction bound every controller acts through, measured (docs/ilc.md, "Authority").

For each motion and each action scale: an ILC table learned on training plants (`cspr
learn-ilc`'s learner, the same settings at every scale), then the feedforward baseline, the
task-space PI, the repetitive controller and that ILC on the same validation plants and noise,
with slack and the largest tension beside the RMS, and how often the ILC's output sits at its
bound. Tables go to OUT/tables/, the figures to OUT/authority.json and OUT/authority.md (OUT is
made by this script, or one it made before: nothing else is written).

    python docs/ilc/authority.py --out docs/ilc/authority [--scales 10,15,20,30] [--plants 10]
"""

import argparse
import json
import pathlib
import sys

import numpy as np

import cspr_gym  # noqa: F401
from cspr_gym import env_id
from cspr_gym.control.controllers import make_controller
from cspr_gym.evaluation.scoreboard import compare, held_out_plant_seeds, run_controllers, scoreboard, summary
from cspr_gym.training.ilc import IlcSettings, learn

MARK = ".cspr-ilc-study"


def out_folder(path: str) -> pathlib.Path:
    """The study's folder: made here, or one this script made (it holds MARK)."""
    p = pathlib.Path(path)
    if p.exists() and not (p / MARK).is_file():
        raise SystemExit(f"--out {path!r} exists and is not a folder this script made; name a new folder")
    (p / "tables").mkdir(parents=True, exist_ok=True)
    (p / MARK).touch()
    return p


def study(motion: str, scale: float, plants: int, settings: IlcSettings, folder: pathlib.Path) -> dict:
    kwargs = {"action_scale_mm": scale}
    table = folder / "tables" / f"{motion}_{scale:g}mm.json"
    rec = learn(env_id(motion), kwargs, settings, out=table, force=True, log=lambda *_: None)
    seeds = held_out_plant_seeds(plants, 0, "validation")
    import gymnasium as gym

    env = gym.make(env_id(motion), **kwargs, plant_seeds="validation").unwrapped
    ilc = make_controller("ilc", env.control_context(), table=str(table))
    runs, transition_s = run_controllers(env_id(motion), {**kwargs, "plant_seeds": "validation"},
                                         ["feedforward", "task_pi", "repetitive"], seeds, list(range(plants)),
                                         extra={"ilc": (env, ilc)})
    board = scoreboard(runs, transition_s)
    m = {n: summary(e, transition_s) for n, e in runs.items()}
    at_bound = []
    for plant in seeds[:2]:  # how often the ILC's output sits at its bound, on two plants
        obs, _ = env.reset(seed=0, options={"plant_seed": plant})
        ilc.reset()
        done = False
        while not done:
            a = ilc(obs)
            at_bound.append(np.mean(np.abs(a) >= 1 - 1e-9))
            obs, _, t, tr, _ = env.step(a.astype(np.float32))
            done = t or tr
    rep = {"motion": motion, "action_scale_mm": scale, "validation_plants": seeds,
           "training_episodes": rec["training_episodes"], "learning_wall_time_s": rec["wall_time_s"],
           "ilc_at_bound": float(np.mean(at_bound)),
           "controllers": {n: {k: m[n][k] for k in ("rms_position_mm", "rms_orientation_deg", "slack_time_s",
                                                    "tension_max_N", "tension_min_N")} for n in m},
           "ilc_vs_repetitive": compare(runs["ilc"], runs["repetitive"]),
           "comparisons": board["comparisons"]}
    return rep


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--motions", default="combined,ellipse")
    ap.add_argument("--scales", default="10,15,20,30")
    ap.add_argument("--plants", type=int, default=10)
    ap.add_argument("--iterations", type=int, default=IlcSettings.iterations)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    scales = [float(x) for x in a.scales.split(",")]
    if any(not 0 < s <= 100 for s in scales):
        raise SystemExit(f"--scales must be action scales in (0, 100] mm; got {a.scales!r}")
    folder = out_folder(a.out)
    settings = IlcSettings(iterations=a.iterations, seed=a.seed, validation_plants=0)
    rows = []
    for motion in a.motions.split(","):
        for s in scales:
            r = study(motion, s, a.plants, settings, folder)
            rows.append(r)
            c = r["controllers"]
            print(f"{motion} {s:g} mm: " + ", ".join(f"{n} {c[n]['rms_position_mm']:.3f} mm" for n in c)
                  + f"; ilc/repetitive {r['ilc_vs_repetitive']['ratio_rms_position']:.3f}", flush=True)
            (folder / "authority.json").write_text(json.dumps(rows, indent=2))
    lines = ["| motion | action scale [mm] | controller | RMS position [mm] | RMS orientation [deg] | slack [s] | "
             "max tension [N] |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        for n, m in r["controllers"].items():
            lines.append(f"| {r['motion']} | {r['action_scale_mm']:g} | {n} | {m['rms_position_mm']:.3f} | "
                         f"{m['rms_orientation_deg']:.3f} | {m['slack_time_s']:.3f} | {m['tension_max_N']:.3f} |")
    lines += ["", "| motion | action scale [mm] | ILC / repetitive, RMS [95% CI] | ILC at its bound | "
              "training episodes |", "|---|---|---|---|---|"]
    for r in rows:
        c = r["ilc_vs_repetitive"]
        ci = c["ratio_rms_position_ci95"]
        lines.append(f"| {r['motion']} | {r['action_scale_mm']:g} | {c['ratio_rms_position']:.3f} "
                     f"[{ci[0]:.3f}, {ci[1]:.3f}] | {100 * r['ilc_at_bound']:.1f}% | {r['training_episodes']} |")
    (folder / "authority.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
