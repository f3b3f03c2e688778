from cspr_gym.envs.tracking import OBSERVATION_LAYOUT, PLANT_SEED_SETS, CsprTrackingEnv

__all__ = ["CsprTrackingEnv", "OBSERVATION_LAYOUT", "PLANT_SEED_SETS"]
