"""Scoring, beside training and importing no trainer: the scoreboard (controllers side by side
on the same held-out plants, paired confidence intervals), `cspr evaluate` and `cspr compare`,
`cspr robustness`, `cspr tune` (classical gains on training plants) and the videos. Agents are
read through cspr_gym.training.agents, which loads a folder without the learning loop."""
