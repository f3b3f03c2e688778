"""The paper's reported figures, the conditions, and refusals of infeasible trajectories."""

import math

import pytest

from cspr_gym.core.errata import report as errata_report
from cspr_gym.core.errors import InfeasibleTrajectoryError
from cspr_gym.core.families.combined import combined_figures
from cspr_gym.core.feasibility import assert_feasible, conditions
from cspr_gym.core.trajectories import (
    Combined,
    Ellipse,
    NaturalCombined,
    NaturalTranslation,
    TransitionFromRest,
)


def test_paper_reported_combined_figures():
    f = combined_figures(Combined())
    assert f["NK_max_N"] == pytest.approx(-2.893, abs=5e-4)
    assert f["DK_max_m"] == pytest.approx(-1.365, abs=5e-4)
    assert f["zeta_r_min_m2"] == pytest.approx(0.14, abs=5e-3)
    assert f["eta_bound_m2"] == pytest.approx(0.119, abs=5e-4)
    assert f["NKn_min"] == pytest.approx(1.636, abs=5e-4)
    assert f["NK1_N"] == pytest.approx(0.316 * 9.81 / 1.5 * 0.035, rel=1e-9)  # N_K1 = m w^2 d
    assert Combined().omega == pytest.approx(2.5573, abs=5e-5)
    assert all(c.holds for c in f["conditions"])


@pytest.mark.parametrize("traj", [NaturalTranslation(), NaturalCombined(), Ellipse(), Combined()],
                         ids=lambda t: t.name)
def test_defaults_are_feasible(traj):
    conds = assert_feasible(TransitionFromRest(traj))
    assert conds and all(c.holds for c in conds)


def test_eq59_is_where_the_eq58_stiffness_vanishes():
    """(59)'s bound checked against eq. (58) itself: K_n(z) = K_s (1 + d^2 K_s cos(theta0) /
    (d z K_s - c_I w^2)) is 0 at the bound, positive below it and negative just above; at the
    design's z_s, K_n = m w^2 (w = sqrt(K_n / m))."""
    tr = NaturalCombined()
    c = {c.name: c for c in conditions(tr)}["(59)"]
    cI, d = tr.robot.inertia_coefficient(tr.theta0), tr.robot.d

    def K_n(z):
        return tr.K_s * (1 + d**2 * tr.K_s * math.cos(tr.theta0) / (d * z * tr.K_s - cI * tr.omega**2))

    assert abs(K_n(c.bound)) < 1e-12 * tr.K_s
    assert K_n(c.bound - 1e-3) > 0 > K_n(c.bound + 1e-3)
    assert K_n(tr.z_s) == pytest.approx(tr.robot.mass * tr.omega**2, rel=1e-12)
    assert c.value == tr.z_s == -1.5 and c.holds


def test_infeasible_amplitude_is_refused_naming_the_condition():
    with pytest.raises(InfeasibleTrajectoryError, match=r"condition \(69\).*VIOLATED"):
        assert_feasible(TransitionFromRest(Ellipse(mu1=2.5)))


def test_negative_exact_tension_is_refused_naming_time_and_value():
    ref = TransitionFromRest(Ellipse(), n_periods=2)  # too short a blend: tension dips below 0
    with pytest.raises(InfeasibleTrajectoryError, match=r"exact tension of cable 1 is -0.15\d* N at t=2.8"):
        assert_feasible(ref)


def test_natural_translation_needs_d_zero():
    with pytest.raises(InfeasibleTrajectoryError, match=r"condition \(29\) \(d = 0"):
        assert_feasible(TransitionFromRest(NaturalTranslation(robot=Combined().robot)))


def test_allow_infeasible_goes_on():
    conds = assert_feasible(TransitionFromRest(Ellipse(mu1=2.5)), allow_infeasible=True)
    assert not all(c.holds for c in conds)


def test_errata_figures():
    r = errata_report()
    assert r["eq76_h1"]["printed_max_rel_error"] > 0.5
    assert r["eq76_h1"]["corrected_max_rel_error"] < 0.02
    assert r["eq77_factor"]["tight_bound_2_max_eta_m2"] < r["eq77_factor"]["printed_bound_2sqrt7_max_eta_m2"]
    assert r["eq56_clockwise"]["printed_eq52_residual_max_m"] > 0.5
    assert r["eq56_clockwise"]["corrected_max_rel_dev_from_eq65"] < 1e-12
    e = r["eq69_sufficiency"]
    assert e["eq69_holds"] and e["min_exact_tension_N"] < 0 and e["corrected_lhs"] > e["eq69_rhs"]
