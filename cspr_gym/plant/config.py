"""Plant parameters: fidelity, the error sources (ERROR_SOURCES), their defaults and randomisation ranges.

Defaults are chosen for the paper's small prototype (0.316 kg platform, cables of 1 to 2.5 m,
tensions 0.1 to 1.3 N); models/cspr/README.md gives the rationale of every number.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from cspr_gym.core.errors import check_range

DRUM_INERTIA_NOMINAL = 1.0e-5  # kg m^2

@dataclass(frozen=True)
class ErrorSource:
    """One way the realistic plant differs from the paper's ideal model, switched by a flag.

    name: the switch, a bool field of PlantConfig, an env keyword and an error-budget condition
    of its own; fields: the PlantConfig fields it owns; ranges: the uniform per-cable
    randomisation range of each randomised field; kernel: what the drive loop reads from it
    (CablePlant.set_config writes it, plant/drive_loop.py uses it); meaning: one line.
    """

    name: str
    fields: tuple[str, ...]
    ranges: dict[str, tuple[float, float]]
    kernel: str
    meaning: str


# The error sources, in the order of their flags. A new source: docs/plant.md's recipe.
ERROR_SOURCES: tuple[ErrorSource, ...] = (
    ErrorSource(
        "elasticity", ("EA", "EA_damping"),
        {"EA": (350.0, 650.0), "EA_damping": (0.5, 1.5)},
        "P_EA, P_DAMP (EA_rigid, EA_rigid_damping when off), I_ELASTIC",
        "cables stretch under tension (axial stiffness EA, damping), no force when slack"),
    ErrorSource(
        "pulleys", ("pulley_radius",),
        {"pulley_radius": (0.012, 0.018)},
        "I_PULLEYS, I_MOCAP (swivel pulleys posed each step); the model is built with the pulleys",
        "each cable wraps a swivel pulley at its exit point instead of a point eyelet"),
    ErrorSource(
        "spools", ("drum_inertia", "drum_friction", "torque_limit", "winding_scale", "winding_amplitude",
                   "winding_phase"),
        {"drum_inertia": (0.8e-5, 1.2e-5), "drum_friction": (0.5e-4, 1.5e-4), "torque_limit": (0.04, 0.06),
         "winding_scale": (0.005, 0.015), "winding_amplitude": (0.3e-3, 0.7e-3),
         "winding_phase": (0.0, 2 * math.pi)},
        "drum masses and damping of the model, P_WSCALE, P_WAMP, P_WPHASE, P_TLIM, I_SPOOLS",
        "drums with unmodelled inertia, friction, a torque limit and a winding error the encoder misses"),
)
SOURCE_NAMES = tuple(src.name for src in ERROR_SOURCES)

# the error-budget conditions, from ERROR_SOURCES: None is the ideal plant, else the realistic
# plant with these sources on: none of them, each alone, all of them
CONDITION_SOURCES: dict[str, frozenset | None] = {
    "ideal": None, "sources_off": frozenset(),
    **{name: frozenset({name}) for name in SOURCE_NAMES}, "all": frozenset(SOURCE_NAMES)}
CONDITIONS = tuple(CONDITION_SOURCES)


def condition_flags(condition: str) -> dict[str, bool] | None:
    """The source flags of an error-budget condition ({name: on}), None for the ideal plant."""
    if condition not in CONDITION_SOURCES:
        raise ValueError(f"unknown plant condition {condition!r}; choose one of {list(CONDITIONS)}")
    on = CONDITION_SOURCES[condition]
    return None if on is None else {name: name in on for name in SOURCE_NAMES}


def _six(name, v, low=None, high=None, low_open=False):
    arr = np.broadcast_to(np.asarray(v, dtype=float), (6,)).copy() if np.ndim(v) == 0 else np.asarray(v, float)
    if arr.shape != (6,):
        raise ValueError(f"{name} must be a number or 6 numbers (one per cable); got shape {arr.shape}")
    for x in arr:
        check_range(name, x, low=low, high=high, low_open=low_open)
    return tuple(float(x) for x in arr)


@dataclass(frozen=True)
class PlantConfig:
    """fidelity "ideal": the paper's model (massless inextensible cables, point eyelets, ideal
    tension sources). fidelity "realistic": each cable is wound by a drum of radius drum_radius
    [m] and reflected inertia drum_inertia [kg m^2] whose motor is commanded by the controller
    (torque = drum_radius x command) and whose encoder the controller reads, with three
    switchable error sources:

    elasticity: cables of axial stiffness EA [N] over their free length, damping EA_damping [N s]
        over the free length on the stretch rate, no force when slack. Off: EA_rigid (stiff).
    pulleys: each cable wraps a swivel pulley of radius pulley_radius [m] at B_j. Off: point eyelets.
    spools: the drum's imperfections: inertia drum_inertia instead of the nominal
        DRUM_INERTIA_NOMINAL, viscous drum_friction [N m s], torque limit torque_limit [N m], and a
        winding error: the effective radius is drum_radius (1 + winding_scale) plus a periodic
        term of amplitude winding_amplitude [m of cable per revolution] and phase
        winding_phase [rad], which the encoder does not see. Off: nominal inertia, no friction,
        no torque limit, no winding error.

    Every field has a finite allowed range, checked here, so no plant (nor a randomisation range,
    whose ends must be valid plants) makes the simulation overflow: EA and EA_rigid in (0, 1e5] N,
    the dampings in [0, 100] N s, pulley and drum radius at most 0.1 m, drum_inertia in
    (0, 1e-3] kg m^2, drum_friction in [0, 0.1] N m s, torque_limit in (0, 1] N m, winding_scale
    in [-0.2, 0.2], winding_amplitude in [0, 5e-3] m, winding_phase in [-100, 100] rad.
    """

    fidelity: str = "realistic"
    elasticity: bool = True
    pulleys: bool = True
    spools: bool = True
    EA: tuple = (500.0,) * 6
    EA_damping: tuple = (1.0,) * 6
    EA_rigid: float = 2.0e4
    EA_rigid_damping: float = 5.0
    pulley_radius: tuple = (0.015,) * 6
    drum_radius: float = 0.015
    drum_inertia: tuple = (1.0e-5,) * 6
    drum_friction: tuple = (1.0e-4,) * 6
    torque_limit: tuple = (0.05,) * 6
    winding_scale: tuple = (0.01,) * 6
    winding_amplitude: tuple = (0.5e-3,) * 6
    winding_phase: tuple = (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
    seed: int | None = field(default=None, compare=False)

    def __post_init__(self):
        if self.fidelity not in ("ideal", "realistic"):
            raise ValueError(f"fidelity must be 'ideal' or 'realistic'; got {self.fidelity!r}")
        for name in SOURCE_NAMES:
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False; got {getattr(self, name)!r}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("EA", _six("EA", self.EA, low=0.0, high=1e5, low_open=True))
        set_("EA_damping", _six("EA_damping", self.EA_damping, low=0.0, high=100.0))
        set_("pulley_radius", _six("pulley_radius", self.pulley_radius, low=0.0, high=0.1))
        set_("drum_inertia", _six("drum_inertia", self.drum_inertia, low=0.0, high=1e-3, low_open=True))
        set_("drum_friction", _six("drum_friction", self.drum_friction, low=0.0, high=0.1))
        set_("torque_limit", _six("torque_limit", self.torque_limit, low=0.0, high=1.0, low_open=True))
        set_("winding_scale", _six("winding_scale", self.winding_scale, low=-0.2, high=0.2))
        set_("winding_amplitude", _six("winding_amplitude", self.winding_amplitude, low=0.0, high=0.005))
        set_("winding_phase", _six("winding_phase", self.winding_phase, low=-100.0, high=100.0))
        check_range("EA_rigid", self.EA_rigid, low=0.0, high=1e5, low_open=True)
        check_range("EA_rigid_damping", self.EA_rigid_damping, low=0.0, high=100.0)
        check_range("drum_radius", self.drum_radius, low=0.0, high=0.1, low_open=True)

    @classmethod
    def condition(cls, name: str, **overrides) -> PlantConfig:
        """An error-budget condition's plant (CONDITION_SOURCES): ideal; the realistic plant with no
        error source, each source alone, all of them."""
        flags = condition_flags(name)
        if flags is None:
            return cls(fidelity="ideal", **dict.fromkeys(SOURCE_NAMES, False), **overrides)
        return cls(fidelity="realistic", **flags, **overrides)

    def replace(self, **changes) -> PlantConfig:
        """A copy with the given fields changed."""
        return dataclasses.replace(self, **changes)

    @property
    def nominal_drum_mass(self) -> float:
        """Reflected mass of the nominal drum [kg], what the controller is told (0 when ideal)."""
        return 0.0 if self.fidelity == "ideal" else DRUM_INERTIA_NOMINAL / self.drum_radius**2

    @property
    def nominal_EA(self) -> float:
        """What the controller is told: the design EA (rigid when elasticity is off)."""
        if self.fidelity == "ideal":
            return math.inf
        return 500.0 if self.elasticity else self.EA_rigid


# Randomisation: (low, high) of a uniform draw per cable, every source's ranges in source order
RANDOMIZATION_RANGES: dict[str, tuple[float, float]] = {
    name: rng for src in ERROR_SOURCES for name, rng in src.ranges.items()}


def randomization_ranges(spec: dict | None = None) -> dict[str, tuple[float, float]]:
    """RANDOMIZATION_RANGES with the entries of `spec` moved or scaled (the env's and the config's
    `randomization` keyword): {"EA": [250, 350]} replaces a range, {"winding_scale": {"scale": 2}}
    multiplies both of its ends. Every range must give valid plants at both ends; None or {}:
    today's ranges, bit for bit."""
    from cspr_gym.core.errors import short_repr

    if spec is None:
        return dict(RANDOMIZATION_RANGES)
    if not isinstance(spec, dict):
        raise ValueError(f"randomization must be a dict {{parameter: [low, high] or {{'scale': s}}}} or None; "
                         f"got {short_repr(spec)}")
    unknown = sorted(set(spec) - set(RANDOMIZATION_RANGES), key=str)
    if unknown:
        raise ValueError(f"unknown randomization parameter(s) {short_repr(unknown)}; allowed: "
                         f"{list(RANDOMIZATION_RANGES)}")
    out = dict(RANDOMIZATION_RANGES)
    for name, value in spec.items():
        where = f"randomization[{name!r}]"
        if isinstance(value, dict):
            if set(value) != {"scale"}:
                raise ValueError(f"{where} as a dict takes the one key 'scale' (both ends multiplied by it); got "
                                 f"{short_repr(value)}")
            scale = check_range(f"{where}['scale']", value["scale"], low=0.0)
            lo, hi = (scale * x for x in RANDOMIZATION_RANGES[name])
        elif isinstance(value, (list, tuple)) and len(value) == 2:
            lo = check_range(f"{where} low", value[0])
            hi = check_range(f"{where} high", value[1], low=lo)
        else:
            raise ValueError(f"{where} must be [low, high] or {{'scale': s}}; got {short_repr(value)}")
        for end in (lo, hi):  # a range is valid where both of its ends make a valid plant
            try:
                PlantConfig(**{name: end})
            except ValueError as err:
                raise ValueError(f"{where} = [{lo:g}, {hi:g}] leaves the allowed values: {err}") from None
        out[name] = (float(lo), float(hi))
    return out


def randomize(base: PlantConfig, seed: int, ranges: dict | None = None) -> PlantConfig:
    """A plant drawn uniformly per cable from RANDOMIZATION_RANGES (entries of `ranges`
    replace them) by a generator seeded with `seed`. winding_scale is positive: wound cable
    makes the effective radius larger than the bare drum's.

    The same seed always gives the same plant; training and evaluation use disjoint seeds.
    Entries of `ranges` change the range of that parameter alone: every other draw stays the
    same (one generator, a fixed order of parameters).
    """
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a whole number >= 0; got {seed!r}")
    ranges = {**RANDOMIZATION_RANGES, **(ranges or {})}
    unknown = set(ranges) - set(RANDOMIZATION_RANGES)
    if unknown:
        raise ValueError(f"unknown randomisation parameter(s) {sorted(unknown)}; "
                         f"allowed: {sorted(RANDOMIZATION_RANGES)}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xC5B2]))
    changes = {}
    for name in RANDOMIZATION_RANGES:  # fixed order: each draw depends on the seed alone
        lo, hi = ranges[name]
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"randomisation range for {name} must be finite with low <= high; got {(lo, hi)}")
        vals = lo + rng.uniform(0.0, 1.0, 6) * (hi - lo)
        changes[name] = tuple(float(v) for v in vals)
    return base.replace(seed=int(seed), **changes)
