"""`cspr robustness`: the rows, their pairing, and bad --vary values refused by name."""

import json

import pytest

from cspr_gym.cli import main
from cspr_gym.evaluation.robustness import (
    NOISE_KEYWORDS,
    format_robustness,
    parse_vary,
    robustness,
    row_overrides,
    verdict,
)
from cspr_gym.training.agents import shipped_agent_dir

SHORT = {"periods": 1, "transition_periods": 3}


@pytest.mark.parametrize("vary, words", [
    (None, ["--vary PARAM=V1,V2,... is required", "EA"]),
    (["stiffness=2"], ["unknown parameter 'stiffness'", "winding_scale", "action_delay_steps"]),
    (["EA"], ["--vary must be PARAM=V1,V2,...", "'EA'"]),
    (["EA=1", "EA=2"], ["--vary EA given twice"]),
    (["EA=soft"], ["--vary EA value (a scale of the training range) must be a number", "'soft'"]),
    (["EA=400:300"], ["--vary EA value '400:300'", "high must be in [400, inf)", "300"]),
    (["winding_scale=30"], ["randomization['winding_scale']", "[-0.2, 0.2]"]),
    (["EA=1,,2"], ["1 to 20 comma-separated values"]),
    (["action_delay_steps=1.5"], ["whole number of policy steps", "'1.5'"]),
    (["kp=-1"], ["--vary kp value must be in [0, inf)", "-1"]),
    (["noise_scale=nan"], ["--vary noise_scale value must be finite"]),
])
def test_bad_vary_is_refused_by_name(vary, words):
    with pytest.raises(ValueError) as err:
        parse_vary(vary)
    for w in words:
        assert w in str(err.value)


def test_values_become_env_keywords():
    assert parse_vary(["EA=0.5,250:350", "action_delay_steps=0,2", "kp=100"]) == [
        ("EA", [{"scale": 0.5}, [250.0, 350.0]]), ("action_delay_steps", [0, 2]), ("kp", [100.0])]
    assert row_overrides("EA", [250.0, 350.0], {"randomization": {"winding_scale": {"scale": 2}}}) == {
        "randomization": {"winding_scale": {"scale": 2}, "EA": [250.0, 350.0]}}
    noisy = row_overrides("noise_scale", 3.0, {"position_noise_mm": 0.2})
    assert set(noisy) == set(NOISE_KEYWORDS)
    assert noisy["position_noise_mm"] == pytest.approx(0.6) and noisy["orientation_noise_deg"] == pytest.approx(0.15)


def test_rows_share_plants_and_noise_so_a_neutral_row_repeats_the_nominal():
    """EA scaled by 1 and a delay of 0 are the agent's own env: their rows are the nominal row's
    figures exactly, and a moved range changes them."""
    rep = robustness(str(shipped_agent_dir("ellipse")), parse_vary(["EA=1,250:350", "action_delay_steps=0"]),
                     episodes=2, env_overrides=SHORT)
    nominal, ea1, soft, nodelay = rep["rows"]
    assert [r["label"] for r in rep["rows"]] == ["nominal", "x1", "250:350", "0"]
    assert ea1["controllers"] == nominal["controllers"] and nodelay["controllers"] == nominal["controllers"]
    assert soft["controllers"]["policy"] != nominal["controllers"]["policy"]
    assert set(nominal["controllers"]) == {"feedforward", "task_pi", "repetitive", "policy"}
    assert "no shipped ILC table" in nominal["skipped_controllers"]["ilc"]  # transition_periods 3: none learned
    best = nominal["best_classical"]
    assert best in ("task_pi", "repetitive") and best not in nominal["vs_best_classical"]
    assert verdict(nominal) in ("ahead", "behind", "level")
    assert "250:350" in format_robustness(rep)


def test_cli_refuses_an_output_in_a_missing_folder_before_running(tmp_path, capsys):
    rc = main(["robustness", "--vary", "EA=1", "--out", str(tmp_path / "no" / "r.json")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err
    rc = main(["robustness", "--vary", "EA=hard"])
    assert rc == 2 and "--vary EA value" in capsys.readouterr().err


def test_cli_writes_the_report(tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = main(["robustness", str(shipped_agent_dir("ellipse")), "--vary", "kp=200", "--episodes", "1",
               "--set", "periods=1", "--set", "transition_periods=3", "--out", str(out)])
    assert rc == 0
    rep = json.loads(out.read_text())
    assert [r["parameter"] for r in rep["rows"]] == ["nominal", "kp"]
    assert rep["rows"][1]["env_overrides"] == {"kp": 200.0}
    assert "policy / best classical" in capsys.readouterr().out
