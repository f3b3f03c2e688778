"""A 20,000-step soak (benchmarks/soak.py; the README reports the million-step run)."""

import importlib.util
import pathlib

spec = importlib.util.spec_from_file_location("soak", pathlib.Path(__file__).resolve().parents[1] / "benchmarks" /
                                              "soak.py")
soak = importlib.util.module_from_spec(spec)
spec.loader.exec_module(soak)


def test_soak_20k_steps_every_id_and_action_kind():
    r = soak.soak(20_000, plants=30)
    assert r["steps"] >= 20_000 and r["episodes"] >= 20 and r["plant_seeds"] >= 20
    assert r["exceptions"] == 0 and r["non_finite"] == 0 and r["mujoco_warnings"] == 0
    assert sum(r["termination_reasons"].values()) == r["episodes"]
