"""Classical controllers, residuals on a classical base, the scoreboard and its statistics."""

import math
import pathlib

import gymnasium as gym
import numpy as np
import pytest

import cspr_gym  # noqa: F401
from cspr_gym.cli import main
from cspr_gym.control.classical import TaskSpacePI, pose_jacobian
from cspr_gym.control.controllers import make_controller
from cspr_gym.core.robot import Robot
from cspr_gym.evaluation.scoreboard import classical_policy, compare, run_episode


def _rotvec_matrix(v):
    """Rodrigues' formula, written here independently of the code under test."""
    th = np.linalg.norm(v)
    if th == 0:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K


def test_jacobian_matches_finite_differences_of_the_cable_lengths():
    """Column i of the Jacobian is the central difference of Robot.cable_lengths along position
    axis i, or along a rotation of the platform about its own axis i (Q exp(h e_i))."""
    robot = Robot.prototype()
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(20):
        p = np.array([0.0, 0.0, -1.5]) + rng.uniform(-0.4, 0.4, 3)
        Q = _rotvec_matrix(rng.uniform(-0.5, 0.5, 3))
        J = pose_jacobian(robot, p, Q)
        fd = np.empty((6, 6))
        for i in range(3):
            d = np.zeros(3)
            d[i] = h
            fd[:, i] = (robot.cable_lengths(p + d, Q) - robot.cable_lengths(p - d, Q)) / (2 * h)
            fd[:, 3 + i] = (robot.cable_lengths(p, Q @ _rotvec_matrix(d))
                            - robot.cable_lengths(p, Q @ _rotvec_matrix(-d))) / (2 * h)
        np.testing.assert_allclose(J, fd, atol=1e-8)


def _context(**kw):
    env = gym.make("cspr_gym/Ellipse-v0", periods=1, **kw).unwrapped
    return env, env.control_context()


def test_anti_windup_keeps_the_integral_within_its_bound():
    """Under a constant 50 mm position error for 20 s the output sits at the bound and the integral
    term never leaves it; when the error reverses the output leaves saturation at once and every
    cable's correction changes sign within 10 steps (wound up, it would take about 1000)."""
    _, ctx = _context()
    c = TaskSpacePI(ctx, kp=0.0, ki=5.0)
    obs = np.zeros(39)
    obs[0:3] = 50.0
    for _ in range(1000):
        a = c(obs)
        c.k = 0  # hold the reference pose: a constant error
        assert np.all(np.abs(c.ki * c.integral) <= ctx.action_scale_m * (1 + 1e-12))
    assert np.all(np.abs(a) == 1.0)
    obs[0:3] = -50.0
    a2 = c(obs)
    assert np.all(np.abs(a2) < 1.0)
    for _ in range(9):
        c.k = 0
        a2 = c(obs)
    assert np.all(np.sign(a2) == -np.sign(a))


@pytest.mark.parametrize("base", ["task_pi", "repetitive"])
def test_zero_residual_on_a_base_is_that_base_bit_for_bit(base):
    """An env on a classical base with a zero action gives the same states, errors and
    observations (less the base entries) as the feedforward env driven by that controller."""
    gains = {"kp": 0.2, "ki": 3.0}
    a_env = gym.make("cspr_gym/Combined-v0", periods=1, base_controller=base, base_controller_kwargs=gains).unwrapped
    b_env = gym.make("cspr_gym/Combined-v0", periods=1).unwrapped
    ctrl = classical_policy(base, b_env, gains)
    oa, _ = a_env.reset(seed=3, options={"plant_seed": 11})
    ob, _ = b_env.reset(seed=3, options={"plant_seed": 11})
    ctrl.reset()
    assert oa.shape == (45,) and ob.shape == (39,)
    zero = np.zeros(6, np.float32)
    for _ in range(a_env.n_steps):
        action = ctrl(ob)
        np.testing.assert_array_equal(oa[39:], action.astype(np.float32))
        oa, ra, ta, tra, ia = a_env.step(zero)
        ob, rb, tb, trb, ib = b_env.step(action)
        np.testing.assert_array_equal(oa[:33], ob[:33])  # previous_action differs: the policy's own
        assert ia["position_error_mm"] == ib["position_error_mm"] and (ta, tra) == (tb, trb)
        if ta or tra:
            break
    np.testing.assert_array_equal(a_env.data.qpos, b_env.data.qpos)


def test_feedforward_observation_is_unchanged_and_base_envs_are_deterministic():
    env = gym.make("cspr_gym/Ellipse-v0", periods=1).unwrapped
    assert env.observation_space.shape == (39,)

    def episode():
        e = gym.make("cspr_gym/Ellipse-v0", periods=1, base_controller="repetitive").unwrapped
        obs, _ = e.reset(seed=4)
        rng = np.random.default_rng(1)
        out = [obs]
        for _ in range(150):
            out.append(e.step(rng.uniform(-0.3, 0.3, 6).astype(np.float32))[0])
        return np.concatenate(out)

    np.testing.assert_array_equal(episode(), episode())


@pytest.mark.parametrize("kwargs, msg", [
    (dict(base_controller="mpc"), r"unknown base_controller 'mpc'; choose one of \['feedforward', 'task_pi', "
                                  r"'repetitive', 'ilc'\]"),
    (dict(base_controller="task_pi", base_controller_kwargs={"kp": -1.0}), r"kp must be in \[0, inf\); got -1"),
    (dict(base_controller="task_pi", base_controller_kwargs={"ki": "fast"}), "ki must be a number; got 'fast'"),
    (dict(base_controller="task_pi", base_controller_kwargs={"gain": 0.5}),
     r"unknown gain\(s\) \['gain'\] for controller 'task_pi'"),
    (dict(base_controller="repetitive", base_controller_kwargs={"forget": 1.5}),
     r"forget must be in \[0, 1\]; got 1.5"),
    (dict(base_controller="repetitive", base_controller_kwargs={"lead_steps": 1.5}),
     "lead_steps must be a whole number of policy steps >= 0; got 1.5"),
    (dict(base_controller="feedforward", base_controller_kwargs={"kp": 1.0}), "base_controller 'feedforward' takes no "
                                                                              "gains"),
    (dict(base_controller="task_pi", base_controller_kwargs=[1, 2]), "base_controller_kwargs must be a dict"),
])
def test_bad_controllers_and_gains_are_refused_by_name(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        gym.make("cspr_gym/Ellipse-v0", periods=1, **kwargs)


def test_repetitive_control_learns_over_the_periods():
    """On a test plant, the repetitive controller's RMS error over the last period is lower than
    over the first periodic period, and by more than the PI alone improves."""
    env = gym.make("cspr_gym/Combined-v0", periods=4, plant_seeds="test").unwrapped
    period_steps = env.reference.trajectory.period / env.dt
    start = env.reference.duration / env.dt

    def per_period(name, gains=None):
        e = run_episode(env, classical_policy(name, env, gains), 2_000_003, 0)["position_error_mm"]
        first = e[int(start):int(start + period_steps)]
        last = e[int(start + 3 * period_steps):int(start + 4 * period_steps)]
        return math.sqrt(np.mean(first**2)), math.sqrt(np.mean(last**2))

    rc_first, rc_last = per_period("repetitive")  # its tuned gains
    pi_first, pi_last = per_period("task_pi")
    assert rc_last < rc_first
    assert rc_last / rc_first < pi_last / pi_first


def _ep(errors, slack):
    return {"position_error_mm": np.asarray(errors, float), "slack_time_s": np.asarray(slack, float)}


def test_compare_is_paired_over_plants():
    """The ratio is that of the pooled RMS errors, computed here by hand; its CI holds it; the
    slack difference is summed over plants; the fraction counts plants where A is better."""
    rng = np.random.default_rng(0)
    a = [_ep(rng.normal(0, 1 + 0.1 * i, 50), [0.002 * (i % 3)]) for i in range(30)]
    b = [_ep(rng.normal(0, 2 + 0.1 * i, 50), [0.004]) for i in range(30)]
    c = compare(a, b, seed=1)
    pooled = lambda eps: math.sqrt(sum(float(np.sum(e["position_error_mm"] ** 2)) for e in eps) / 1500)  # noqa: E731
    assert c["ratio_rms_position"] == pytest.approx(pooled(a) / pooled(b), rel=1e-12)
    lo, hi = c["ratio_rms_position_ci95"]
    assert lo < c["ratio_rms_position"] < hi < 1.0
    assert c["slack_time_difference_s"] == pytest.approx(sum(0.002 * (i % 3) - 0.004 for i in range(30)))
    slo, shi = c["slack_time_difference_ci95"]
    assert slo < c["slack_time_difference_s"] < shi
    rms = lambda e: math.sqrt(np.mean(e["position_error_mm"] ** 2))  # noqa: E731
    assert c["fraction_of_plants_better"] == pytest.approx(np.mean([rms(x) < rms(y) for x, y in zip(a, b)]))


def test_cspr_compare_prints_a_column_per_controller(capsys):
    assert main(["compare", "ellipse", "--episodes", "2", "--set", "periods=1"]) == 0
    out = capsys.readouterr().out
    header = out.splitlines()[1].split()
    assert header == ["feedforward", "task_pi", "repetitive", "ilc"]
    assert "task_pi_vs_feedforward: RMS ratio" in out and "repetitive_vs_feedforward" in out
    assert main(["compare", "spiral"]) == 2
    assert "NAME must be a trajectory" in capsys.readouterr().err
    assert main(["compare", "ellipse", "--controllers", "pid"]) == 2
    assert "controllers must name some of ['feedforward', 'task_pi', 'repetitive', 'ilc']; got ['pid']" in \
        capsys.readouterr().err


def test_cspr_evaluate_scores_the_policy_against_every_controller(capsys):
    assert main(["evaluate", "agents/ellipse", "--episodes", "2", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[1].split() == ["feedforward", "task_pi", "repetitive", "ilc", "policy"]
    for other in ("feedforward", "task_pi", "repetitive", "ilc"):
        assert f"policy_vs_{other}: RMS ratio" in out
    assert main(["evaluate", "agents/ellipse", "--controllers", "task_pi"]) == 2
    assert "controllers must include 'policy'" in capsys.readouterr().err


def test_error_budget_of_every_controller(capsys):
    """`cspr baseline --controllers`: on the ideal plant every controller tracks within 1 mm; on
    the spools condition (the encoder's blind spot) feedback removes much of the baseline's error."""
    import json

    assert main(["baseline", "ellipse", "--periods", "1", "--controllers", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)["controllers"]
    assert set(rep) == {"ideal", "sources_off", "elasticity", "pulleys", "spools", "all"}
    for name in ("feedforward", "task_pi", "repetitive"):
        assert rep["ideal"][name]["rms_position_mm"] < 1.0
    assert rep["spools"]["task_pi"]["rms_position_mm"] < 0.7 * rep["spools"]["feedforward"]["rms_position_mm"]
    # the ILC's table corrects what the realistic plants share, mostly the drums' winding error: below the PI
    # where that error is, and an error of its own (over 1 mm) on a plant that has none
    for cond in ("spools", "all"):
        assert rep[cond]["ilc"]["rms_position_mm"] < 0.8 * rep[cond]["task_pi"]["rms_position_mm"]
    assert rep["ideal"]["ilc"]["rms_position_mm"] > 1.0


def test_repetitive_q_filter_updates_a_bin_from_its_gaussian_neighbourhood_by_hand():
    """smoothing S > 0: the bin the error updates becomes forget x sum_d w_d m[i + d] - gain dl, w a
    Gaussian of S bins (cut at 3 S, normalised), indices around the period; no other bin moves."""
    from cspr_gym.control.classical import RepetitiveControl

    env = gym.make("cspr_gym/Ellipse-v0", periods=1).unwrapped
    ctx = env.control_context()
    c = RepetitiveControl(ctx, gain=0.3, forget=0.9, lead_steps=3, smoothing=2.0)
    pi = TaskSpacePI(ctx)
    k = int(np.argmax(ctx.periodic)) + 5
    rng = np.random.default_rng(0)
    c.memory[:] = rng.normal(size=c.memory.shape) * 1e-3
    before = c.memory.copy()
    obs = rng.normal(size=env.observation_space.shape).astype(np.float32)
    c.k = pi.k = k
    c(obs)
    dl, _ = pi.cable_errors(obs)
    i = c.bin[k - 3]
    d = np.arange(-6, 7)
    w = np.exp(-d**2 / 8.0)
    w /= w.sum()
    want = 0.9 * sum(wd * before[(i + dd) % c.bins] for wd, dd in zip(w, d)) - 0.3 * dl
    np.testing.assert_allclose(c.memory[i], want, rtol=0, atol=1e-15)
    others = np.arange(c.bins) != i
    np.testing.assert_array_equal(c.memory[others], before[others])
    with pytest.raises(ValueError, match="smoothing must be in"):
        RepetitiveControl(ctx, smoothing=-1.0)


def test_a_repetitive_controller_with_a_q_filter_holds_over_20_periods():
    """docs/ilc.md, "Long runs": gain 0.1, lead 3, no forgetting and a Q of 6 bins stays on the
    combined motion for 20 periods on validation plants (the tuned gains diverge there)."""
    env = gym.make("cspr_gym/Combined-v0", periods=20, plant_seeds="validation").unwrapped
    gains = {"kp": 0.3, "ki": 5.0, "gain": 0.1, "lead_steps": 3, "forget": 1.0, "smoothing": 6.0}
    ctrl = make_controller("repetitive", env.control_context(), **gains)
    for plant in (1_000_000, 1_000_003):
        ep = run_episode(env, ctrl, plant, 0)
        assert ep["termination_reason"] is None
        last = ep["position_error_mm"][-123:]
        assert math.sqrt(np.mean(last**2)) < 10.0


@pytest.mark.parametrize("name, gains", [
    ("task_pi", {"kp": 0.3, "ki": 5.0, "kd": 0.02, "rate_filter": 0.5, "tension_floor_N": 0.05}),
    ("repetitive", {"gain": 0.3, "forget": 0.9, "lead_steps": 2}),
    ("repetitive", {"gain": 0.3, "forget": 0.9, "lead_steps": 2, "smoothing": 2.0}),
])
def test_the_compiled_step_is_the_numpy_formulas_bit_for_bit(name, gains):
    """A controller's call (one compiled kernel, what every env step runs) against its formulas
    in numpy, step by step over two periods of random observations: cable_errors, the memory
    update (RepetitiveControl.update_memory), upper_bound and pi_correction, on a twin."""
    from cspr_gym.control.classical import RepetitiveControl

    env = gym.make("cspr_gym/Ellipse-v0").unwrapped
    ctx = env.control_context()
    c, twin = make_controller(name, ctx, **gains), make_controller(name, ctx, **gains)
    rng = np.random.default_rng(1)
    k0 = int(np.argmax(ctx.periodic)) - 3  # from before the periodic phase into it
    c.k = twin.k = k0
    for k in range(k0, k0 + 2 * c.bins if name == "repetitive" else k0 + 60):
        obs = (rng.normal(size=env.observation_space.shape) * 2).astype(np.float32)
        got = c(obs)
        dl, rate = twin.cable_errors(obs)
        extra = 0.0
        if isinstance(twin, RepetitiveControl) and ctx.periodic[k]:
            if k >= twin.lead_steps and ctx.periodic[k - twin.lead_steps]:
                twin.update_memory(int(twin.bin[k - twin.lead_steps]), dl)
            extra = twin.memory[twin.bin[k]]
        u = twin.pi_correction(dl, rate, upper=twin.upper_bound(obs), extra=extra)
        twin.k += 1
        want = np.clip(u / twin.bound, -1.0, 1.0)
        assert np.array_equal(got, want), (k, got - want)
        assert np.array_equal(c.integral, twin.integral) and np.array_equal(c.filtered_rate, twin.filtered_rate)
        if name == "repetitive":
            assert np.array_equal(c.memory, twin.memory), k
    assert np.abs(c.integral).max() > 0 and (name != "repetitive" or np.abs(c.memory).max() > 0)


def test_a_scoreboard_on_worker_processes_is_the_same_report_as_on_one_process():
    """compare_controllers and evaluate with workers > 1 (forked processes, `cspr evaluate`'s
    default of one per core) give the report of one process, every figure and every episode's."""
    import json

    from cspr_gym.evaluation.evaluate import compare_controllers, evaluate

    same = lambda a, b: json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)  # noqa: E731
    short = {"periods": 1}
    one = compare_controllers("cspr_gym/Ellipse-v0", short, episodes=3, controllers=["task_pi"])
    assert same(one, compare_controllers("cspr_gym/Ellipse-v0", short, episodes=3, controllers=["task_pi"],
                                         workers=4))  # more workers than cores, and 6 episodes over 4
    assert len(one["controllers"]["task_pi"]["per_episode_rms_position_mm"]) == 3
    one = evaluate("agents/ellipse", episodes=2, seed=1, env_overrides=short, controllers=["feedforward", "policy"])
    assert same(one, evaluate("agents/ellipse", episodes=2, seed=1, env_overrides=short,
                              controllers=["feedforward", "policy"], workers=2))


class _Env:
    """An env of one step whose policy decides what a worker does."""

    def reset(self, seed=None, options=None):
        return np.zeros(1), {}

    def step(self, action):
        from cspr_gym.evaluation.scoreboard import _RECORD

        return np.zeros(1), 0.0, True, False, {**{k: float(action) for k in _RECORD}, "termination_reason": None}


def _raises(obs):
    raise ValueError("this policy fails on plant 7")


def _dies(obs):
    import os

    os._exit(3)


def test_worker_processes_raise_an_episodes_error_and_a_dead_worker_instead_of_hanging():
    from concurrent.futures.process import BrokenProcessPool

    from cspr_gym.evaluation.scoreboard import run_episodes

    ok = lambda obs: 2.0  # noqa: E731
    records = run_episodes([(_Env(), ok, 0, 0, None), (_Env(), lambda obs: 5.0, 1, 1, None)], workers=2)
    assert [float(r["t"][0]) for r in records] == [2.0, 5.0]  # in the jobs' order
    with pytest.raises(ValueError, match="this policy fails on plant 7"):
        run_episodes([(_Env(), ok, 0, 0, None), (_Env(), _raises, 7, 7, None)], workers=2)
    with pytest.raises(BrokenProcessPool):
        run_episodes([(_Env(), ok, 0, 0, None), (_Env(), _dies, 1, 1, None)], workers=2)


def test_a_scoreboard_that_runs_while_another_starts_its_workers_keeps_its_own_episodes(monkeypatch):
    """Two scoreboards at once (from two threads, say): one whose pool is being made while
    another runs from start to end gives its workers its own jobs, not the other's or none
    (the jobs go to the workers with the fork, not through a global of this process)."""
    from cspr_gym.evaluation import scoreboard

    real = scoreboard.ProcessPoolExecutor
    other = {}

    def another_scoreboard_first(*args, **kwargs):  # another scoreboard runs whole, then this pool is made
        if not other:
            other["started"] = True  # its own pool is made as it comes
            other["records"] = scoreboard.run_episodes([(_Env(), lambda obs: 7.0, 3, 3, None)] * 2, workers=2)
        return real(*args, **kwargs)

    monkeypatch.setattr(scoreboard, "ProcessPoolExecutor", another_scoreboard_first)
    records = scoreboard.run_episodes([(_Env(), lambda obs: 2.0, 0, 0, None), (_Env(), lambda obs: 5.0, 1, 1, None)],
                                      workers=2)
    assert [float(r["t"][0]) for r in records] == [2.0, 5.0]
    assert [float(r["t"][0]) for r in other["records"]] == [7.0, 7.0]


def test_bad_workers_are_refused_by_name_before_any_episode(capsys):
    from cspr_gym.evaluation.evaluate import compare_controllers, evaluate
    from cspr_gym.evaluation.robustness import parse_vary, robustness

    for bad in (0, 2.0, True, 257):
        with pytest.raises(ValueError, match=rf"workers must be a whole number in \[1, 256\]; got {bad}$"):
            compare_controllers("cspr_gym/Ellipse-v0", episodes=1, workers=bad)
        with pytest.raises(ValueError, match=rf"workers must be a whole number in \[1, 256\]; got {bad}$"):
            evaluate("agents/ellipse", episodes=1, workers=bad)
        with pytest.raises(ValueError, match=rf"workers must be a whole number in \[1, 256\]; got {bad}$"):
            robustness("agents/ellipse", parse_vary(["kp=100"]), episodes=1, workers=bad)
    assert main(["evaluate", "agents/ellipse", "--workers", "0"]) == 2
    assert "workers must be a whole number in [1, 256]; got 0" in capsys.readouterr().err
    assert main(["robustness", "agents/ellipse", "--vary", "kp=100", "--workers", "300"]) == 2
    assert "workers must be a whole number in [1, 256]; got 300" in capsys.readouterr().err
    assert main(["tune", "task_pi", "ellipse", "--workers", "-1"]) == 2
    assert "workers must be a whole number in [1, 256]; got -1" in capsys.readouterr().err
    assert main(["compare", "ellipse", "--workers", "0"]) == 2
    assert "workers must be a whole number in [1, 256]; got 0" in capsys.readouterr().err
    assert main(["learn-ilc", "ellipse", "--workers", "0"]) == 2
    assert "workers must be a whole number in [1, 64]; got 0" in capsys.readouterr().err


def test_more_than_one_worker_is_refused_where_processes_cannot_be_forked_and_is_not_the_default_off_linux(
        monkeypatch):
    import multiprocessing

    from cspr_gym.evaluation import scoreboard

    assert scoreboard.check_workers(1) == 1
    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    with pytest.raises(ValueError, match=r"workers=2 runs episodes in forked processes, which this platform cannot "
                                         r"make \(start methods \['spawn'\]\); give workers=1"):
        scoreboard.check_workers(2)
    assert scoreboard.check_workers(1) == 1
    monkeypatch.setattr(scoreboard.sys, "platform", "darwin")
    assert scoreboard.default_workers() == 1
    monkeypatch.setattr(scoreboard.sys, "platform", "linux")
    assert scoreboard.default_workers() == min(scoreboard.usable_cores(), scoreboard.MAX_WORKERS)


def test_tune_on_worker_processes_chooses_from_the_same_figures_as_one_episode_at_a_time(monkeypatch):
    """cspr tune runs the baseline's and every candidate's episodes at once over the workers: the
    same candidates' figures as on one process, and each candidate's as its own episodes give."""
    from cspr_gym.control.controllers import CONTROLLERS
    from cspr_gym.evaluation.scoreboard import run_episode, summary
    from cspr_gym.evaluation.tuning import training_plants, tune

    monkeypatch.setattr(CONTROLLERS["task_pi"], "tuning_grid", {"kp": [0.1, 0.3]})  # two candidates, quick
    short = {"periods": 1}
    logs = {1: [], 2: []}
    one = tune("task_pi", "cspr_gym/Ellipse-v0", plants=1, env_kwargs=short, log=logs[1].append)
    assert one == tune("task_pi", "cspr_gym/Ellipse-v0", plants=1, env_kwargs=short, log=logs[2].append, workers=2)
    assert logs[1] == logs[2] and len(logs[1]) == 4  # the baseline, each candidate, the choice
    assert [c["gains"]["kp"] for c in one["candidates"]] == [0.1, 0.3]
    env = gym.make("cspr_gym/Ellipse-v0", **short).unwrapped
    gains = one["candidates"][1]["gains"]
    eps = [run_episode(env, classical_policy("task_pi", env, gains), s, i) for i, s in enumerate(training_plants(1))]
    assert one["candidates"][1]["slack_time_s"] == summary(eps, env.reference.duration)["slack_time_s"]
    zero = np.zeros(6, np.float32)
    ff = summary([run_episode(env, lambda obs: zero, s, i) for i, s in enumerate(training_plants(1))],
                 env.reference.duration)
    assert one["feedforward"]["rms_position_mm"] == ff["rms_position_mm"]


_ORPHAN_PARENT = r"""
import os, time
import numpy as np
from cspr_gym.evaluation.scoreboard import _RECORD, run_episodes

class Env:
    def reset(self, seed=None, options=None):
        return np.zeros(1), {}

    def step(self, action):
        return np.zeros(1), 0.0, True, False, {**{k: 0.0 for k in _RECORD}, "termination_reason": None}

def sleeps(obs):
    os.write(1, f"worker {os.getpid()}\n".encode())  # one write: the two workers' lines never interleave
    time.sleep(120)
    return 0.0

run_episodes([(Env(), sleeps, 0, 0, None), (Env(), sleeps, 1, 1, None)], workers=2)
"""


@pytest.mark.skipif(not pathlib.Path("/proc/self/stat").exists(), reason="reads a process's state in /proc")
@pytest.mark.parametrize("how", ["SIGTERM", "SIGKILL"])
def test_no_worker_outlives_a_scoreboard_killed_by_a_signal(how):
    """A forked worker holds both ends of its pool's pipes: without die_with_parent it would wait
    for its next job forever once the process that made it was killed."""
    import os
    import selectors
    import signal
    import subprocess
    import sys
    import time

    parent = subprocess.Popen([sys.executable, "-c", _ORPHAN_PARENT], stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, bufsize=0)
    out, deadline = b"", time.monotonic() + 120
    try:
        with selectors.DefaultSelector() as sel:  # both workers in an episode, or the test ends in 120 s
            sel.register(parent.stdout, selectors.EVENT_READ)
            while out.count(b"\n") < 2 and sel.select(timeout=max(0.0, deadline - time.monotonic())):
                chunk = os.read(parent.stdout.fileno(), 4096)  # unbuffered: select sees all that is unread
                if not chunk:
                    break
                out += chunk
        lines = out.decode().splitlines()
        assert len(lines) == 2 and all(x.startswith("worker ") for x in lines), (lines, parent.poll())
        workers = [int(x.split()[1]) for x in lines]
    finally:
        parent.send_signal(getattr(signal, how))
        parent.wait(timeout=30)
        parent.stdout.close()

    def alive(pid):
        try:
            os.kill(pid, 0)
            with open(f"/proc/{pid}/stat") as f:  # a zombie (reaped by init soon) has ended
                return f.read().split(")")[-1].split()[0] != "Z"
        except (ProcessLookupError, FileNotFoundError):
            return False

    deadline = time.monotonic() + 10
    while any(alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [w for w in workers if alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, f"workers {left} outlived their parent ({how})"
