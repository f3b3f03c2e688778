"""Iterative learning control: the laws against hand computations and a synthetic linear plant,
the controller against the PI plus its table by hand, the table files and their refusals, the
env's ILC base, and `cspr learn-ilc` end to end."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import cspr_gym  # noqa: F401
from cspr_gym.cli import main
from cspr_gym.control.classical import TaskSpacePI
from cspr_gym.control.controllers import make_controller
from cspr_gym.control.ilc import (
    SHIPPED,
    NormOptimalLaw,
    extend_by_period,
    fit_fir,
    lifted,
    p_type_update,
    read_table,
    save_table,
)
from cspr_gym.training import ilc as learner


def test_p_type_update_by_hand():
    rng = np.random.default_rng(0)
    u, e = rng.normal(size=(10, 6)) * 1e-3, rng.normal(size=(11, 6)) * 1e-3
    out = p_type_update(u, e, gain=0.5, lead=3, smoothing=0.0, bound=2e-3)
    for k in range(10):
        want = np.clip(u[k] - 0.5 * e[min(k + 3, 10)], -2e-3, 2e-3)
        np.testing.assert_allclose(out[k], want, rtol=0, atol=1e-15)


def _convolve_by_hand(H, du):
    """de(k) = sum_i H_i du(k - 1 - i), k = 0..steps (a loop over every term)."""
    steps = len(du)
    de = np.zeros((steps + 1, 6))
    for k in range(steps + 1):
        for i in range(len(H)):
            if 0 <= k - 1 - i < steps:
                de[k] += H[i] @ du[k - 1 - i]
    return de


def test_fir_fit_recovers_a_known_model_and_its_lifted_matrix_is_the_convolution():
    rng = np.random.default_rng(1)
    H = rng.normal(size=(5, 6, 6)) * np.array([1.0, 0.6, 0.3, 0.1, 0.05])[:, None, None]
    du = rng.normal(size=(3, 80, 6))
    de = np.array([_convolve_by_hand(H, d) for d in du])
    np.testing.assert_allclose(fit_fir(du, de, taps=5, ridge=0.0), H, atol=1e-9)
    G = lifted(H, 80)
    np.testing.assert_allclose((G @ du[0].reshape(-1)).reshape(80, 6), de[0][1:], atol=1e-12)


def test_norm_optimal_law_lowers_the_error_of_a_linear_plant_every_trial():
    """On e = e0 + G u (G the lifted model itself) the norm-optimal update is monotone: |e| falls
    from every trial to the next, and ends well below where it began."""
    rng = np.random.default_rng(2)
    steps = 60
    H = np.stack([np.eye(6) * g for g in (0.1, 0.5, 0.3, 0.1)]) + 0.02 * rng.normal(size=(4, 6, 6))
    e0 = np.vstack([np.zeros((1, 6)), np.cumsum(rng.normal(size=(steps, 6)), 0) * 1e-4])
    law = NormOptimalLaw(H, steps, weight=0.05, gain=0.8, smoothing=0.0)
    u, norms = np.zeros((steps, 6)), []
    for _ in range(12):
        e = e0 + _convolve_by_hand(H, u)
        norms.append(np.linalg.norm(e))
        u = law.update(u, e, bound=1.0)
    assert all(b < a for a, b in zip(norms, norms[1:])), norms
    assert norms[-1] < 0.2 * norms[0]


def test_the_lifted_law_refuses_an_episode_too_long_before_allocating():
    with pytest.raises(ValueError, match="lifts the episode's 5,000 control steps into a 30,000-square matrix"):
        NormOptimalLaw(np.zeros((3, 6, 6)), 5000, weight=0.1, gain=0.5, smoothing=0.0)


def test_extend_by_period_repeats_the_last_period():
    table = np.arange(30 * 6, dtype=float).reshape(30, 6)
    out = extend_by_period(table, 50, period_steps=10.4)
    np.testing.assert_array_equal(out[:30], table)
    for k in range(30, 50):
        m = math.ceil((k - 29) / 10.4)
        np.testing.assert_array_equal(out[k], table[round(k - m * 10.4)])
    np.testing.assert_array_equal(extend_by_period(table, 12, 10.4), table[:12])


SHORT = {"periods": 1}


def _env(**kw):
    return gym.make("cspr_gym/Ellipse-v0", **{**SHORT, **kw}).unwrapped


def test_ilc_acts_as_the_pi_plus_its_table(tmp_path):
    """Its action is the tuned PI's (a separate TaskSpacePI on the same observations) plus the
    table's entry of the step, clipped: checked step by step."""
    env = _env()
    ctx = env.control_context()
    rng = np.random.default_rng(3)
    table = rng.normal(size=(env.n_steps, 6)) * 2e-3
    gains = {"kp": 0.2, "ki": 6.0, "tension_floor_N": 0.05}
    ilc = make_controller("ilc", ctx, correction_m=table, **gains)
    pi = TaskSpacePI(ctx, **gains)
    obs, _ = env.reset(seed=0, options={"plant_seed": 4})
    ilc.reset()
    pi.reset()
    for k in range(80):
        a = ilc(obs)
        dl, dl_rate = pi.cable_errors(obs)
        u = pi.pi_correction(dl, dl_rate, upper=pi.upper_bound(obs), extra=table[k])
        pi.k += 1
        np.testing.assert_allclose(a, np.clip(u / ctx.action_scale_m, -1, 1), atol=1e-12)
        obs = env.step(a.astype(np.float32))[0]


def _table(tmp_path, env, name="t.json", gains=None):
    path = tmp_path / name
    save_table(path, np.full((env.n_steps, 6), 1e-4), env.control_context(), gains or {"kp": 0.2, "ki": 6.0},
               {"how": "test"})
    return path


def test_a_table_file_round_trips_and_refuses_another_setting(tmp_path):
    env = _env()
    path = _table(tmp_path, env)
    t = read_table(path)
    assert t["correction_m"].shape == (env.n_steps, 6) and t["gains"] == {"kp": 0.2, "ki": 6.0}
    ctrl = make_controller("ilc", env.control_context(), table=str(path))
    assert ctrl.kp == 0.2 and ctrl.table_path == str(path)
    for kw, msg in (({"action_scale_mm": 20.0}, "learned for action_scale_m=0.01; this env has action_scale_m=0.02"),
                    ({"control_rate_hz": 25.0}, "learned for control_dt=0.02; this env has control_dt=0.04"),
                    ({"physics_dt": 0.001}, "learned for physics_dt=0.0005"),
                    ({"transition_periods": 3}, "learned on another reference than this env's")):
        with pytest.raises(ValueError, match=msg):
            make_controller("ilc", _env(**kw).control_context(), table=str(path))
    other = gym.make("cspr_gym/Combined-v0", **SHORT).unwrapped
    with pytest.raises(ValueError, match="learned for trajectory='ellipse'; this env has trajectory='combined'"):
        make_controller("ilc", other.control_context(), table=str(path))
    with pytest.raises(ValueError, match=r"learned with the PI gains .* the gains given differ: \{'kp': \(0.3, 0.2\)"):
        make_controller("ilc", env.control_context(), table=str(path), kp=0.3)
    with pytest.raises(ValueError, match="unknown gain"):
        make_controller("ilc", env.control_context(), table=str(path), gain=0.3)


def test_damaged_tampered_or_missing_tables_are_refused_by_name(tmp_path):
    env = _env()
    ctx = env.control_context()
    path = _table(tmp_path, env)
    doc = json.loads(path.read_text())
    cases = {
        "edited": ({**doc, "correction_m": [[0.0] * 6] + doc["correction_m"][1:]}, "do not match its sha256"),
        "nan": ({**doc, "correction_m": [[float("nan")] * 6] + doc["correction_m"][1:]}, "non-finite"),
        "strings": ({**doc, "correction_m": [["a"] * 6] * len(doc["correction_m"])}, "numbers only"),
        "short_ref": ({**doc, "reference_m": doc["reference_m"][:3]}, "do not agree"),
        "format": ({**doc, "format": "x"}, "not a cspr_gym ILC table"),
        "setting": ({**doc, "setting": {"trajectory": "ellipse"}}, "setting must have the keys"),
    }
    for name, (bad, msg) in cases.items():
        p = tmp_path / f"{name}.json"
        p.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=msg):
            make_controller("ilc", ctx, table=str(p))
    (tmp_path / "garbage.json").write_text("{not json")
    with pytest.raises(ValueError, match="is not valid JSON"):
        make_controller("ilc", ctx, table=str(tmp_path / "garbage.json"))
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ValueError, match="is not valid JSON|not a cspr_gym ILC table"):
        make_controller("ilc", ctx, table=str(tmp_path / "deep.json"))
    with pytest.raises(FileNotFoundError, match="make one with `cspr learn-ilc"):
        make_controller("ilc", ctx, table=str(tmp_path / "none.json"))
    with pytest.raises(ValueError, match="table must be the path"):
        make_controller("ilc", ctx, table=3)


def test_without_a_fitting_shipped_table_ilc_names_the_command_and_columns_leave_it_out():
    env = _env(action_scale_mm=13.0)
    with pytest.raises(ValueError, match="no shipped ILC table for trajectory 'ellipse' at action_scale_mm 13, "
                       ".*; learn one with `cspr learn-ilc"):
        make_controller("ilc", env.control_context())
    from cspr_gym.control.controllers import unavailable

    assert "no shipped ILC table" in unavailable("ilc", env)
    with pytest.raises(ValueError, match="plays back a table learned on one trajectory"):
        gym.make("cspr_gym/Ellipse-v0", base_controller="ilc", trajectory_distribution={"mu1": [0.6, 1.2]})


@pytest.mark.parametrize("env_id", ["cspr_gym/Ellipse-v0", "cspr_gym/Combined-v0"])
def test_shipped_tables_fit_their_envs_and_an_ilc_base_with_a_zero_residual_is_the_ilc(env_id):
    """The shipped table loads for the env's defaults; base_controller='ilc' with a zero residual
    runs exactly the ILC as a policy on the feedforward env (same plant, same noise)."""
    plain = gym.make(env_id, **SHORT).unwrapped
    ilc = make_controller("ilc", plain.control_context())
    assert ilc.table_path.startswith(str(SHIPPED))
    based = gym.make(env_id, base_controller="ilc", **SHORT).unwrapped
    o1, _ = plain.reset(seed=1, options={"plant_seed": 9})
    o2, info = based.reset(seed=1, options={"plant_seed": 9})
    assert info["base_controller"] == "ilc"
    ilc.reset()
    for _ in range(60):
        action = ilc(o1)
        np.testing.assert_array_equal(o2[39:45], action.astype(np.float32))  # the base's correction, observed
        o1, _, _, _, i1 = plain.step(action)  # float64, as the base's action reaches the drives
        o2, _, _, _, i2 = based.step(np.zeros(6, np.float32))
        np.testing.assert_array_equal(o1[:33], o2[:33])  # previous_action differs: the policy's own
        assert i1["position_error_mm"] == i2["position_error_mm"]


def test_learn_writes_a_loadable_table_and_refuses_to_overwrite_what_is_not_a_table(tmp_path):
    settings = learner.IlcSettings(iterations=2, batch=1, validation_plants=1, validate_every=1)
    out = tmp_path / "table.json"
    rep = learner.learn("cspr_gym/Ellipse-v0", SHORT, settings, out=out, workers=1, log=lambda *_: None)
    assert [r["iteration"] for r in rep["curve"]] == [0, 1, 2] and rep["training_episodes"] == 2
    assert {"validation", "training"} <= set(rep["curve"][0])
    t = read_table(out)
    np.testing.assert_array_equal(t["correction_m"], rep["table"])
    make_controller("ilc", _env().control_context(), table=str(out))
    with pytest.raises(FileExistsError, match="exists; pass --force"):
        learner.learn("cspr_gym/Ellipse-v0", SHORT, settings, out=out, workers=1, log=lambda *_: None)
    mine = tmp_path / "mine.json"
    mine.write_text('{"my": "notes"}')
    with pytest.raises(FileExistsError, match="is not an ILC table; --force replaces only those"):
        learner.learn("cspr_gym/Ellipse-v0", SHORT, settings, out=mine, force=True, workers=1, log=lambda *_: None)
    assert mine.read_text() == '{"my": "notes"}'


def test_a_run_killed_midway_leaves_no_table(tmp_path, monkeypatch):
    calls = []

    def dying(task):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(task)

    real = learner._episode
    monkeypatch.setattr(learner, "_episode", dying)
    out = tmp_path / "table.json"
    with pytest.raises(KeyboardInterrupt):
        learner.learn("cspr_gym/Ellipse-v0", SHORT, learner.IlcSettings(iterations=3, batch=1, validation_plants=1),
                      out=out, workers=1, log=lambda *_: None)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, msg", [
    (["--law", "pid"], "invalid choice: 'pid'"),
    (["--gain", "0"], "--gain must be in"),
    (["--iterations", "0"], "--iterations must be"),
    (["--batch", "64", "--iterations", "1000"], "at most 5000"),
    (["--out", "x.txt"], "--out must name a .json file"),
    (["--set", "base_controller=task_pi"], "base_controller cannot be set for learning"),
    (["--set", "action_scale_mm=-1"], "action_scale_mm"),
])
def test_learn_ilc_refuses_bad_input_by_name(args, msg, capsys):
    with pytest.raises(SystemExit) if "invalid choice" in msg else _no_raise():
        code = main(["learn-ilc", "ellipse", *args])
        assert code == 2
    assert msg in capsys.readouterr().err


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_tune_points_ilc_to_its_learner(capsys):
    assert main(["tune", "ilc", "ellipse"]) == 2
    assert "learned across trials (`cspr learn-ilc" in capsys.readouterr().err


def test_combined_v1_is_combined_v0_with_a_20_mm_bound_and_v0_keeps_10():
    import cspr_gym as pkg

    v0 = gym.make("cspr_gym/Combined-v0").unwrapped
    v1 = gym.make("cspr_gym/Combined-v1").unwrapped
    assert v0.action_scale == 0.01 and v1.action_scale == 0.02
    assert gym.spec("cspr_gym/Combined-v1").kwargs == {"trajectory": "combined", "action_scale_mm": 20.0}
    assert pkg.env_id("combined") == "cspr_gym/Combined-v0"
    same = gym.make("cspr_gym/Combined-v0", action_scale_mm=20.0).unwrapped
    np.testing.assert_array_equal(same.reset(seed=3)[0], v1.reset(seed=3)[0])
    a = np.full(6, 0.5, np.float32)
    np.testing.assert_array_equal(same.step(a)[0], v1.step(a)[0])


def test_compare_leaves_out_an_ilc_without_a_table_and_says_why(capsys):
    assert main(["compare", "ellipse", "--episodes", "1", "--set", "periods=1", "--set", "transition_periods=3"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[1].split() == ["feedforward", "task_pi", "repetitive"]
    assert "ilc left out: no shipped ILC table for trajectory 'ellipse'" in out
    assert main(["compare", "ellipse", "--episodes", "1", "--set", "transition_periods=3", "--controllers", "ilc"]) == 2
    assert "controller 'ilc' cannot run on this env: no shipped ILC table" in capsys.readouterr().err


def test_average_writes_the_mean_of_the_last_tables(tmp_path, monkeypatch):
    made = []
    real = learner.p_type_update

    def recording(*args, **kw):
        made.append(real(*args, **kw))
        return made[-1]

    monkeypatch.setattr(learner, "p_type_update", recording)
    rep = learner.learn("cspr_gym/Ellipse-v0", SHORT, learner.IlcSettings(iterations=3, batch=1, average=2,
                                                                          validation_plants=0),
                        workers=1, log=lambda *_: None)
    assert len(made) == 3
    np.testing.assert_array_equal(rep["table"], (made[1] + made[2]) / 2)


def test_compare_subject_sets_one_controller_against_every_other(capsys):
    assert main(["compare", "ellipse", "--episodes", "2", "--set", "periods=1", "--subject", "ilc"]) == 0
    out = capsys.readouterr().out
    for other in ("feedforward", "task_pi", "repetitive"):
        assert f"ilc_vs_{other}: RMS ratio" in out
    assert "task_pi_vs_feedforward" not in out
    assert main(["compare", "ellipse", "--controllers", "task_pi", "--subject", "ilc"]) == 2
    assert "subject must be one of the controllers run ['feedforward', 'task_pi']; got 'ilc'" in \
        capsys.readouterr().err


def test_the_authority_study_writes_only_into_a_folder_it_made(tmp_path):
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[1] / "docs" / "ilc" / "authority.py"
    spec = importlib.util.spec_from_file_location("authority", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(SystemExit, match="exists and is not a folder this script made"):
        mod.out_folder(str(mine))
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    made = mod.out_folder(str(tmp_path / "study"))
    assert mod.out_folder(str(made)) == made  # its own folder again: accepted
    with pytest.raises(SystemExit, match="--scales must be action scales in"):
        mod.main(["--out", str(tmp_path / "x"), "--scales", "0"])


def test_residual_scale_bounds_the_policy_but_not_its_base():
    """residual_scale=s: the drives get clip(base + s * a, -1, 1) x the bound, computed here by
    hand against the ILC run as a policy on the feedforward env (same plant, same noise); at
    s=1 the env is unchanged."""
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1.0, 1.0, (40, 6)).astype(np.float32).astype(np.float64)  # as a policy's reach it
    plain = gym.make("cspr_gym/Ellipse-v0", **SHORT).unwrapped
    ilc = make_controller("ilc", plain.control_context())
    small = gym.make("cspr_gym/Ellipse-v0", base_controller="ilc", residual_scale=0.25, **SHORT).unwrapped
    o1, _ = plain.reset(seed=2, options={"plant_seed": 4})
    small.reset(seed=2, options={"plant_seed": 4})
    ilc.reset()
    for a in actions:
        drives = np.clip(ilc(o1) + 0.25 * a, -1.0, 1.0)
        o1, _, _, _, i1 = plain.step(drives)
        _, _, _, _, i2 = small.step(a)
        assert i1["position_error_mm"] == i2["position_error_mm"]
        np.testing.assert_array_equal(plain.plant.position, small.plant.position)
    whole = gym.make("cspr_gym/Ellipse-v0", residual_scale=1.0, **SHORT).unwrapped
    default = gym.make("cspr_gym/Ellipse-v0", **SHORT).unwrapped
    for env in (whole, default):
        env.reset(seed=5, options={"plant_seed": 6})
    for a in actions[:10]:
        np.testing.assert_array_equal(whole.step(a)[0], default.step(a)[0])


@pytest.mark.parametrize("value", [0, -0.5, 1.5, float("nan"), "0.5"])
def test_bad_residual_scale_is_refused_by_name(value):
    with pytest.raises(ValueError, match=r"residual_scale must be"):
        gym.make("cspr_gym/Ellipse-v0", residual_scale=value)


def test_the_controller_columns_of_an_agent_with_a_residual_scale_act_with_the_whole_bound():
    """A residual's own bound is the policy's alone: the baseline's and every controller's column
    of an agent whose config sets residual_scale run on the env without it, so the ILC's column
    is the ILC's whatever the residual's share (run here on the env made by hand)."""
    from cspr_gym.evaluation.scoreboard import feedforward_env_kwargs, run_controllers

    kwargs = {**SHORT, "base_controller": "ilc", "residual_scale": 0.2}
    assert feedforward_env_kwargs(kwargs) == SHORT
    runs = run_controllers("cspr_gym/Ellipse-v0", kwargs, ["ilc"], [1_000_000], [0])[0]
    env = gym.make("cspr_gym/Ellipse-v0", **SHORT).unwrapped
    ilc = make_controller("ilc", env.control_context())
    obs, _ = env.reset(seed=0, options={"plant_seed": 1_000_000})
    ilc.reset()
    errors, done = [], False
    while not done:
        obs, _, term, trunc, info = env.step(ilc(obs))
        errors.append(info["position_error_mm"])
        done = term or trunc
    np.testing.assert_array_equal(runs["ilc"][0]["position_error_mm"], errors)


@pytest.mark.slow  # spawns two workers, each importing the package and making its env
def test_learning_on_worker_processes_gives_the_same_table_and_curve_as_on_one():
    settings = learner.IlcSettings(iterations=1, batch=2, validation_plants=2, validate_every=1)
    quiet = lambda *_: None  # noqa: E731
    one = learner.learn("cspr_gym/Ellipse-v0", SHORT, settings, workers=1, log=quiet)
    two = learner.learn("cspr_gym/Ellipse-v0", SHORT, settings, workers=2, log=quiet)
    np.testing.assert_array_equal(one["table"], two["table"])
    assert np.abs(one["table"]).max() > 0  # it learned something
    drop = lambda curve: [{k: v for k, v in row.items() if k != "wall_time_s"} for row in curve]  # noqa: E731
    assert drop(one["curve"]) == drop(two["curve"])
    for bad in (0, 65, 1.5):
        with pytest.raises(ValueError, match=rf"workers must be a whole number in \[1, 64\]; got {bad}$"):
            learner.learn("cspr_gym/Ellipse-v0", SHORT, settings, workers=bad, log=quiet)
