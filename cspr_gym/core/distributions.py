"""Distributions of trajectories: ranges of a family's design parameters, drawn per episode.

Every draw is a trajectory the core accepts: its sufficient conditions (where the family has
them) and the exact tensions over the transition and a period (core.feasibility). A draw that
fails is redrawn from the same generator, so a trajectory seed always gives the same
trajectory, and the count of redraws is reported. Trajectory seeds are split into train,
validation and test sets as plant seeds are: training never meets a held-out trajectory.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from cspr_gym.core.errors import InfeasibleTrajectoryError, check_int, check_range, short_repr
from cspr_gym.core.feasibility import assert_feasible
from cspr_gym.core.trajectories import FAMILIES, TransitionFromRest, make_trajectory

TRAJECTORY_SEED_SETS = {"train": (0, 1_000_000), "validation": (1_000_000, 1_001_000),
                        "test": (2_000_000, 2_001_000)}
MAX_REDRAWS = 200  # draws tried for one trajectory seed before the distribution is refused


@dataclass(frozen=True)
class TrajectoryDistribution:
    """Uniform ranges {parameter: (low, high)} of a family's numeric design parameters; the
    other parameters are `fixed` (the family's defaults unless given)."""

    family: str
    ranges: dict
    fixed: dict = dataclasses.field(default_factory=dict)
    transition_periods: int = 4

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise ValueError(f"unknown trajectory {self.family!r}; choose one of {sorted(FAMILIES)}")
        if not isinstance(self.ranges, dict) or not self.ranges:
            raise ValueError(f"trajectory_distribution must be a non-empty dict {{parameter: [low, high]}}; got "
                             f"{short_repr(self.ranges)}")
        cls = FAMILIES[self.family]
        numeric = [f.name for f in dataclasses.fields(cls) if f.name != "robot" and not isinstance(f.default, str)]
        clean = {}
        for name, rng in self.ranges.items():
            if name not in numeric:
                raise ValueError(f"trajectory_distribution: {short_repr(name)} is not a numeric design parameter of "
                                 f"{self.family!r}; allowed: {numeric}")
            if not isinstance(rng, (list, tuple)) or len(rng) != 2:
                raise ValueError(f"trajectory_distribution[{name!r}] must be [low, high]; got {short_repr(rng)}")
            lo = check_range(f"trajectory_distribution[{name!r}] low", rng[0])
            hi = check_range(f"trajectory_distribution[{name!r}] high", rng[1], low=lo)
            clean[name] = (lo, hi)
        both = sorted(set(clean) & set(self.fixed))
        if both:
            raise ValueError(f"trajectory_distribution and trajectory_params both set {both}: a parameter is "
                             "either drawn or fixed")
        object.__setattr__(self, "ranges", clean)
        check_int("transition_periods", self.transition_periods, low=0)
        make_trajectory(self.family, **self.fixed)  # bad fixed parameters are refused here, not redrawn

    @property
    def names(self) -> tuple[str, ...]:
        """The drawn parameters, in the order of the observation's entry."""
        return tuple(self.ranges)

    def scaled(self, params: dict) -> np.ndarray:
        """The drawn parameters mapped to [-1, 1] over their ranges (0 where a range is a point)."""
        out = np.zeros(len(self.ranges))
        for i, (name, (lo, hi)) in enumerate(self.ranges.items()):
            out[i] = 0.0 if hi == lo else 2.0 * (params[name] - lo) / (hi - lo) - 1.0
        return out

    def draw(self, seed: int) -> tuple[TransitionFromRest, dict, int]:
        """(reference, drawn parameters, redraws) for a trajectory seed; the same seed gives the same."""
        check_int("trajectory seed", seed, low=0)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7A3D]))
        last = None
        for redraws in range(MAX_REDRAWS):
            u = rng.uniform(0.0, 1.0, len(self.ranges))
            params = {name: lo + x * (hi - lo) for x, (name, (lo, hi)) in zip(u, self.ranges.items())}
            try:
                ref = TransitionFromRest(make_trajectory(self.family, **self.fixed, **params),
                                         n_periods=self.transition_periods)
                assert_feasible(ref)
            except (ValueError, InfeasibleTrajectoryError) as err:
                last = err
                continue
            return ref, {k: float(v) for k, v in params.items()}, redraws
        raise ValueError(f"trajectory_distribution {self.ranges} of {self.family!r}: {MAX_REDRAWS} draws for "
                         f"trajectory seed {seed} were all refused (the last: {last}); narrow the ranges")

    def nominal(self) -> tuple[TransitionFromRest, dict, int]:
        """(reference, parameters, 0) of the family's own trajectory (its defaults with the fixed
        parameters): a generalist scored where the specialist was trained. Refused where a
        default lies outside its range (the observation would leave [-1, 1])."""
        traj = make_trajectory(self.family, **self.fixed)
        params = {name: float(getattr(traj, name)) for name in self.ranges}
        outside = {k: v for k, v in params.items() if not self.ranges[k][0] <= v <= self.ranges[k][1]}
        if outside:
            raise ValueError(f"the nominal {self.family!r} has {outside} outside trajectory_distribution "
                             f"{self.ranges}")
        ref = TransitionFromRest(traj, n_periods=self.transition_periods)
        assert_feasible(ref)
        return ref, params, 0

    def acceptance(self, n: int = 200, first_seed: int = 0) -> dict:
        """How often a raw draw is accepted, over n trajectory seeds (a property of the ranges)."""
        redraws = [self.draw(first_seed + i)[2] for i in range(n)]
        return {"draws": n, "mean_redraws": float(np.mean(redraws)), "max_redraws": int(max(redraws)),
                "acceptance": float(n / (n + sum(redraws)))}


def trajectory_seed(sets_or_list, rng: np.random.Generator) -> int:
    """A trajectory seed from a named set (train, validation, test) or a list of seeds."""
    if isinstance(sets_or_list, str):
        lo, hi = TRAJECTORY_SEED_SETS[sets_or_list]
        return int(rng.integers(lo, hi))
    seeds = list(sets_or_list)
    return int(seeds[int(rng.integers(len(seeds)))])


def held_out_trajectory_seeds(n: int, seed: int = 0, trajectory_set: str = "test") -> list[int]:
    """n seeds of the validation or test trajectory set, block `seed` of them."""
    if trajectory_set not in ("validation", "test"):
        raise ValueError(f"trajectory set must be 'test' or 'validation'; got {trajectory_set!r}")
    lo, hi = TRAJECTORY_SEED_SETS[trajectory_set]
    check_int("trajectories", n, low=1, high=hi - lo)
    if (seed + 1) * n > hi - lo:
        raise ValueError(f"seed {seed} with {n} trajectories leaves the {trajectory_set} set of {hi - lo}")
    return [lo + seed * n + i for i in range(n)]


__all__ = ["MAX_REDRAWS", "TRAJECTORY_SEED_SETS", "TrajectoryDistribution", "held_out_trajectory_seeds",
           "trajectory_seed"]
