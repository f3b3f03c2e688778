"""cspr_gym: a learning environment for 6-DOF cable-suspended parallel robots.

The analytic core (cspr_gym.core) imports numpy and numba only. Importing the package
registers the Gymnasium ids below; the environments themselves load on gymnasium.make.
"""

from gymnasium.envs.registration import register

__version__ = "0.1.0"

ENV_IDS = {
    "cspr_gym/NaturalTranslation-v0": "natural-translation",
    "cspr_gym/NaturalCombined-v0": "natural-combined",
    "cspr_gym/Ellipse-v0": "ellipse",
    "cspr_gym/Combined-v0": "combined",
}
GENERAL_ENV_ID = "cspr_gym/Tracking-v0"

for _id, _traj in ENV_IDS.items():
    register(id=_id, entry_point="cspr_gym.envs.tracking:CsprTrackingEnv", kwargs={"trajectory": _traj},
             max_episode_steps=None)
register(id=GENERAL_ENV_ID, entry_point="cspr_gym.envs.tracking:CsprTrackingEnv")
