# Residual PPO on the ILC base (the task-space PI plus the table learned across trials), extended combined
# motion at the 20 mm bound the ILC needs (Combined-v1), realistic randomised plant. Issue 30: the residual's
# own bound is a fifth of the base's (residual_scale 0.2: 4 mm; at 1 it undoes the table) and the reward is
# narrow where the base's error is (position_scale_mm 4: the ILC leaves 2.5-3 mm). docs/agents.md says how
# it was chosen and docs/levers.md what else was tried.
# RL Zoo format: `rl_zoo3.train --algo ppo --env cspr_gym/Combined-v1 --gym-packages cspr_gym -conf configs/combined_ilc.yaml`
cspr_gym/Combined-v1:
  n_timesteps: 3000000
  policy: MlpPolicy
  n_envs: 4
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  env_kwargs:
    periods: 3
    w_slack: 5.0                  # slack costs more than a step of perfect tracking earns
    base_controller: ilc          # the residual corrects what the ILC leaves
    residual_scale: 0.2           # the residual's own bound: 4 mm of the 20 mm the base may use
    position_scale_mm: 4.0        # the reward's width at the ILC's error
    orientation_scale_deg: 3.0
cspr:
  vec_env: dummy
  seed: 0
  eval_freq: 40000
  eval_episodes: 4
  checkpoint_freq: 50000
  torch_threads: 1
  max_wall_time_s: 1500           # 25 minutes, two runs sharing this 2-core machine
