"""The paper's sufficient positive-tension conditions, each with its value, and the exact check.

A planned trajectory is refused (InfeasibleTrajectoryError) when a condition fails or the
exact solve gives a non-positive tension anywhere on the transition or the period, unless
allow_infeasible=True: research use may go on, the exact solve then being the judge.
"""

from __future__ import annotations

import numpy as np

from cspr_gym.core.errors import InfeasibleTrajectoryError
from cspr_gym.core.family import Condition, Trajectory
from cspr_gym.core.feedforward import inverse_dynamics
from cspr_gym.core.trajectories import TransitionFromRest

__all__ = ["Condition", "assert_feasible", "conditions", "exact_tension_check"]


def conditions(traj: Trajectory) -> list[Condition]:
    """The family's sufficient conditions, evaluated ([] where it has none in closed form)."""
    return traj.conditions()


def exact_tension_check(reference: TransitionFromRest, n_per_period: int = 2000):
    """Exact tensions over the transition and one period: (t, tension (N, 6))."""
    traj = reference.trajectory
    n_periods = reference.n_periods + 1
    t = np.linspace(0.0, n_periods * traj.period, n_periods * n_per_period + 1)
    ff = inverse_dynamics(traj.robot, reference.sample(t))
    return t, ff.tension


def assert_feasible(reference: TransitionFromRest, allow_infeasible: bool = False) -> list[Condition]:
    """Evaluate the conditions and the exact tensions; raise on the first failure unless allowed."""
    conds = conditions(reference.trajectory)
    failures = [str(c) for c in conds if not c.holds]
    t, tension = exact_tension_check(reference)
    if not np.all(np.isfinite(tension)):
        i = int(np.argmax(~np.isfinite(tension).all(axis=1)))
        failures.append(f"exact solve singular (M not invertible) at t={t[i]:.4f} s")
    else:
        i, j = np.unravel_index(np.argmin(tension), tension.shape)
        if tension[i, j] <= 0:
            failures.append(f"exact tension of cable {j + 1} is {tension[i, j]:.6g} N at t={t[i]:.4f} s "
                            f"(must be > 0; transition ends at {reference.duration:.4f} s)")
    if failures and not allow_infeasible:
        raise InfeasibleTrajectoryError(
            f"trajectory {reference.trajectory.name!r} refused: " + "; ".join(failures)
            + ". Pass allow_infeasible=True (CLI: --allow-infeasible) to go on anyway.")
    return conds
