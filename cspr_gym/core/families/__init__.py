"""The trajectory families, one file each; `cspr_gym.core.trajectories.FAMILIES` registers them.

Adding a family: docs/trajectories.md, "Adding a trajectory family".
"""
