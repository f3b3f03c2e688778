# One agent for the ellipse family: residual PPO on the repetitive-control base, trained on ellipses
# drawn per episode (semi-axes, orientation, z amplitude; the paper's example inside the ranges), the
# drawn parameters in the observation, realistic randomised plants, at most 30 minutes of wall time.
cspr_gym/Ellipse-v0:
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
    base_controller: repetitive
    trajectory_distribution:
      mu1: [0.6, 1.2]
      mu2: [0.3, 0.8]
      alpha: [0.0, 3.14159]
      mu_zc: [0.0, 0.5]
cspr:
  vec_env: batched
  seed: 0
  eval_freq: 80000
  eval_episodes: 8
  checkpoint_freq: 80000
  torch_threads: 1
  max_wall_time_s: 1740
