"""The analytic baseline's set-points against its documented formula, recomputed here from the
analytic core's reference and inverse dynamics, with derivatives by finite differences at a
step far finer than the drives' grid (nothing of cspr_gym.control.baseline's own arithmetic)."""

import numpy as np
import pytest

from cspr_gym.control.baseline import baseline_setpoints, reference_table
from cspr_gym.core.feedforward import inverse_dynamics
from cspr_gym.core.trajectories import Combined, Ellipse, TransitionFromRest

EA, DRUM_MASS, DT = 400.0, 0.09, 0.002


def documented(reference, t):
    """l_ref(t) = rho EA / (EA + tau), rho the point-eyelet length |p + Q a_j - b_j| by hand."""
    s = reference.sample(np.atleast_1d(t))
    rob = reference.robot
    rho = np.linalg.norm(s.p[:, None, :] + np.einsum("nik,jk->nji", s.Q, rob.a) - rob.b[None], axis=2)
    tau = inverse_dynamics(rob, s).tension
    return rho * EA / (EA + tau), tau


@pytest.mark.parametrize("traj", [Ellipse(), Combined()], ids=lambda t: t.name)
def test_setpoints_follow_the_documented_formula(traj):
    """u_k = tau(t_k + dt/2) - m_drum l_ref''(t_k + dt/2); length l_ref(t_k); rate l_ref'(t_k);
    at steps in the transition from rest and on the periodic motion."""
    reference = TransitionFromRest(traj, n_periods=4)
    n = int(round((reference.duration + traj.period) / DT))
    sp = baseline_setpoints(reference_table(reference, DT, n), EA, DRUM_MASS, kp=150.0, kd=12.0)
    h = 1e-4
    for k in (1, n // 7, n // 2, n - 2):
        t = k * DT
        grid, _ = documented(reference, t + DT * np.arange(-1, 3))  # l_ref at t_{k-1} .. t_{k+2}
        np.testing.assert_allclose(sp.length[k], grid[1], rtol=1e-12)
        # the drives get l_ref' and l_ref'' as central differences on the drive grid ...
        rate = (grid[2] - grid[0]) / (2 * DT)
        accel = ((grid[3] - grid[1]) / (2 * DT) - rate) / DT
        np.testing.assert_allclose(sp.rate[k], rate, rtol=1e-9, atol=1e-12)
        lm, tau_mid = documented(reference, t + DT / 2)
        np.testing.assert_allclose(sp.ff[k], tau_mid[0] - DRUM_MASS * accel, rtol=1e-9, atol=1e-12)
        # ... within their truncation error (dt^2/6 times the third derivative: < 2e-5 m/s here)
        true_rate = (documented(reference, t + h)[0] - documented(reference, t - h)[0]) / (2 * h)
        np.testing.assert_allclose(sp.rate[k], true_rate[0], atol=2e-5)
        true_accel = (documented(reference, t + DT / 2 + 10 * h)[0] - 2 * lm
                      + documented(reference, t + DT / 2 - 10 * h)[0]) / (10 * h) ** 2
        np.testing.assert_allclose(sp.ff[k], tau_mid[0] - DRUM_MASS * true_accel[0], atol=1e-4)
    assert (sp.kp, sp.kd) == (150.0, 12.0)
