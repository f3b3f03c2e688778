"""The `cspr trajectory`, `export`, `errata`, `baseline` and `evaluate` commands."""

import json
import pathlib
import shutil

import numpy as np
import pytest

from cspr_gym.cli import main
from cspr_gym.core.orientation import quaternion_to_matrix
from cspr_gym.core.robot import Robot


def run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_trajectory_combined_json_shows_paper_figures(capsys):
    rc, out, _ = run(capsys, "trajectory", "combined", "--json")
    assert rc == 0
    rep = json.loads(out)
    for key in ("period_s", "omega_rad_s", "conditions", "tension_min_N", "tension_max_N",
                "closed_form_max_rel_error", "static_workspace"):
        assert key in rep
    assert round(rep["omega_rad_s"], 4) == 2.5573
    assert round(rep["NK_max_N"], 3) == -2.893
    assert round(rep["DK_max_m"], 3) == -1.365
    assert round(rep["zeta_r_min_m2"], 2) == 0.14
    assert round(rep["eta_bound_m2"], 3) == 0.119
    assert round(rep["NKn_min"], 3) == 1.636
    assert all(c["holds"] for c in rep["conditions"].values())
    assert rep["tension_min_N"] > 0
    assert set(rep["static_workspace"]) >= {"outside_fraction", "max_distance_m"}


def test_trajectory_text_and_plot(capsys, tmp_path):
    out_png = tmp_path / "fig.png"
    rc, out, _ = run(capsys, "trajectory", "natural-combined", "--set", "theta0=pi/8",
                     "--plot", str(out_png))
    assert rc == 0 and "(59)" in out and "holds" in out
    assert out_png.stat().st_size > 10_000


def test_export_csv(capsys, tmp_path):
    path = tmp_path / "ellipse.csv"
    rc, out, _ = run(capsys, "export", "ellipse", "--rate", "100", "--periods", "2", "--out", str(path))
    assert rc == 0
    header = path.read_text().splitlines()[0].split(",")
    assert header == ["t", "x", "y", "z", "qw", "qx", "qy", "qz"] + [f"l{j}" for j in range(1, 7)] + [
        f"f{j}" for j in range(1, 7)]
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    period = 2 * np.pi / np.sqrt(9.81 / 1.5)
    assert len(data) == int(np.floor(6 * period * 100 + 1e-9)) + 1  # 4 transition + 2 periods
    np.testing.assert_allclose(data[0, 1:4], [0, 0, -1.5], atol=1e-12)  # starts at rest at p_s
    rob = Robot.prototype()
    Q = quaternion_to_matrix(data[:, 4:8])
    np.testing.assert_allclose(data[:, 8:14], rob.cable_lengths(data[:, 1:4], Q), rtol=1e-10)
    assert data[:, 14:20].min() > 0
    first = path.read_text().splitlines()[200].split(",")
    assert max(len(v.replace("-", "").replace(".", "").lstrip("0")) for v in first[1:]) >= 9


def test_errata_command(capsys):
    rc, out, _ = run(capsys, "errata")
    assert rc == 0 and "eq76_h1" in json.loads(out)


def test_allow_infeasible_flag(capsys):
    rc, out, _ = run(capsys, "trajectory", "ellipse", "--set", "mu1=2.5", "--allow-infeasible", "--json")
    assert rc == 0 and not json.loads(out)["all_conditions_hold"]


def test_baseline_json_has_the_error_budget(capsys):
    rc, out, _ = run(capsys, "baseline", "ellipse", "--periods", "1", "--json")
    assert rc == 0
    rep = json.loads(out)
    assert set(rep["conditions"]) == {"ideal", "sources_off", "elasticity", "pulleys", "spools", "all"}
    for m in rep["conditions"].values():
        for key in ("rms_position_mm", "max_position_mm", "rms_orientation_deg", "tension_min_N",
                    "tension_max_N", "slack_time_s"):
            assert np.isfinite(m[key])
    assert 0 < rep["ideal_open_loop_rms_mm"] < 2
    assert rep["conditions"]["ideal"]["rms_position_mm"] < 1


def test_evaluate_missing_agent_is_a_clear_error(capsys, tmp_path):
    rc, _, err = run(capsys, "evaluate", str(tmp_path / "nothing"))
    assert rc == 2 and "agent folder" in err and "does not exist" in err


def test_evaluate_write_report_only_for_the_test_plants(capsys, tmp_path):
    rc, _, err = run(capsys, "evaluate", str(tmp_path), "--plants", "validation", "--write-report")
    assert rc == 2 and "--write-report records the test-set figures; got --plants validation" in err


def test_evaluate_env_overrides_are_checked(capsys, tmp_path):
    agent = str(pathlib.Path(__file__).resolve().parents[1] / "agents" / "ellipse")
    rc, _, err = run(capsys, "evaluate", agent, "--episodes", "1", "--set", "plant_seeds=train")
    assert rc == 2 and "an evaluation's env_overrides: env keyword(s) ['plant_seeds'] cannot be set here" in err
    rc, _, err = run(capsys, "evaluate", agent, "--set", "floor")
    assert rc == 2 and "--set expects KEY=VALUE; got 'floor'" in err
    rc, _, err = run(capsys, "evaluate", agent, "--set", "w_slack=1", "--write-report")
    assert rc == 2 and "--write-report records the agent's own env" in err


def test_baseline_text_nominal_and_closed_form(capsys):
    """--nominal takes the default plant (no seeded draw), --closed-form the paper's closed-form
    feedforward; the header says which, and each condition has a row of the budget's figures
    (to the 4 digits printed: the default plant's run, and on the combined motion, where the
    closed form is an approximation, the closed form's run, not the exact one's)."""
    from cspr_gym.control.budget import baseline_run
    from cspr_gym.core.trajectories import Combined, Ellipse, TransitionFromRest
    from cspr_gym.plant.config import PlantConfig

    rows = {}
    for name, extra in (("ellipse", ()), ("combined", ("--closed-form",))):
        rc, out, _ = run(capsys, "baseline", name, "--periods", "1", "--nominal", *extra)
        assert rc == 0
        lines = out.splitlines()
        assert lines[0].startswith(f"baseline on {name}: transition ")
        assert lines[0].endswith("default parameters, feedforward " + ("closed form" if extra else "exact"))
        assert lines[1].split() == ["condition", "rms_position_mm", "max_position_mm", "rms_orientation_deg",
                                    "tension_min_N", "tension_max_N", "slack_time_s"]
        rows[name] = {ln.split()[0]: [float(x) for x in ln.split()[1:]] for ln in lines[2:8]}
        assert list(rows[name]) == ["ideal", "sources_off", "elasticity", "pulleys", "spools", "all"]
        assert lines[8].startswith("ideal plant, feedforward only, first period: ")
    default_all = baseline_run(TransitionFromRest(Ellipse()), PlantConfig.condition("all"), 1)
    assert rows["ellipse"]["all"][0] == pytest.approx(default_all["rms_position_mm"], rel=1e-3)
    combined = TransitionFromRest(Combined())
    cf, exact = (baseline_run(combined, PlantConfig.condition("ideal"), 1, closed_form=c)["rms_position_mm"]
                 for c in (True, False))
    assert rows["combined"]["ideal"][0] == pytest.approx(cf, rel=1e-3) and cf != pytest.approx(exact, rel=1e-3)


def test_evaluate_with_no_agent_scores_the_shipped_combined_agent_and_plots(capsys, tmp_path):
    plots = tmp_path / "plots"
    rc, out, _ = run(capsys, "evaluate", "--episodes", "1", "--controllers", "feedforward,policy", "--plot", str(plots))
    assert rc == 0
    assert out.startswith("cspr_gym/Combined-v0: residual PPO policy (agent ")
    assert "agents/combined, base task_pi" in out
    assert out.splitlines()[1].split() == ["feedforward", "policy"]
    assert (plots / "tracking_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"plots written to {plots}" in out


def test_evaluate_write_report_rewrites_the_agents_report(capsys, tmp_path):
    agent = tmp_path / "ellipse"
    shutil.copytree(pathlib.Path(__file__).resolve().parents[1] / "agents" / "ellipse", agent)
    before = json.loads((agent / "report.json").read_text())
    rc, out, _ = run(capsys, "evaluate", str(agent), "--episodes", "1", "--seed", "4", "--write-report", "--json")
    assert rc == 0
    printed, saved = json.loads(out), json.loads((agent / "report.json").read_text())
    assert saved == printed and saved != before
    assert saved["episodes"] == 1 and saved["plant_seeds"] == [2_000_004]  # seed 4, 1 plant: the 5th test plant
    assert not [p.name for p in agent.iterdir() if p.name.startswith(".tmp")]
