# made by cspr sweep from docs/levers/combined_sac.yaml (grid point p0-max_wall_time_s=1200: {"cspr.max_wall_time_s": 1200}; seed 0)
cspr_gym/Combined-v0:
  n_timesteps: 2000000
  policy: MlpPolicy
  n_envs: 4
  normalize: dict(norm_obs=True, norm_reward=False)
  policy_kwargs: dict(net_arch=[128, 128])
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  gamma: 0.98
  learning_rate: 0.0003
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  env_kwargs:
    periods: 3
    w_slack: 5.0
    base_controller: task_pi
    position_scale_mm: 15.0
    orientation_scale_deg: 3.0
cspr:
  algo: sac
  vec_env: dummy
  seed: 0
  eval_freq: 40000
  eval_episodes: 4
  checkpoint_freq: 50000
  torch_threads: 1
  max_wall_time_s: 1200
