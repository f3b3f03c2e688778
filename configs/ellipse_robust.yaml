# Robust training where `cspr robustness` showed a weakness: the ellipse agent's margin over the best
# classical controller shrinks to 0.85x with twice the winding error (docs/robustness.md). Fine-tunes
# the shipped agent for 15 minutes on plants whose winding scale is drawn from 0.5-3% instead of 0.5-1.5%.
cspr_gym/Ellipse-v0:
  n_timesteps: 2000000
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
    w_slack: 5.0
    base_controller: repetitive
    randomization:
      winding_scale: [0.005, 0.03]
cspr:
  vec_env: dummy
  seed: 0
  eval_freq: 40000
  eval_episodes: 4
  checkpoint_freq: 50000
  torch_threads: 1
  init_from: agents/ellipse
  max_wall_time_s: 900
