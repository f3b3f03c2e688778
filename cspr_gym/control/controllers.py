"""Every controller that needs no reinforcement learning, by name: the CLI's choices, `cspr
tune`'s grids (each class's tuning_grid), the env's base controllers, the scoreboard's columns
and the plots' colours follow from CONTROLLERS. Adding a controller is its class and one line
here (tests/test_controller_contract.py adds a dummy one in-process)."""

from __future__ import annotations

from cspr_gym.control.classical import ControlContext, RepetitiveControl, TaskSpacePI
from cspr_gym.control.ilc import IterativeLearningControl

CONTROLLERS = {cls.name: cls for cls in (TaskSpacePI, RepetitiveControl, IterativeLearningControl)}
FEEDFORWARD = "feedforward"  # the analytic baseline alone: no controller, the env's default base


def base_controllers() -> tuple[str, ...]:
    """What an env's base_controller may be: the baseline alone or any entry of CONTROLLERS (read
    when asked, so a controller registered in-process is one too)."""
    return (FEEDFORWARD, *CONTROLLERS)

# Gains chosen by `cspr tune CONTROLLER TRAJECTORY` on training plants only (never validation or
# test plants); the command prints every candidate it tried. Trajectories not listed use the
# class defaults. The ILC's gains are those its table was learned with (cspr_gym.control.ilc).
TUNED_GAINS = {
    ("task_pi", "ellipse"): {"kp": 0.2, "ki": 6.0, "tension_floor_N": 0.05},  # docs/tuning/task_pi_ellipse.txt
    ("task_pi", "combined"): {"kp": 0.3, "ki": 5.0, "tension_floor_N": None},  # docs/tuning/task_pi_combined.txt
    ("repetitive", "ellipse"): {"kp": 0.2, "ki": 6.0, "tension_floor_N": 0.05, "gain": 0.1, "lead_steps": 3,
                                "forget": 1.0},  # docs/tuning/repetitive_ellipse.txt
    ("repetitive", "combined"): {"kp": 0.3, "ki": 5.0, "tension_floor_N": None, "gain": 0.2, "lead_steps": 5,
                                 "forget": 0.95},  # docs/tuning/repetitive_combined.txt
}


def default_gains(name: str, trajectory: str) -> dict:
    """The tuned gains of controller `name` for a trajectory family ({} where none were tuned)."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose one of {sorted(CONTROLLERS)}")
    return dict(TUNED_GAINS.get((name, trajectory), {}))


def make_controller(name: str, context: ControlContext, **gains):
    """A controller by name (a key of CONTROLLERS) with its gain keywords (its class's gain_names)."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose one of {sorted(CONTROLLERS)}")
    cls = CONTROLLERS[name]
    unknown = sorted(set(gains) - set(cls.gain_names))
    if unknown:
        raise ValueError(f"unknown gain(s) {unknown} for controller {name!r}; allowed: {sorted(cls.gain_names)}")
    return cls(context, **gains)


def unavailable(name: str, env) -> str | None:
    """Why controller `name` cannot run on `env` (None: it can). A controller with an
    `unavailable(env)` method says so itself (the ILC: no table for this env's setting)."""
    check = getattr(CONTROLLERS[name], "unavailable", None)
    return None if check is None else check(env)
