"""The robustness keywords: `randomization` (ranges moved or scaled) and `action_delay_steps`."""

import gymnasium as gym
import numpy as np
import pytest

import cspr_gym  # noqa: F401
from cspr_gym.plant.config import ERROR_SOURCES, RANDOMIZATION_RANGES, randomization_ranges, randomize

SHORT = {"transition_periods": 3, "periods": 1}


def _plant(**kw):
    env = gym.make("cspr_gym/Ellipse-v0", **SHORT, **kw).unwrapped
    env.reset(seed=3, options={"plant_seed": 17})
    return env


def test_default_randomization_is_todays_bit_for_bit():
    ref = _plant()
    a = np.full(6, 0.3)
    o_ref = ref.step(a)[0]
    for spec in (None, {}, {"EA": list(RANDOMIZATION_RANGES["EA"])}, {"EA": {"scale": 1.0}}):
        env = _plant(randomization=spec)
        assert env.plant.config == ref.plant.config, spec
        np.testing.assert_array_equal(env.step(a)[0], o_ref)
    assert ref.ranges == RANDOMIZATION_RANGES


def test_a_moved_range_changes_that_parameter_alone():
    ref, soft = _plant(), _plant(randomization={"EA": [250, 350], "winding_scale": {"scale": 2}})
    assert all(250 <= x <= 350 for x in soft.plant.config.EA)
    # the same uniform draw, mapped onto the new range: (x - 350) / 300 = (y - 250) / 100
    np.testing.assert_allclose((np.array(ref.plant.config.EA) - 350) / 300,
                               (np.array(soft.plant.config.EA) - 250) / 100, rtol=1e-12)
    np.testing.assert_allclose(soft.plant.config.winding_scale, 2 * np.array(ref.plant.config.winding_scale),
                               rtol=1e-12)
    for name in RANDOMIZATION_RANGES:
        if name not in ("EA", "winding_scale"):
            assert getattr(soft.plant.config, name) == getattr(ref.plant.config, name), name


def test_every_error_source_is_a_flag_a_condition_and_an_env_keyword():
    import dataclasses
    import inspect

    from cspr_gym.envs.keywords import keyword_entries
    from cspr_gym.envs.tracking import CsprTrackingEnv
    from cspr_gym.plant.config import CONDITIONS, PlantConfig, condition_flags

    fields = {f.name: f for f in dataclasses.fields(PlantConfig)}
    signature = inspect.signature(CsprTrackingEnv.__init__).parameters
    documented = {n for names, _, _ in keyword_entries() for n in names}
    for src in ERROR_SOURCES:
        assert fields[src.name].default is True and set(src.names) <= set(fields), src.name
        assert src.name in CONDITIONS and condition_flags(src.name) == {
            s.name: s.name == src.name for s in ERROR_SOURCES}
        assert signature[src.name].default is True and src.name in documented, src.name
    assert condition_flags("all") == {s.name: True for s in ERROR_SOURCES}
    assert condition_flags("ideal") is None
    with pytest.raises(ValueError, match="unknown plant condition 'stretch'; choose one of"):
        condition_flags("stretch")


def test_ranges_follow_the_error_sources():
    owned = [f for src in ERROR_SOURCES for f in src.ranges]
    assert list(RANDOMIZATION_RANGES) == owned
    for src in ERROR_SOURCES:
        assert set(src.ranges) <= set(src.names)
    assert randomize.__defaults__ == (None,)


@pytest.mark.parametrize("spec, words", [
    ({"stiffness": [1, 2]}, ["unknown randomization parameter", "'stiffness'", "EA"]),
    ({"EA": [400, 300]}, ["randomization['EA'] high", "[400, inf)", "300"]),
    ({"EA": [0, 100]}, ["randomization['EA']", "EA must be in (0, 100000]"]),
    ({"EA": [1e300, 1e308]}, ["randomization['EA'] = [1e+300, 1e+308]", "EA must be in (0, 100000]"]),
    ({"drum_friction": {"scale": 1e6}}, ["randomization['drum_friction']", "in [0, 0.1]"]),
    ({"winding_scale": {"scale": 30}}, ["randomization['winding_scale']", "[-0.2, 0.2]", "0.45"]),
    ({"EA": {"factor": 2}}, ["randomization['EA']", "'scale'", "'factor'"]),
    ({"EA": 5}, ["randomization['EA'] must be [low, high] or {'scale': s}", "5"]),
    ({"EA": {"scale": float("nan")}}, ["randomization['EA']['scale'] must be finite"]),
    ([1, 2], ["randomization must be a dict", "[1, 2]"]),
])
def test_bad_randomization_is_refused_by_name(spec, words):
    with pytest.raises(ValueError) as err:
        randomization_ranges(spec)
    for w in words:
        assert w in str(err.value)
    with pytest.raises(ValueError, match="randomization"):
        gym.make("cspr_gym/Ellipse-v0", randomization=spec)


def test_randomization_on_a_fixed_plant_is_refused():
    with pytest.raises(ValueError, match="randomization=.*plant is fixed .randomize False"):
        gym.make("cspr_gym/Ellipse-v0", randomize=False, randomization={"EA": [300, 400]})


def test_delay_delivers_the_correction_chosen_steps_earlier():
    """A delayed env fed a_k moves exactly as an undelayed env fed a_{k-d} (zeros first)."""
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.5, 0.5, (12, 6))
    for d in (1, 2):
        late, now = _plant(action_delay_steps=d), _plant()
        for k in range(12):
            o1 = late.step(actions[k])[0]
            o2 = now.step(actions[k - d] if k >= d else np.zeros(6))[0]
            # the previous-action entries differ (each env reports what it was given); the plant does not
            np.testing.assert_array_equal(late.plant.position, now.plant.position)
            assert o1.shape == o2.shape
    zero = _plant(action_delay_steps=2)
    base = _plant()
    for _ in range(5):
        np.testing.assert_array_equal(zero.step(np.zeros(6))[0], base.step(np.zeros(6))[0])


@pytest.mark.parametrize("value, msg", [(-1, "action_delay_steps must be a whole number in [0, 50]; got -1"),
                                        (51, "in [0, 50]; got 51"), (1.0, "got 1.0"), (True, "got True")])
def test_bad_delay_is_refused(value, msg):
    with pytest.raises(ValueError, match=msg.replace("[", r"\[").replace("]", r"\]")):
        gym.make("cspr_gym/Ellipse-v0", action_delay_steps=value)


def test_an_error_source_added_in_process_makes_its_flag_fields_checks_conditions_and_ranges():
    """docs/plant.md's recipe: an ErrorSource entry (plus its physics and a test). From a dummy
    entry follow the PlantConfig flag and fields with their defaults and checks, its docstring
    lines, its error-budget condition, its randomisation range and the env's keyword."""
    import inspect

    import cspr_gym.envs.tracking as tracking
    from cspr_gym.plant.config import ErrorSource, Field, condition_sources, plant_config_class, ranges_of

    dummy = ErrorSource("backlash", (Field("backlash_m", 1e-4, 0.0, 1e-2, meaning="dead band of each drive [m]"),),
                        {"backlash_m": (0.5e-4, 1.5e-4)}, "P_BACKLASH", "the drives' gears have a dead band",
                        "no dead band")
    sources = (*ERROR_SOURCES, dummy)
    cls = plant_config_class(sources)
    cfg = cls()
    assert cfg.backlash is True and cfg.backlash_m == (1e-4,) * 6 and cfg.EA == (500.0,) * 6
    assert cls(backlash_m=2e-4).backlash_m == (2e-4,) * 6
    with pytest.raises(ValueError, match=r"backlash_m must be in \[0, 0.01\]; got 0.5"):
        cls(backlash_m=0.5)
    assert "backlash_m [0.0001] in [0, 0.01]: dead band of each drive [m]" in cls.__doc__
    assert cls.condition("backlash").backlash and not cls.condition("backlash").spools
    assert condition_sources(sources)["backlash"] == frozenset({"backlash"})
    assert ranges_of(sources)["backlash_m"] == (0.5e-4, 1.5e-4) and list(ranges_of(sources))[:-1] == list(
        RANDOMIZATION_RANGES)  # appended: every existing draw keeps its place
    assert cls(backlash=False) != cfg and cls() == cfg

    def init(self, fidelity="realistic", **source_flags):
        pass

    original = tracking.SOURCE_NAMES
    try:
        tracking.SOURCE_NAMES = (*original, "backlash")
        params = inspect.signature(tracking._with_source_flags(init)).parameters
    finally:
        tracking.SOURCE_NAMES = original
    assert params["backlash"].default is True and params["elasticity"].default is True
