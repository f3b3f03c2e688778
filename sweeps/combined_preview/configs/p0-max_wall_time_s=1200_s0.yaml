# made by cspr sweep from docs/levers/combined_preview.yaml (grid point p0-max_wall_time_s=1200: {"cspr.max_wall_time_s": 1200}; seed 0)
cspr_gym/Combined-v0:
  n_timesteps: 2000000
  policy: MlpPolicy
  n_envs: 4
  normalize: dict(norm_obs=True, norm_reward=False)
  policy_kwargs: dict(log_std_init=-1.5, net_arch=dict(pi=[128, 128], vf=[128, 128]))
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 0.0003
  clip_range: 0.2
  ent_coef: 0.0
  env_kwargs:
    periods: 3
    w_slack: 5.0
    base_controller: task_pi
    position_scale_mm: 15.0
    orientation_scale_deg: 3.0
    preview_steps:
    - 5
    - 15
    - 40
cspr:
  vec_env: dummy
  seed: 0
  eval_freq: 40000
  eval_episodes: 4
  checkpoint_freq: 50000
  torch_threads: 1
  max_wall_time_s: 1200
