"""preview_steps: the observation previews the reference (pose and feedforward tensions) ahead."""

import gymnasium as gym
import numpy as np
import pytest

import cspr_gym  # noqa: F401
from cspr_gym.control.observation import OBS_DIM, observation_slice
from cspr_gym.training.agents import observation_space_for

SHORT = {"transition_periods": 3, "periods": 1}
AHEAD = [1, 7, 40]


def _rotation_vector_deg(R: np.ndarray) -> np.ndarray:
    """Axis times angle of a rotation matrix, by hand (angle from the trace, axis from the
    skew part), in degrees."""
    angle = np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    skew = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-9:
        return np.degrees(skew / 2.0)
    return np.degrees(angle * skew / (2.0 * np.sin(angle)))


def test_the_preview_is_the_reference_ahead():
    env = gym.make("cspr_gym/Combined-v0", preview_steps=AHEAD, base_controller="task_pi", **SHORT).unwrapped
    names = [n for n, *_ in env.observation_layout]
    assert names[-9:] == [f"preview_{h}_{part}" for h in AHEAD for part in ("position", "rotation",
                                                                              "feedforward_tension")]
    assert env.observation_space.shape == (OBS_DIM + 6 + 12 * len(AHEAD),)
    rng = np.random.default_rng(3)
    obs, _ = env.reset(seed=0)
    seen = [obs]
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-0.02, 0.02, 6))
        seen.append(obs)
        done = terminated or truncated
    n = env.n_steps
    assert len(seen) == n + 1
    ref = env.reference.sample(np.arange(n + 1) * env.dt)  # the trajectory itself, not the env's tables
    ff = observation_slice("feedforward_tension")
    for k in (0, 3, 60, n - 20, n):
        for i, h in enumerate(AHEAD):
            j = min(k + h, n)
            block = seen[k][OBS_DIM + 6 + 12 * i: OBS_DIM + 6 + 12 * (i + 1)]
            np.testing.assert_allclose(block[:3], 1000.0 * (ref.p[j] - ref.p[k]), atol=2e-3)
            np.testing.assert_allclose(block[3:6], _rotation_vector_deg(ref.Q[k].T @ ref.Q[j]), atol=2e-4)
            np.testing.assert_array_equal(block[6:], seen[j][ff])  # the tension the env feeds forward then
    moved = seen[60][OBS_DIM + 6 + 24: OBS_DIM + 6 + 30]
    assert np.abs(moved[:3]).max() > 10.0 and np.abs(moved[3:]).max() > 0.5  # 40 steps: mm and degrees
    plain = gym.make("cspr_gym/Combined-v0", base_controller="task_pi", **SHORT).unwrapped
    o2, _ = plain.reset(seed=0)
    np.testing.assert_array_equal(o2, seen[0][:OBS_DIM + 6])  # the rest is the env's without the option


def test_the_trainer_knows_the_space():
    space, _ = observation_space_for({"env_kwargs": {"preview_steps": [5, 10]}})
    assert space.shape == (OBS_DIM + 24,)
    env = gym.make("cspr_gym/Ellipse-v0", preview_steps=[5, 10])
    assert env.observation_space == space


@pytest.mark.parametrize("value, message", [
    ([0], r"preview_steps entry must be a whole number in \[1, 250\]; got 0"),
    ([5, 251], r"preview_steps entry must be a whole number in \[1, 250\]; got 251"),
    ([10, 5], r"preview_steps must be strictly increasing; got \[10, 5\]"),
    ([5, 5], r"preview_steps must be strictly increasing"),
    ([2.5], r"preview_steps entry must be a whole number in \[1, 250\]; got 2.5"),
    ([], r"preview_steps must be None or a non-empty list of policy-step offsets"),
    (5, r"preview_steps must be None or a non-empty list of policy-step offsets, e.g. \[5, 10, 25\]; got 5"),
    (list(range(1, 18)), r"preview_steps has 17 offsets; at most 16 are allowed"),
])
def test_bad_previews_are_refused_by_name(value, message):
    with pytest.raises(ValueError, match=message):
        gym.make("cspr_gym/Ellipse-v0", preview_steps=value)
