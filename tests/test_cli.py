"""The `cspr trajectory`, `cspr export` and `cspr errata` commands."""

import json
import pathlib

import numpy as np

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
    assert rc == 2 and "env keyword(s) ['plant_seeds'] cannot be set for an evaluation" in err
    rc, _, err = run(capsys, "evaluate", agent, "--set", "floor")
    assert rc == 2 and "--set expects KEY=VALUE; got 'floor'" in err
    rc, _, err = run(capsys, "evaluate", agent, "--set", "w_slack=1", "--write-report")
    assert rc == 2 and "--write-report records the agent's own env" in err
