"""The lever scripts under docs/levers/: a bad input refused by name before anything runs, and the
lever table scored as `cspr evaluate` scores the runs."""

import pathlib
import subprocess
import sys
import zipfile

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_error_anatomy_refuses_too_few_plants(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "docs" / "levers" / "error_anatomy.py"), "--plants", "1"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 2
    assert "--plants must be a whole number from 2 to 1000 (a split across plants needs two); got 1" in out.stderr
    assert not list(tmp_path.iterdir())


def _lever_table(*args):
    return _script_main("lever_table", *args)


def _train_log(*args):
    return _script_main("train_log", *args)


def _script_main(name, *args):
    """docs/levers/NAME.py's main, in this process: (exit code, stdout, stderr)."""
    import contextlib
    import importlib.util
    import io

    spec = importlib.util.spec_from_file_location(name, ROOT / "docs" / "levers" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = module.main(list(args))
        except SystemExit as e:
            code = e.code
    return code, out.getvalue(), err.getvalue()


def test_lever_table_refuses_bad_inputs_by_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for args, message in ((["--plants", "1"], "--plants must be a whole number in [2, 1000]; got 1"),
                          (["--jobs", "0"], "--jobs must be a whole number in [1, 64]; got 0"),
                          (["recipe"], "a lever is LABEL=RUN[,RUN...]; got 'recipe'"),
                          (["recipe=nowhere"], "no finished run at ['nowhere']"),
                          (["recipe="], "a lever is LABEL=RUN[,RUN...]; got 'recipe='"),
                          (["=nowhere"], "a lever is LABEL=RUN[,RUN...]; got '=nowhere'")):
        code, _, err = _lever_table(*args)
        assert code == 2, (args, err)
        assert message in err, (args, err)
    assert not list(tmp_path.iterdir())


def test_lever_table_scores_runs_against_the_repetitive_controller(tmp_path):
    """A tiny run given twice as the seeds of one lever, on 2 validation plants: the table's IQM
    is the mean of the middle half of the four per-plant ratios, and each ratio is the policy's
    RMS over the repetitive controller's on that plant, as `cspr evaluate` scores them."""
    import json

    from conftest import TINY
    from scipy import stats

    from cspr_gym.evaluation.evaluate import evaluate
    from cspr_gym.training.train import train

    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY.replace("n_timesteps: 1024", "n_timesteps: 256").replace("eval_freq: 512", "eval_freq: 256"))
    runs = [str(train(str(cfg), out=str(tmp_path / "run"), progress_bar=False))] * 2
    code, out, err = _lever_table("--plants", "2", "--jobs", "1", "--out", str(tmp_path / "t"),
                                  "tiny=" + ",".join(runs))
    assert code == 0, err
    rec = json.loads((tmp_path / "t.json").read_text())["tiny"]
    ratios = np.array([r["ratio"] for r in rec])
    assert ratios.shape == (2, 2) and rec[0]["plant_seeds"] == [1_000_000, 1_000_001]
    rep = evaluate(runs[1], episodes=2, plant_set="validation", controllers=["repetitive", "policy"])
    np.testing.assert_allclose(ratios[1], np.array(rep["controllers"]["policy"]["per_episode_rms_position_mm"])
                               / rep["controllers"]["repetitive"]["per_episode_rms_position_mm"], rtol=1e-12)
    row = next(line for line in out.splitlines() if line.startswith("| tiny |"))
    assert f"| {stats.trim_mean(ratios.ravel(), 0.25):.3f} [" in row
    assert (tmp_path / "t.md").read_text().strip() == out.strip()


@pytest.fixture(scope="module")
def pi_run(tmp_path_factory):
    """A tiny `cspr train` run on the task-space PI base, evaluated at 256 and 512 steps."""
    from conftest import TINY

    from cspr_gym.training.train import train

    folder = tmp_path_factory.mktemp("pi_run")
    cfg = folder / "tiny.yaml"
    cfg.write_text(TINY.replace("n_timesteps: 1024", "n_timesteps: 512").replace("eval_freq: 512", "eval_freq: 256")
                   .replace("    periods: 1\n", "    periods: 1\n    base_controller: task_pi\n"))
    return train(str(cfg), out=str(folder / "run"), progress_bar=False)


def test_lever_table_against_another_controller_and_where_a_curve_leaves_its_base(tmp_path, pi_run):
    """--against task_pi scores the ratios to the task-space PI, as `cspr evaluate` does;
    --leaves gives the base's own ratio to the baseline on the run's validation episodes (below
    1 for the PI, whose residual is zero at the start) and the first evaluation 5% below it,
    read here from the run's record by hand."""
    import json

    from cspr_gym.evaluation.evaluate import evaluate

    run = str(pi_run)
    code, out, err = _lever_table("--plants", "2", "--jobs", "1", "--against", "task_pi", "--leaves",
                                  "--out", str(tmp_path / "t"), f"pi={run}")
    assert code == 0, err
    rec = json.loads((tmp_path / "t.json").read_text())["pi"][0]
    rep = evaluate(run, episodes=2, plant_set="validation", controllers=["task_pi", "policy"])
    np.testing.assert_allclose(rec["ratio"], np.array(rep["controllers"]["policy"]["per_episode_rms_position_mm"])
                               / rep["controllers"]["task_pi"]["per_episode_rms_position_mm"], rtol=1e-12)
    assert 0.2 < rec["base_ratio_to_baseline"] < 1.0
    with np.load(pathlib.Path(run) / "eval" / "evaluations.npz") as record:
        below = [int(t) for t, r in zip(record["timesteps"], record["ratio_rms_position"])
                 if r < 0.95 * rec["base_ratio_to_baseline"]]
        assert rec["best_ratio_to_baseline"] == float(record["ratio_rms_position"].min())
    assert rec["leaves_base_at"] == (below[0] if below else None)
    assert "RMS ratio to the task-space PI" in out and "leaves its base" in out
    code, _, err = _lever_table("--against", "nobody", f"pi={run}")
    assert code == 2 and "--against must be one of" in err


def test_train_log_prints_each_tags_median_p90_and_max_and_refuses_bad_inputs_by_name(tmp_path):
    """A TensorBoard log written here with SB3's own logger (known values, out of step order in two
    files): the table's count, median, 90th percentile and max are numpy's of those values; a tag
    one run lacks is '-'; a folder with no log and a tag no run logged are refused by name."""
    from stable_baselines3.common.logger import configure

    rng = np.random.default_rng(0)
    values = rng.normal(size=40)
    for part, steps in (("PPO_1", range(20, 40)), ("PPO_2", range(0, 20))):
        logger = configure(str(tmp_path / "run" / "tb" / part), ["tensorboard"])
        for step in steps:
            logger.record("train/approx_kl", float(values[step]))
            logger.dump(step)
        logger.close()
    other = configure(str(tmp_path / "run2" / "tb" / "PPO_1"), ["tensorboard"])  # a decoupled run's tag
    other.record("train/behaviour_kl", 0.5)
    other.dump(0)
    other.close()
    (tmp_path / "empty").mkdir()
    code, out, err = _train_log(str(tmp_path / "run"), str(tmp_path / "run2"), "--tags",
                                "train/approx_kl,train/behaviour_kl")
    assert code == 0, err
    v = values.astype(np.float32)
    row = (f"| {tmp_path / 'run'} | train/approx_kl | 40 | {np.median(v):.4f} | {np.percentile(v, 90):.4f} "
           f"| {v.max():.4f} |")
    assert row in out.splitlines(), out
    assert f"| {tmp_path / 'run'} | train/behaviour_kl | 0 | - | - | - |" in out.splitlines()
    code, _, err = _train_log(str(tmp_path / "empty"))
    assert code == 2 and f"run {str(tmp_path / 'empty')!r} has no TensorBoard log under" in err
    code, _, err = _train_log(str(tmp_path / "run"), "--tags", "train/nothing")
    assert code == 2 and "--tags: no run logged ['train/nothing']; they logged ['train/approx_kl']" in err
    assert f"| {tmp_path / 'run2'} | train/behaviour_kl | 1 | 0.5000 | 0.5000 | 0.5000 |" in out.splitlines()
    code, _, err = _train_log(str(tmp_path / "run"), "--tags", ",")
    assert code == 2 and "--tags must name at least one tag; got ','" in err


def _wall_curve(*args):
    return _script_main("wall_curve", *args)


def _write_curve(run, steps, ratios, segments=None, keys=None):
    """A run folder whose validation record (eval/evaluations.npz, the arrays `cspr train` writes,
    two validation episodes each) holds these RMS ratios to the baseline; `keys`: only these arrays
    (an older record)."""
    (run / "eval").mkdir(parents=True)
    n = len(steps)
    segments = np.zeros(n) if segments is None else segments
    record = {"timesteps": np.asarray(steps, np.int64), "results": np.full((n, 2), 1000.0),
              "ep_lengths": np.full((n, 2), 500), "segment": np.asarray(segments, np.int64),
              "wall_time_s": np.asarray(steps) / 1000, "rms_position_mm": 10 * np.asarray(ratios, float),
              "ratio_rms_position": np.asarray(ratios, float),
              "ratio_rms_position_episodes": np.repeat(np.asarray(ratios, float)[:, None], 2, axis=1)}
    np.savez(run / "eval" / "evaluations.npz", **{k: v for k, v in record.items() if keys is None or k in keys})


def test_wall_curve_compares_at_equal_wall_time_and_finds_the_break_even_rate(tmp_path):
    """Curves written by hand: the reference falls as 0.5 - 0.1 t/M, the other group as
    0.5 - 0.05 t/M (each group's two seeds 0.01 either side). By hand: the other group ends at
    2 M steps at 0.400, which the reference reaches at 1 M steps, so the group must run 2.00x
    faster to pay; at rate 1.5, the wall time of the reference's 1 M steps gives the group
    1.5 M steps, 0.425, and the reference's own runs at rate 0.5 0.5 M steps, 0.450."""
    steps = np.arange(1, 51) * 40_000
    for name, slope in (("ref", 0.1), ("lag", 0.05)):
        for k, offset in enumerate((-0.01, 0.01)):
            _write_curve(tmp_path / f"{name}{k}", steps, 0.5 - slope * steps / 1e6 + offset)
    ref = f"ref={tmp_path / 'ref0'},{tmp_path / 'ref1'}"
    lag = f"lag={tmp_path / 'lag0'},{tmp_path / 'lag1'}"
    before = sorted(p.name for p in tmp_path.rglob("*"))
    same = ref.replace("ref=", "ref on another env=", 1)  # the reference's runs at another rate
    code, out, err = _wall_curve(ref, lag, same, "--rate", "lag=1.5", "--rate", "ref on another env=0.5",
                                 "--window", "1", "--every", "5")
    assert code == 0, err
    lines = out.splitlines()
    against_steps = lines[lines.index("against steps"):lines.index(next(x for x in lines if x.startswith("at equal")))]
    assert any(x.startswith("| 1,000,000 | 0.400 [0.390, 0.410] | 0.450 [0.440, 0.460] |") for x in against_steps), out
    wall = lines[lines.index(next(x for x in lines if x.startswith("at equal"))):]
    assert any(x.startswith("| 1,000,000 | 0.400 [0.390, 0.410] | 0.425 [0.415, 0.435] | 0.450 [0.440, 0.460] |")
               for x in wall), out
    assert "| ref on another env | the runs of ref | - | - | - | 0.50 |" in lines, out
    row = next(x for x in lines if x.startswith("| lag | 2,000,000 |"))
    assert row.startswith("| lag | 2,000,000 | 0.400 [0.390, 0.410] | 1,000,000 | 2.00 ["), row
    assert row.endswith("| 1.50 |"), row
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # the runs are read, never written


def test_wall_curve_refuses_bad_inputs_by_name(tmp_path):
    steps = np.arange(1, 6) * 40_000
    _write_curve(tmp_path / "a", steps, np.full(5, 0.5))
    _write_curve(tmp_path / "b", steps, np.full(5, 0.4))
    (tmp_path / "empty").mkdir()
    _write_curve(tmp_path / "nan", steps, np.array([0.4, np.nan, 0.4, 0.4, 0.4]))
    _write_curve(tmp_path / "old", steps, np.full(5, 0.4), keys=("timesteps", "results"))  # an older record
    (tmp_path / "huge" / "eval").mkdir(parents=True)
    with zipfile.ZipFile(tmp_path / "huge" / "eval" / "evaluations.npz", "w") as z:  # refused from its header
        with z.open("timesteps.npy", "w") as f:
            np.lib.format.write_array(f, steps)
        with z.open("results.npy", "w") as f:
            header = {"descr": "<f8", "fortran_order": False, "shape": (1 << 20, 1 << 20)}
            np.lib.format.write_array_header_1_0(f, header)
            f.write(b"\0" * 64)
    a, b = f"a={tmp_path / 'a'}", f"b={tmp_path / 'b'}"
    for args, message in (([a], "at least two groups are needed (the first is the reference); got 1"),
                          ([a, b, "--window", "0"], "--window must be a whole number in [1, 20]; got 0"),
                          ([a, b, "--window", "6"], "share 5 evaluation steps; --window 6 needs at least that many"),
                          ([a, b, "--every", "101"], "--every must be a whole number in [1, 100]; got 101"),
                          ([a, b, "--boot", "10"], "--boot must be a whole number in [100, 100000]; got 10"),
                          ([a, "b"], "a lever is LABEL=RUN[,RUN...]; got 'b'"),
                          ([a, "b="], "a lever is LABEL=RUN[,RUN...]; got 'b='"),
                          ([a, f"={tmp_path / 'b'}"], f"a lever is LABEL=RUN[,RUN...]; got '={tmp_path / 'b'}'"),
                          ([a, a], "group labels must differ; got ['a', 'a']"),
                          ([a, b, "--rate", "c=2"], "--rate 'c=2': 'c' is not a group; groups are ['a', 'b']"),
                          ([a, b, "--rate", "b=-1"], "--rate 'b=-1': expected LABEL=X with X a positive number"),
                          ([a, b, "--rate", "b=fast"], "--rate 'b=fast': expected LABEL=X with X a positive number"),
                          ([a, b, "--rate", "b"], "--rate 'b': expected LABEL=X with X a positive number"),
                          ([a, f"e={tmp_path / 'empty'}"],
                           f"run {str(tmp_path / 'empty')!r} has no validation record (eval/evaluations.npz of a "
                           "cspr train run folder, from its first evaluation on)"),
                          ([a, f"e={tmp_path / 'nowhere'}"], f"run {str(tmp_path / 'nowhere')!r} has no validation "
                           "record"),
                          ([a, f"x={tmp_path / 'nan'}"], f"run {str(tmp_path / 'nan')!r}: its validation record has "
                           "no RMS ratio to the baseline at step(s) [80000] (a record of an older cspr_gym)"),
                          ([a, f"o={tmp_path / 'old'}"], f"run {str(tmp_path / 'old')!r}: its validation record has "
                           "no RMS ratio to the baseline at step(s) [40000, 80000, 120000, 160000, 200000]"),
                          ([a, f"h={tmp_path / 'huge'}"], "arrays declare more than")):
        code, _, err = _wall_curve(*args)
        assert code == 2, (args, err)
        assert message in err, (args, err)


def test_every_lever_config_loads_and_the_epochs_levers_move_only_the_epochs():
    """Each docs/levers/*.yaml loads as `cspr train` reads it (a lever's record must stay
    retrainable), and combined_epochs5.yaml, combined_epochs3.yaml, combined_epochs2.yaml and
    combined_epochs1.yaml are the committed recipe with n_epochs 5, 3, 2 and 1, nothing else."""
    from cspr_gym.training.config import load_config

    levers = sorted((ROOT / "docs" / "levers").glob("*.yaml"))
    assert levers
    for path in levers:
        load_config(str(path))
    for epochs in (5, 3, 2, 1):
        recipe = load_config(str(ROOT / "configs" / "combined.yaml"))
        lever = load_config(str(ROOT / "docs" / "levers" / f"combined_epochs{epochs}.yaml"))
        assert lever["zoo"]["n_epochs"] == epochs and recipe["zoo"]["n_epochs"] == 10
        lever["zoo"]["n_epochs"] = 10
        assert lever.pop("text") != recipe.pop("text")  # the file's own text (its comments differ)
        assert lever == recipe


def test_wall_curve_keeps_the_later_row_of_a_step_a_resumed_run_evaluated_twice(tmp_path):
    """A run resumed from a checkpoint before its evaluation at 120,000 steps has two rows for that
    step: the curve keeps the second (segment 1), the one on the run's final history."""
    steps = np.arange(1, 6) * 40_000
    _write_curve(tmp_path / "ref", steps, np.full(5, 0.5))
    _write_curve(tmp_path / "resumed", [40_000, 80_000, 120_000, 120_000, 160_000, 200_000],
                 [0.5, 0.5, 0.9, 0.3, 0.5, 0.5], segments=[0, 0, 0, 1, 1, 1])
    code, out, err = _wall_curve(f"ref={tmp_path / 'ref'}", f"resumed={tmp_path / 'resumed'}", "--window", "1",
                                 "--every", "1", "--boot", "100")
    assert code == 0, err
    assert "| 120,000 | 0.500 [0.500, 0.500] | 0.300 [0.300, 0.300] |" in out.splitlines(), out


def test_wall_curve_reads_a_run_as_cspr_train_records_it_and_a_run_in_progress(tmp_path, pi_run):
    """A real (tiny) `cspr train` run's record: the curve printed is the record's own RMS ratios,
    step for step, read by hand from eval/evaluations.npz; the same without learning_curve.csv
    (a run in progress, which writes that file only as it ends)."""
    import shutil

    with np.load(pi_run / "eval" / "evaluations.npz") as record:
        by_hand = dict(zip(record["timesteps"].tolist(), record["ratio_rms_position"].tolist()))
    assert sorted(by_hand) == [256, 512]
    in_progress = tmp_path / "in_progress"
    shutil.copytree(pi_run, in_progress, symlinks=True)
    (in_progress / "learning_curve.csv").unlink()
    for run in (pi_run, in_progress):
        code, out, err = _wall_curve(f"a={run}", f"b={run}", "--window", "1", "--every", "1", "--boot", "100")
        assert code == 0, err
        for step, ratio in by_hand.items():
            assert f"| {step:,} | {ratio:.3f} [{ratio:.3f}, {ratio:.3f}] | {ratio:.3f} [" in out, out
