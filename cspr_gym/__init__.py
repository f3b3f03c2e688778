"""cspr_gym: a learning environment for 6-DOF cable-suspended parallel robots.

The analytic core (cspr_gym.core) imports numpy and numba only, so `import cspr_gym.core` loads
no MuJoCo, Gymnasium or torch. The Gymnasium ids (one per trajectory family, cspr_gym/<env_name>-v0, and
cspr_gym/Tracking-v0) are registered as soon as both cspr_gym
and gymnasium are imported, in either order: at once if gymnasium is loaded already, otherwise
right after gymnasium's own import (so `import cspr_gym` then `gym.make(...)` works, as do
`gym.make("cspr_gym:cspr_gym/Ellipse-v0")` and RL Zoo's `--gym-packages cspr_gym`).
"""

import importlib.abc
import importlib.util
import sys

__version__ = "0.1.0"

GENERAL_ENV_ID = "cspr_gym/Tracking-v0"
ENTRY_POINT = "cspr_gym.envs.tracking:CsprTrackingEnv"
VECTOR_ENTRY_POINT = "cspr_gym.envs.vector:CsprVectorEnv"
# Later versions of an id: the same family with a default that changes results moved (the -v0
# id keeps its defaults and reproduces the old tables). Combined-v1: the corrections' bound
# measured, 20 mm in place of 10 (docs/ilc.md, "Authority").
ENV_VERSIONS = {"cspr_gym/Combined-v1": ("combined", {"action_scale_mm": 20.0})}


def __getattr__(name: str):
    """ENV_IDS, {"cspr_gym/<env_name>-v0": family}: made from the family registry when first read,
    so `import cspr_gym` stays light."""
    if name == "ENV_IDS":
        from cspr_gym.core.trajectories import env_ids

        return env_ids()
    raise AttributeError(f"module 'cspr_gym' has no attribute {name!r}")


def env_id(name: str) -> str:
    """A registered id from a trajectory name (ellipse, combined, ...) or an id itself."""
    ids = __getattr__("ENV_IDS")
    by_family = {traj: i for i, traj in ids.items()}
    if name in by_family:
        return by_family[name]
    if name in ids or name in ENV_VERSIONS or name == GENERAL_ENV_ID:
        return name
    raise ValueError(f"NAME must be a trajectory ({', '.join(by_family)}) or an env id "
                     f"({', '.join([*ids, *ENV_VERSIONS, GENERAL_ENV_ID])}); got {name!r}")


def register_envs() -> None:
    """Register one id per trajectory family and the general Tracking-v0 with Gymnasium (again is harmless)."""
    from gymnasium.envs.registration import register, registry

    for env_id, trajectory in __getattr__("ENV_IDS").items():
        if env_id not in registry:
            register(id=env_id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT,
                     kwargs={"trajectory": trajectory}, max_episode_steps=None)
    for env_id, (trajectory, defaults) in ENV_VERSIONS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT,
                     kwargs={"trajectory": trajectory, **defaults}, max_episode_steps=None)
    if GENERAL_ENV_ID not in registry:
        register(id=GENERAL_ENV_ID, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT)


class _RegisterAfterGymnasium(importlib.abc.MetaPathFinder):
    """Finds nothing itself: when gymnasium is first imported, registers the ids after it loads."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            load = spec.loader.exec_module

            def exec_module(module):
                load(module)
                register_envs()

            spec.loader.exec_module = exec_module
        return spec


if "gymnasium" in sys.modules:
    register_envs()
elif not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterGymnasium())
