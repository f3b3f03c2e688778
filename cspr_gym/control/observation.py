"""The tracking env's observation: its layout (one source for the env, its kernel, the classical
controllers that act on the same observation, the ONNX sidecar and the agent loader)."""

from __future__ import annotations

import numpy as np

# (name, size, unit, bound, meaning): the observation space is [-bound, bound] per entry; an
# episode whose observation would leave it terminates ("diverged"), its last observation clipped.
OBSERVATION_LAYOUT = (
    ("position_error", 3, "mm", 1e4, "measured minus reference centre-of-mass position, fixed frame"),
    ("orientation_error", 3, "deg", 360.0, "rotation vector of Q_ref^T Q_measured, platform frame"),
    ("velocity_error", 3, "m/s", 1e3, "measured minus reference velocity, fixed frame"),
    ("angular_velocity_error", 3, "rad/s", 1e4, "measured minus reference angular velocity, platform frame"),
    ("phase", 2, "-", 1.0, "cos and sin of the periodic motion's phase omega t"),
    ("transition", 1, "-", 1.0, "progress of the blend from rest: 0 at rest, 1 on the periodic motion"),
    ("feedforward_tension", 6, "N", 1e3, "analytic feedforward tension of each cable, this step"),
    ("cable_length", 6, "m", 1e2, "cable lengths as the drives measure them (encoders)"),
    ("cable_length_error", 6, "mm", 1e5, "measured cable length minus the baseline's set-point"),
    ("previous_action", 6, "-", 1.0, "the previous action, in [-1, 1]"),
)
OBS_DIM = sum(n for _, n, _, _, _ in OBSERVATION_LAYOUT)
OBS_OFFSET = {name: sum(n for _, n, _, _, _ in OBSERVATION_LAYOUT[:i])
              for i, (name, _, _, _, _) in enumerate(OBSERVATION_LAYOUT)}

def observation_bound(layout) -> np.ndarray:
    """The observation space's bound per entry (float32) for a layout."""
    return np.concatenate([np.full(n, b) for _, n, _, b, _ in layout]).astype(np.float32)


OBS_BOUND = observation_bound(OBSERVATION_LAYOUT)
# appended to the observation when a classical controller is the base (base_controller != "feedforward")
BASE_CORRECTION_ENTRY = ("base_correction", 6, "-", 1.0,
                         "the base controller's correction for this step, in action units (x action_scale_mm)")


def observation_slice(name: str) -> slice:
    """Where a named entry of OBSERVATION_LAYOUT lies in the observation."""
    size = next(n for entry, n, _, _, _ in OBSERVATION_LAYOUT if entry == name)
    return slice(OBS_OFFSET[name], OBS_OFFSET[name] + size)
