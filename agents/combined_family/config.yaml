# One agent for the combined family: residual PPO on the task-space PI base, trained on combined
# motions drawn per episode (radius, tilt, z amplitude; the paper's example inside the ranges), the
# drawn parameters in the observation, realistic randomised plants, at most 30 minutes of wall time.
cspr_gym/Combined-v0:
  n_timesteps: 3000000
  policy: MlpPolicy
  n_envs: 8
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  env_kwargs:
    periods: 3
    w_slack: 5.0
    base_controller: task_pi
    position_scale_mm: 15.0
    orientation_scale_deg: 3.0
    trajectory_distribution:
      mu: [0.9, 1.3]
      theta0: [0.52, 0.82]
      mu_zs: [0.4, 0.8]
cspr:
  vec_env: batched
  seed: 0
  eval_freq: 80000
  eval_episodes: 8
  checkpoint_freq: 80000
  torch_threads: 1
  max_wall_time_s: 1740
