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
class Field:
    """One plant parameter: its name, default, the range it is allowed (so no plant makes the
    simulation overflow), whether it is one value per cable, and what it means. A PlantConfig
    field, its check and its docstring line are made from it."""

    name: str
    default: float | tuple
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    per_cable: bool = True
    meaning: str = ""

    @property
    def allowed(self) -> str:
        """The allowed range as an interval, e.g. (0, 100000]."""
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        return f"{'(' if self.low_open else '['}{lo}, {hi}{')' if self.high is None else ']'}"

    def value(self) -> float | tuple:
        """The default as PlantConfig stores it (six numbers for a per-cable field)."""
        if self.per_cable and np.ndim(self.default) == 0:
            return (float(self.default),) * 6
        return self.default

    def check(self, value):
        """value, checked against the allowed range (six numbers for a per-cable field), as stored."""
        if self.per_cable:
            return _six(self.name, value, low=self.low, high=self.high, low_open=self.low_open)
        return float(check_range(self.name, value, low=self.low, high=self.high, low_open=self.low_open))


@dataclass(frozen=True)
class ErrorSource:
    """One way the realistic plant differs from the paper's ideal model, switched by a flag.

    name: the switch, a bool field of PlantConfig, an env keyword and an error-budget condition
    of its own; fields: the PlantConfig fields it owns (Field: default, allowed range, meaning);
    ranges: the uniform per-cable randomisation range of each randomised field; kernel: what
    the drive loop reads from it (CablePlant.set_config writes it, plant/drive_loop.py uses
    it); meaning: one line, and off: what the plant does with the source off.
    """

    name: str
    fields: tuple[Field, ...]
    ranges: dict[str, tuple[float, float]]
    kernel: str
    meaning: str
    off: str = ""

    @property
    def names(self) -> tuple[str, ...]:
        """The names of its fields."""
        return tuple(f.name for f in self.fields)


# The error sources, in the order of their flags. A new source: docs/plant.md's recipe.
ERROR_SOURCES: tuple[ErrorSource, ...] = (
    ErrorSource(
        "elasticity",
        (Field("EA", 500.0, 0.0, 1e5, low_open=True, meaning="axial stiffness over the free length [N]"),
         Field("EA_damping", 1.0, 0.0, 100.0, meaning="damping on the stretch rate, over the free length [N s]"),
         Field("EA_rigid", 2.0e4, 0.0, 1e5, low_open=True, per_cable=False,
               meaning="the stiffness with elasticity off [N]"),
         Field("EA_rigid_damping", 5.0, 0.0, 100.0, per_cable=False, meaning="its damping [N s]")),
        {"EA": (350.0, 650.0), "EA_damping": (0.5, 1.5)},
        "P_EA, P_DAMP (EA_rigid, EA_rigid_damping when off), I_ELASTIC",
        "cables stretch under tension (axial stiffness EA, damping), no force when slack",
        "stiff cables (EA_rigid)"),
    ErrorSource(
        "pulleys",
        (Field("pulley_radius", 0.015, 0.0, 0.1, meaning="radius of the swivel pulley at B_j [m]"),),
        {"pulley_radius": (0.012, 0.018)},
        "I_PULLEYS, I_MOCAP (swivel pulleys posed each step); the model is built with the pulleys",
        "each cable wraps a swivel pulley at its exit point instead of a point eyelet",
        "point eyelets"),
    ErrorSource(
        "spools",
        (Field("drum_inertia", 1.0e-5, 0.0, 1e-3, low_open=True,
               meaning="the drum's inertia, in place of the nominal DRUM_INERTIA_NOMINAL [kg m^2]"),
         Field("drum_friction", 1.0e-4, 0.0, 0.1, meaning="viscous drum friction [N m s]"),
         Field("torque_limit", 0.05, 0.0, 1.0, low_open=True, meaning="the motor's torque limit [N m]"),
         Field("winding_scale", 0.01, -0.2, 0.2,
               meaning="the effective radius is drum_radius (1 + winding_scale), which the encoder does not see"),
         Field("winding_amplitude", 0.5e-3, 0.0, 5e-3,
               meaning="plus a periodic winding error of this amplitude [m of cable per revolution]"),
         Field("winding_phase", (0.0, 1.0, 2.0, 3.0, 4.0, 5.0), -100.0, 100.0, meaning="and phase [rad]")),
        {"drum_inertia": (0.8e-5, 1.2e-5), "drum_friction": (0.5e-4, 1.5e-4), "torque_limit": (0.04, 0.06),
         "winding_scale": (0.005, 0.015), "winding_amplitude": (0.3e-3, 0.7e-3),
         "winding_phase": (0.0, 2 * math.pi)},
        "drum masses and damping of the model, P_WSCALE, P_WAMP, P_WPHASE, P_TLIM, I_SPOOLS",
        "drums with unmodelled inertia, friction, a torque limit and a winding error the encoder misses",
        "nominal inertia, no friction, no torque limit, no winding error"),
)
# the fields no source owns: every realistic plant has them
COMMON_FIELDS: tuple[Field, ...] = (
    Field("drum_radius", 0.015, 0.0, 0.1, low_open=True, per_cable=False,
          meaning="each cable's drum, commanded with torque = drum_radius x command [m]"),)
SOURCE_NAMES = tuple(src.name for src in ERROR_SOURCES)



def condition_sources(sources: tuple[ErrorSource, ...] = ERROR_SOURCES) -> dict[str, frozenset | None]:
    """The error-budget conditions of these sources: None is the ideal plant, else the realistic
    plant with these sources on: none of them, each alone, all of them."""
    names = [src.name for src in sources]
    return {"ideal": None, "sources_off": frozenset(), **{n: frozenset({n}) for n in names}, "all": frozenset(names)}


def ranges_of(sources: tuple[ErrorSource, ...] = ERROR_SOURCES) -> dict[str, tuple[float, float]]:
    """(low, high) of a uniform draw per cable, every source's ranges in source order."""
    return {name: rng for src in sources for name, rng in src.ranges.items()}


CONDITION_SOURCES = condition_sources()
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


_PLANT_DOC = """fidelity "ideal": the paper's model (massless inextensible cables, point eyelets, ideal
tension sources). fidelity "realistic": each cable is wound by a drum whose motor is commanded
by the controller and whose encoder the controller reads, with switchable error sources. Each
field, its default and its allowed range come from ERROR_SOURCES and COMMON_FIELDS (checked
here, so no plant, nor a randomisation range whose ends must be valid plants, makes the
simulation overflow):
"""


def plant_config_class(sources: tuple[ErrorSource, ...] = ERROR_SOURCES, common: tuple[Field, ...] = COMMON_FIELDS):
    """The PlantConfig dataclass of these error sources: fidelity, a flag per source, every
    field of `common` and of each source (its default), the seed; __post_init__ checks each
    field by its Field, the docstring lists them. PlantConfig is this class of ERROR_SOURCES."""
    specs = (*common, *(f for src in sources for f in src.fields))
    names = tuple(src.name for src in sources)
    conds = condition_sources(sources)
    ea = next((f.default for f in specs if f.name == "EA"), None)

    def __post_init__(self):
        if self.fidelity not in ("ideal", "realistic"):
            raise ValueError(f"fidelity must be 'ideal' or 'realistic'; got {self.fidelity!r}")
        for name in names:
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False; got {getattr(self, name)!r}")
        for f in specs:
            object.__setattr__(self, f.name, f.check(getattr(self, f.name)))

    def condition(cls, name: str, **overrides):
        """An error-budget condition's plant (CONDITION_SOURCES): ideal; the realistic plant with no
        error source, each source alone, all of them."""
        if name not in conds:
            raise ValueError(f"unknown plant condition {name!r}; choose one of {list(conds)}")
        if conds[name] is None:
            return cls(fidelity="ideal", **dict.fromkeys(names, False), **overrides)
        return cls(fidelity="realistic", **{n: n in conds[name] for n in names}, **overrides)

    def replace(self, **changes):
        """A copy with the given fields changed."""
        return dataclasses.replace(self, **changes)

    def nominal_drum_mass(self) -> float:
        """Reflected mass of the nominal drum [kg], what the controller is told (0 when ideal)."""
        return 0.0 if self.fidelity == "ideal" else DRUM_INERTIA_NOMINAL / self.drum_radius**2

    def nominal_EA(self) -> float:
        """What the controller is told: the design EA, EA's default (rigid when elasticity is off)."""
        if self.fidelity == "ideal":
            return math.inf
        return float(ea) if self.elasticity else self.EA_rigid

    doc = _PLANT_DOC + "".join(
        f"\n{src.name}: {src.meaning}; off: {src.off}.\n" + "".join(
            f"    {f.name} [{f.default if np.ndim(f.default) else f'{f.default:g}'}] in {f.allowed}: {f.meaning}\n"
            for f in src.fields) for src in sources) + "".join(
        f"\n{f.name} [{f.default:g}] in {f.allowed}: {f.meaning}\n" for f in common)
    cls = dataclasses.make_dataclass(
        "PlantConfig",
        [("fidelity", str, field(default="realistic")), *[(n, bool, field(default=True)) for n in names],
         *[(f.name, tuple if f.per_cable else float, field(default=f.value())) for f in specs],
         ("seed", int | None, field(default=None, compare=False))],
        frozen=True,
        namespace={"__post_init__": __post_init__, "condition": classmethod(condition), "replace": replace,
                   "nominal_drum_mass": property(nominal_drum_mass), "nominal_EA": property(nominal_EA),
                   "__doc__": doc, "__module__": __name__})
    return cls


PlantConfig = plant_config_class()


# Randomisation: (low, high) of a uniform draw per cable, every source's ranges in source order
RANDOMIZATION_RANGES: dict[str, tuple[float, float]] = ranges_of()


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
