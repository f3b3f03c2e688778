"""The `cspr` command line."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import warnings

from cspr_gym import env_id
from cspr_gym.control.controllers import CONTROLLERS
from cspr_gym.core.errors import InfeasibleTrajectoryError
from cspr_gym.core.outputs import begins_with, check_output_file, check_output_folder, json_with
from cspr_gym.core.trajectories import FAMILIES, TransitionFromRest, make_trajectory
from cspr_gym.values import parse_sets


def build_reference(name: str, sets: list[str] | None, transition_periods: int) -> TransitionFromRest:
    """The named trajectory with --set parameters, preceded by its transition from rest."""
    return TransitionFromRest(make_trajectory(name, **parse_sets(sets)), n_periods=transition_periods)


def _add_trajectory_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", help=f"trajectory family: {', '.join(FAMILIES)}")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="design or robot parameter (e.g. mu=1.0, theta0=pi/6, d=0); repeatable")
    p.add_argument("--transition-periods", type=int, default=4,
                   help="periods of the blend from rest (default 4)")
    p.add_argument("--allow-infeasible", action="store_true",
                   help="go on when a sufficient condition or an exact tension fails")


def cmd_trajectory(args) -> int:
    """`cspr trajectory`: feasibility, tensions and static workspace of a trajectory."""
    from cspr_gym.core.report import trajectory_report

    if args.plot:
        check_output_file(args.plot, "--plot", suffixes=(".png",))
    ref = build_reference(args.name, args.set, args.transition_periods)
    rep = trajectory_report(ref, allow_infeasible=args.allow_infeasible)
    if args.plot:
        from cspr_gym.plotting import plot_trajectory

        plot_trajectory(ref, args.plot)
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    print(f"trajectory {rep['trajectory']}: period {rep['period_s']:.4f} s, "
          f"omega {rep['omega_rad_s']:.4f} rad/s, transition {rep['transition_s']:.3f} s "
          f"({rep['transition_periods']} periods)")
    print("parameters: " + ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                                       for k, v in rep["parameters"].items() if v is not None))
    print("sufficient conditions:")
    for name, c in rep["conditions"].items():
        print(f"  {name:<16} {c['value']:>11.5g} {c['relation']:>2} {c['bound']:<11.5g} "
              f"{'holds' if c['holds'] else 'VIOLATED'}   {c['description']}")
    if not rep["conditions"]:
        print("  none in closed form for this family: the exact tensions below decide")
    for key in ref.trajectory.summary_figures:
        print(f"  {key:<16} {rep[key]:.5g}")
    print(f"exact tensions: {rep['tension_min_N']:.4f} .. {rep['tension_max_N']:.4f} N "
          f"(periodic {rep['periodic_tension_min_N']:.4f} .. {rep['periodic_tension_max_N']:.4f} N)")
    if rep["closed_form_max_rel_error"] is None:
        print("closed form: none for this family (the feedforward is the exact solve)")
    else:
        print(f"closed form vs exact solve: max relative error {rep['closed_form_max_rel_error']:.3g}")
    sw = rep["static_workspace"]
    beyond = ("its distance to the boundary is not defined (no static workspace at these orientations)"
              if sw["max_distance_m"] is None else f"up to {sw['max_distance_m']:.4f} m beyond its boundary")
    print(f"static workspace: {100 * sw['outside_fraction']:.1f}% of the period outside, {beyond}")
    if args.plot:
        print(f"plot written to {args.plot}")
    return 0


def add_trajectory(sub) -> None:
    """`cspr trajectory`'s arguments."""
    p = sub.add_parser("trajectory", help="plan a trajectory: feasibility, tensions, workspace")
    _add_trajectory_args(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="write the path and tension figure")
    p.set_defaults(func=cmd_trajectory)


def cmd_export(args) -> int:
    """`cspr export`: the set-points (pose, cable lengths, tensions) as CSV."""
    from cspr_gym.core.report import CSV_HEADER, export_csv

    check_output_file(args.out, "--out", own=lambda p: begins_with(p, CSV_HEADER.encode()), suffixes=(".csv",))
    ref = build_reference(args.name, args.set, args.transition_periods)
    from cspr_gym.core.feasibility import assert_feasible

    assert_feasible(ref, allow_infeasible=args.allow_infeasible)
    n = export_csv(args.out, ref, args.rate, args.periods)
    print(f"wrote {n} rows ({ref.duration:.3f} s transition + {args.periods} periods at "
          f"{args.rate:g} Hz) to {args.out}")
    return 0


def add_export(sub) -> None:
    """`cspr export`'s arguments."""
    p = sub.add_parser("export", help="write set-points (pose, cable lengths, tensions) as CSV")
    _add_trajectory_args(p)
    p.add_argument("--rate", type=float, required=True, metavar="HZ", help="sample rate")
    p.add_argument("--periods", type=int, required=True, metavar="N", help="periods after the transition")
    p.add_argument("--out", required=True, metavar="FILE.csv")
    p.set_defaults(func=cmd_export)


def cmd_baseline(args) -> int:
    """`cspr baseline`: the analytic baseline's error budget per plant condition."""
    from cspr_gym.control.budget import BUDGET_KEYS, error_budget

    ref = build_reference(args.name, args.set, args.transition_periods)
    from cspr_gym.core.feasibility import assert_feasible

    assert_feasible(ref, allow_infeasible=args.allow_infeasible)
    seed = None if args.nominal else args.seed
    rep = error_budget(ref, periods=args.periods, seed=seed, closed_form=args.closed_form)
    if args.controllers:
        from cspr_gym.evaluation.scoreboard import controller_budget

        rep["controllers"] = controller_budget(args.name, parse_sets(args.set), args.transition_periods,
                                               args.periods, seed)
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    plant = "default parameters" if seed is None else f"plant seed {seed}"
    print(f"baseline on {rep['trajectory']}: transition {rep['transition_s']:.2f} s + {args.periods} periods, "
          f"{plant}, feedforward {'closed form' if args.closed_form else 'exact'}")
    cols = ("condition",) + BUDGET_KEYS
    print(" ".join(f"{c:>20}" for c in cols))
    for cond, m in rep["conditions"].items():
        print(" ".join([f"{cond:>20}"] + [f"{m[k]:>20.4g}" for k in BUDGET_KEYS]))
    print(f"ideal plant, feedforward only, first period: {rep['ideal_open_loop_rms_mm']:.3f} mm RMS")
    if args.controllers:
        names = list(next(iter(rep["controllers"].values())))
        print("every controller through the env (errors at the policy rate, observation noise on): "
              "rms_position_mm / slack_time_s")
        print(" ".join(f"{c:>20}" for c in ("condition", *names)))
        for cond, row in rep["controllers"].items():
            print(" ".join([f"{cond:>20}"] + [f"{row[n]['rms_position_mm']:>11.4g} / {row[n]['slack_time_s']:<6.3g}"
                                              for n in names]))
    return 0


def add_baseline(sub) -> None:
    """`cspr baseline`'s arguments."""
    p = sub.add_parser("baseline", help="error budget of the analytic baseline on each plant condition")
    _add_trajectory_args(p)
    p.add_argument("--seed", type=int, default=0, help="plant randomisation seed (default 0)")
    p.add_argument("--nominal", action="store_true", help="default plant parameters instead of a seeded draw")
    p.add_argument("--periods", type=int, default=3, help="periods after the transition (default 3)")
    p.add_argument("--closed-form", action="store_true", help="the paper's closed-form feedforward")
    p.add_argument("--controllers", action="store_true",
                   help="also run the classical controllers on each condition, through the env")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_baseline)


def cmd_train(args) -> int:
    """`cspr train`: train or resume a run; exit 128+signal if a signal stopped it."""
    from cspr_gym.training.train import train

    out = train(args.config, timesteps=args.timesteps, seed=args.seed, out=args.out, resume=args.resume,
                progress_bar=not args.no_progress, init_from=args.init_from)
    interrupted = json.loads((out / "agent.json").read_text()).get("interrupted")
    if interrupted:  # the shell's convention, so `cspr train ... && cspr ship ...` does not ship
        return 128 + int(getattr(signal, interrupted))
    print(f"agent written to {out}")
    return 0


def add_train(sub) -> None:
    """`cspr train`'s arguments."""
    p = sub.add_parser("train", help="train a residual agent from a config (RL Zoo format; PPO, or the learner of "
                       "cspr: algo)")
    p.add_argument("config", help="YAML config, e.g. configs/combined.yaml (with --resume: the run's, or the same)")
    p.add_argument("--timesteps", type=int, help="override n_timesteps")
    p.add_argument("--seed", type=int, help="override the config's seed")
    p.add_argument("--out", help="run folder (default runs/<env>_s<seed>_<time>)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint")
    p.add_argument("--init-from", metavar="AGENT", help="start from this agent's weights and normalisation "
                   "(fine-tuning; overrides the config's cspr.init_from)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)


def cmd_sweep(args) -> int:
    """`cspr sweep`: seeds and a grid of training runs on Ray, then the aggregate table."""
    from cspr_gym.training.sweep import sweep

    folder = sweep(args.config, args.seeds, args.grid, address=args.address, cpus_per_trial=args.cpus_per_trial,
                   out=args.out, timesteps=args.timesteps)
    print((folder / "sweep.md").read_text())
    print(f"sweep written to {folder} (sweep.md, sweep.csv, sweep.json, sweep_curves.png)")
    return 0


def add_sweep(sub) -> None:
    """`cspr sweep`'s arguments."""
    p = sub.add_parser("sweep", help="seeds and a grid of cspr train runs on Ray (local or a cluster), "
                       "aggregated with rliable")
    p.add_argument("config", help="YAML config, e.g. configs/ellipse.yaml")
    p.add_argument("--seeds", required=True, help="seeds: a range 0-4, a list 0,3,7, or both 0-2,5")
    p.add_argument("--grid", action="append", metavar="KEY=V1,V2",
                   help="a config key and its values (learner argument, env keyword, cspr key; a dotted path "
                   "such as env_kwargs.w_slack or policy_kwargs.log_std_init where needed); repeat for a product")
    p.add_argument("--address", help="a Ray cluster's HOST:PORT (or ray://HOST:PORT, or auto); "
                   "default: a local Ray on this machine's cores")
    p.add_argument("--cpus-per-trial", type=int, default=1, help="Ray CPUs each trial takes (default 1)")
    p.add_argument("--timesteps", type=int, help="override n_timesteps of every trial")
    p.add_argument("--out", help="sweep folder (default sweeps/<config name>); rerun into it to continue")
    p.set_defaults(func=cmd_sweep)


def cmd_export_policy(args) -> int:
    """`cspr export-policy`: the agent's deterministic policy as ONNX with a JSON sidecar."""
    from cspr_gym.training.export import export_policy

    onnx_path, side = export_policy(args.agent or default_agent(), args.out)
    print(f"wrote {onnx_path} and {side}")
    return 0


def add_export_policy(sub) -> None:
    """`cspr export-policy`'s arguments."""
    p = sub.add_parser("export-policy", help="the agent's deterministic policy as ONNX (normalisation and clip "
                       "inside) with a JSON sidecar")
    p.add_argument("agent", nargs="?", help="agent folder (default: the shipped combined-motion agent)")
    p.add_argument("--out", required=True, metavar="POLICY.onnx")
    p.set_defaults(func=cmd_export_policy)


def cmd_learning_curve(args) -> int:
    """`cspr learning-curve`: redraw an agent's learning curve PNG."""
    import pathlib

    from cspr_gym.plotting import plot_learning_curve
    from cspr_gym.training.agents import resolve_agent_dir

    folder = resolve_agent_dir(args.agent)
    csv = folder / "learning_curve.csv"
    if not csv.is_file():
        raise FileNotFoundError(f"agent folder {str(folder)!r} has no learning_curve.csv")
    out = pathlib.Path(args.out) if args.out else folder / "plots" / "learning_curve.png"
    check_output_file(out, "--out", suffixes=(".png",), into_agent=args.out is None)  # the default: the agent's own
    plot_learning_curve(str(csv), str(out), f"{args.agent}: validation during training")
    print(f"wrote {out}")
    return 0


def add_learning_curve(sub) -> None:
    """`cspr learning-curve`'s arguments."""
    p = sub.add_parser("learning-curve", help="plot an agent's learning_curve.csv (cspr ship does it too)")
    p.add_argument("agent", help="agent folder")
    p.add_argument("--out", help="PNG to write (default AGENT/plots/learning_curve.png)")
    p.set_defaults(func=cmd_learning_curve)


def cmd_convert_agent(args) -> int:
    """`cspr convert-agent`: rewrite an older, pickled agent folder as npz with hashes."""
    from cspr_gym.training.agents import convert_pickle_agent

    if not args.trust_pickle:
        raise ValueError("convert-agent loads the folder's pickle, which can run any code: pass --trust-pickle "
                         "if you trust who made it")
    print(f"converted {convert_pickle_agent(args.agent)}: vecnormalize.npz and SHA-256 in agent.json")
    return 0


def add_convert_agent(sub) -> None:
    """`cspr convert-agent`'s arguments."""
    p = sub.add_parser("convert-agent", help="convert an agent folder of an older cspr_gym (pickled "
                       "normalisation) to npz with SHA-256; loads its pickle once")
    p.add_argument("agent", help="agent folder with vecnormalize.pkl")
    p.add_argument("--trust-pickle", action="store_true", help="required: you trust the folder's pickle")
    p.set_defaults(func=cmd_convert_agent)


def cmd_ship(args) -> int:
    """`cspr ship`: copy a run's best validation model into an agent folder."""
    from cspr_gym.training.agents import ship_agent

    print(f"agent written to {ship_agent(args.run, args.agent, force=args.force)}")
    return 0


def add_ship(sub) -> None:
    """`cspr ship`'s arguments."""
    p = sub.add_parser("ship", help="copy a run's best validation model into an agent folder")
    p.add_argument("run", help="run folder written by cspr train")
    p.add_argument("agent", help="agent folder to write, e.g. agents/combined (new, empty, or with --force an "
                   "agent folder to replace)")
    p.add_argument("--force", action="store_true", help="replace the agent folder already there (its report.json "
                   "and plots too); any other folder with files is refused")
    p.set_defaults(func=cmd_ship)


def _add_scoreboard_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=int, default=50, help="held-out test plants (default 50)")
    p.add_argument("--seed", type=int, default=0, help="which held-out test plants (default 0)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", metavar="DIR", help="write tracking-error and tension plots")
    p.add_argument("--plants", choices=("test", "validation"), default="test",
                   help="held-out plant set (default test; validation to choose between models)")
    p.add_argument("--workers", type=int, default=None, help="processes for the episodes (default: one per core "
                   "this process may use; the same figures with any number)")


def default_agent() -> str:
    """The shipped combined-motion agent's folder, the default of evaluate and export-policy."""
    from cspr_gym.training.agents import shipped_agent_dir

    return str(shipped_agent_dir("combined"))


def _workers_arg(workers):
    """--workers, or one per core (scoreboard.default_workers)."""
    from cspr_gym.evaluation.scoreboard import default_workers

    return default_workers() if workers is None else workers


def _controllers_arg(text):
    return None if text is None else [c.strip() for c in text.split(",") if c.strip()]


def _print_board(rep: dict, what: str) -> None:
    from cspr_gym.evaluation.evaluate import format_table

    print(f"{rep['env_id']}: {what} on {rep['episodes']} held-out {rep['plant_set']} plants "
          f"(seeds {rep['plant_seeds'][0]}..{rep['plant_seeds'][-1]}), same plants and noise for every controller")
    print(format_table(rep))
    for name, why in rep.get("skipped_controllers", {}).items():
        print(f"{name} left out: {why}")


def cmd_evaluate(args) -> int:
    """`cspr evaluate`: an agent against the baseline and the classical controllers."""
    from cspr_gym.evaluation.evaluate import evaluate, write_report

    agent = args.agent or default_agent()
    if args.write_report and args.plants != "test":
        raise ValueError("--write-report records the test-set figures; got --plants validation")
    if args.write_report and args.set:
        raise ValueError("--write-report records the agent's own env; got --set " + " ".join(args.set))
    if args.write_report and args.against:
        raise ValueError("--write-report records the agent's own scoreboard; got --against " + args.against)
    if args.write_report and args.controllers:
        raise ValueError("--write-report records every controller; got --controllers " + args.controllers)
    if args.plot:
        check_output_folder(args.plot, "--plot", ("tracking_error.png", "tensions.png"))
    rep = evaluate(agent, episodes=args.episodes, seed=args.seed, plot_dir=args.plot, plant_set=args.plants,
                   env_overrides=parse_sets(args.set), controllers=_controllers_arg(args.controllers),
                   against=args.against, workers=_workers_arg(args.workers))
    if args.write_report:
        write_report(agent, rep)
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    _print_board(rep, f"residual PPO policy (agent {agent}, base {rep['base_controller']}) and the controllers")
    if args.plot:
        print(f"plots written to {args.plot}")
    return 0


def add_evaluate(sub) -> None:
    """`cspr evaluate`'s arguments."""
    p = sub.add_parser("evaluate", help="an agent against the baseline and the classical controllers on "
                       "held-out plants")
    p.add_argument("agent", nargs="?", help="agent folder (default: the shipped combined-motion agent)")
    _add_scoreboard_args(p)
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="change an env keyword from the agent's config, e.g. residual_tension_floor_N=0.1")
    p.add_argument("--controllers", metavar="A,B", help=f"which to run, of feedforward, {', '.join(CONTROLLERS)}, "
                   "policy (default all)")
    p.add_argument("--write-report", action="store_true", help="save report.json in the agent folder")
    p.add_argument("--against", metavar="AGENT_DIR", help="another agent on the same plants, noise and trajectory "
                   "(a family agent with --set trajectory_nominal=true against the specialist), compared with it")
    p.set_defaults(func=cmd_evaluate)


def cmd_compare(args) -> int:
    """`cspr compare`: the baseline and the classical controllers, no agent."""
    from cspr_gym.evaluation.evaluate import compare_controllers

    if args.plot:
        check_output_folder(args.plot, "--plot", ("tracking_error.png", "tensions.png"))
    rep = compare_controllers(env_id(args.name), parse_sets(args.set), episodes=args.episodes, seed=args.seed,
                              plant_set=args.plants, controllers=_controllers_arg(args.controllers),
                              plot_dir=args.plot, subject=args.subject, workers=_workers_arg(args.workers))
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    _print_board(rep, "the feedforward baseline and the classical controllers")
    if args.plot:
        print(f"plots written to {args.plot}")
    return 0


def add_compare(sub) -> None:
    """`cspr compare`'s arguments."""
    p = sub.add_parser("compare", help="the baseline and the classical controllers on held-out plants, no agent")
    p.add_argument("name", help="trajectory (ellipse, combined, ...) or env id")
    _add_scoreboard_args(p)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="an env keyword, e.g. periods=2")
    p.add_argument("--controllers", metavar="A,B", help=f"which classical controllers, of {', '.join(CONTROLLERS)} "
                   "(default all; the feedforward baseline always runs)")
    p.add_argument("--subject", metavar="NAME", help="compare this controller with every other one (default: each "
                   "with the feedforward baseline)")
    p.set_defaults(func=cmd_compare)


def cmd_robustness(args) -> int:
    """`cspr robustness`: every controller with one parameter moved past the training ranges."""
    from cspr_gym.evaluation.robustness import format_robustness, parse_vary, plot_robustness, robustness, write_json

    agent = args.agent or default_agent()
    vary = parse_vary(args.vary)  # refused before anything runs
    if args.out is not None:
        _check_output_file("--out", args.out, own=lambda p: json_with(p, ("env_id", "rows", "plant_seeds")),
                           suffixes=(".json",))
    if args.plot is not None:
        _check_output_file("--plot", args.plot, suffixes=(".png",))
    rep = robustness(agent, vary, episodes=args.episodes, seed=args.seed, plant_set=args.plants,
                     env_overrides=parse_sets(args.set), workers=_workers_arg(args.workers))
    if args.out:
        write_json(rep, args.out)
    if args.plot:
        plot_robustness(rep, args.plot)
    print(f"{rep['env_id']}: agent {agent} (base {rep['base_controller']}) and every controller on "
          f"{rep['episodes']} held-out {rep['plant_set']} plants (seeds {rep['plant_seeds'][0]}.."
          f"{rep['plant_seeds'][-1]}) per row, same plants and noise in every row; RMS position [mm] / "
          "orientation [deg] / slack [s] / max tension [N]")
    print(format_robustness(rep))
    for path, what in ((args.out, "report"), (args.plot, "plot")):
        if path:
            print(f"{what} written to {path}")
    return 0


def add_robustness(sub) -> None:
    """`cspr robustness`'s arguments."""
    p = sub.add_parser("robustness", help="every controller with one plant or loop parameter moved past the "
                       "training ranges, one row per value")
    p.add_argument("agent", nargs="?", help="agent folder (default: the shipped combined-motion agent)")
    p.add_argument("--vary", action="append", metavar="PARAM=V1,V2,...",
                   help="a randomised parameter (EA, winding_scale, ...: a scale of its training range, e.g. 0.5, "
                   "or a range low:high), kp, kd, action_delay_steps, an observation-noise std, or noise_scale "
                   "(all four noise stds multiplied); repeatable")
    p.add_argument("--episodes", type=int, default=8, help="held-out plants per row (default 8)")
    p.add_argument("--seed", type=int, default=0, help="which held-out plants (default 0)")
    p.add_argument("--plants", choices=("test", "validation"), default="test", help="held-out plant set")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="change an env keyword of every row")
    p.add_argument("--out", metavar="FILE.json", help="write the report as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="plot each metric against each parameter")
    p.add_argument("--workers", type=int, default=None, help="processes for the episodes (default: one per core "
                   "this process may use; the same figures with any number)")
    p.set_defaults(func=cmd_robustness)


def _check_output_file(option: str, path: str, own=None, suffixes=None) -> None:
    """An output file this command may write (the writing rule, core/outputs.py) whose folder
    exists, checked before the run."""

    p = check_output_file(path, option, own=own, suffixes=suffixes)
    if not p.parent.is_dir():
        raise FileNotFoundError(f"{option} {path!r}: folder {str(p.parent)!r} does not exist")


def cmd_tune(args) -> int:
    """`cspr tune`: grid-search a classical controller's gains on training plants."""
    from cspr_gym.evaluation.tuning import tune

    rep = tune(args.controller, env_id(args.name), plants=args.plants, max_slack_ratio=args.max_slack_ratio,
               env_kwargs=parse_sets(args.set), workers=_workers_arg(args.workers))
    if args.json:
        print(json.dumps(rep, indent=2))
    return 0


def add_tune(sub) -> None:
    """`cspr tune`'s arguments."""
    p = sub.add_parser("tune", help="choose a classical controller's gains on training plants (prints every try)")
    p.add_argument("controller", choices=tuple(CONTROLLERS))
    p.add_argument("name", help="trajectory (ellipse, combined, ...) or env id")
    p.add_argument("--plants", type=int, default=8, help="training plants (default 8)")
    p.add_argument("--max-slack-ratio", type=float, default=4.0,
                   help="most slack time allowed, as a multiple of the baseline's (default 4)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="an env keyword")
    p.add_argument("--json", action="store_true", help="also print every candidate as JSON")
    p.add_argument("--workers", type=int, default=None, help="processes for the episodes (default: one per core "
                   "this process may use; the same figures with any number)")
    p.set_defaults(func=cmd_tune)


def cmd_learn_ilc(args) -> int:
    """`cspr learn-ilc`: learn an ILC table across trials on training plants."""
    from cspr_gym.training.ilc import IlcSettings, learn

    settings = IlcSettings(law=args.law, iterations=args.iterations, batch=args.batch, gain=args.gain,
                           lead=args.lead, smoothing=args.smoothing, weight=args.weight, taps=args.taps,
                           identify_plants=args.identify_plants, excitation=args.excitation, average=args.average,
                           validation_plants=args.validation_plants, validate_every=args.validate_every,
                           seed=args.seed)
    rep = learn(env_id(args.name), parse_sets(args.set), settings, out=args.out, force=args.force,
                workers=args.workers)
    if args.json:
        print(json.dumps({k: v for k, v in rep.items() if k != "table"}, indent=2))
    return 0


def add_learn_ilc(sub) -> None:
    """The `cspr learn-ilc` sub-command and its arguments."""
    from cspr_gym.training.ilc import LAWS, IlcSettings

    d = IlcSettings()
    p = sub.add_parser("learn-ilc", help="learn an ILC feedforward table across trials on training plants "
                       "(controller ilc; prints the learning curve)")
    p.add_argument("name", help="trajectory (ellipse, combined, ...) or env id")
    p.add_argument("--out", metavar="FILE.json", help="write the table (default: print the curve only)")
    p.add_argument("--force", action="store_true", help="replace an existing ILC table at --out")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="an env keyword, e.g. action_scale_mm=20")
    p.add_argument("--law", choices=LAWS, default=d.law, help=f"learning law (default {d.law})")
    for flag, kind, what in (("iterations", int, "trials of a batch"), ("batch", int, "training plants per trial"),
                             ("gain", float, "learning gain"), ("lead", int, "p_type: lead [steps]"),
                             ("smoothing", float, "Q filter's sigma [steps]"),
                             ("weight", float, "norm_optimal: robustness weight"),
                             ("taps", int, "norm_optimal: FIR taps"),
                             ("identify_plants", int, "norm_optimal: plants of the identification"),
                             ("excitation", float, "norm_optimal: identifying change, fraction of the bound"),
                             ("average", int, "the table written: mean of the last N iterations' tables"),
                             ("validation_plants", int, "validation plants scored along the way"),
                             ("validate_every", int, "iterations between validation scores"),
                             ("seed", int, "which training plants and noise")):
        p.add_argument("--" + flag.replace("_", "-"), dest=flag, type=kind, default=getattr(d, flag),
                       help=f"{what} (default {getattr(d, flag)})")
    p.add_argument("--workers", type=int, help="processes for the episodes (default: one per core this process "
                   "may use, at most 64; the same table with any number)")
    p.add_argument("--json", action="store_true", help="also print the record as JSON")
    p.set_defaults(func=cmd_learn_ilc)


def cmd_render(args) -> int:
    """`cspr render`: a picture or a video of an episode."""
    if args.video:
        from cspr_gym.evaluation.video import render_video

        n = render_video(args.env_id, args.video, plant_seed=args.plant_seed, width=args.width, height=args.height,
                         camera=args.camera, seconds=args.seconds, every=args.every)
        print(f"wrote {n} frames ({n * args.every / 50:.2f} s of episode) of {args.env_id} to {args.video}")
        return 0
    from cspr_gym.evaluation.video import render_picture

    n = render_picture(env_id(args.env_id), args.out, frames=args.frames, width=args.width, height=args.height,
                       camera=args.camera, seed=args.seed)
    print(f"wrote {n} frames of a baseline episode of {args.env_id} to {args.out}")
    return 0


def add_render(sub) -> None:
    """`cspr render`'s arguments."""
    p = sub.add_parser("render", help="picture or video of an episode (headless: MUJOCO_GL=egl)")
    p.add_argument("env_id", nargs="?", default="cspr_gym/Combined-v0", metavar="ENV_ID|AGENT",
                   help="env id or trajectory (the baseline), or an agent folder (baseline and policy, video)")
    p.add_argument("--video", metavar="OUT.mp4", help="write a 50 fps video (.mp4, or .gif) instead of a picture")
    p.add_argument("--plant-seed", type=int, help="the plant (video; default: the first test plant for an agent)")
    p.add_argument("--seconds", type=float, help="video: at most this much of the episode")
    p.add_argument("--every", type=int, default=1, help="video: keep every N-th frame (50/N fps; default 1)")
    p.add_argument("--out", default="episode.png")
    p.add_argument("--frames", type=int, default=4)
    p.add_argument("--width", type=int, default=400)
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--camera", default="oblique")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=cmd_render)


def cmd_errata(args) -> int:
    """`cspr errata`: measure where the paper's printed formulas are wrong."""
    from cspr_gym.core.errata import report

    print(json.dumps(report(), indent=2))
    return 0


def add_errata(sub) -> None:
    """`cspr errata`'s arguments."""
    p = sub.add_parser("errata", help="measure where the paper's printed formulas are wrong")
    p.set_defaults(func=cmd_errata)


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of every `cspr` command."""
    parser = argparse.ArgumentParser(prog="cspr", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    add_trajectory(sub)
    add_export(sub)
    add_baseline(sub)
    add_train(sub)
    add_sweep(sub)
    add_export_policy(sub)
    add_learning_curve(sub)
    add_convert_agent(sub)
    add_ship(sub)
    add_evaluate(sub)
    add_compare(sub)
    add_robustness(sub)
    add_tune(sub)
    add_learn_ilc(sub)
    add_render(sub)
    add_errata(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run a `cspr` command; bad input prints `cspr CMD: error: ...` and returns 2."""
    parser = make_parser()
    args = parser.parse_args(argv)
    # an agent's or table's config names the id it was made on (Combined-v0 beside -v1) on purpose
    warnings.filterwarnings("ignore", message=".*is out of date. You should consider upgrading",
                            category=DeprecationWarning)
    try:
        return args.func(args)
    except (ValueError, InfeasibleTrajectoryError, FileNotFoundError, FileExistsError, IsADirectoryError,
            PermissionError, NotADirectoryError) as e:
        print(f"cspr {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OverflowError as e:
        sets = " ".join(getattr(args, "set", None) or []) or "(none)"
        print(f"cspr {args.command}: error: a value is too large to compute with ({e}); --set values: {sets}",
              file=sys.stderr)
        return 2
    except Exception as e:
        if type(e).__name__ != "FatalError" or "OpenGL" not in str(e):
            raise
        print(f"cspr {args.command}: error: rendering needs an OpenGL context, and MuJoCo found none ({e}); on a "
              "machine without a display set MUJOCO_GL=egl (docs/environment.md)", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
