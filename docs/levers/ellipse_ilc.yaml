# A pilot of issue 30: residual PPO on the ILC base (the shipped Ellipse-v0 table), one seed, 25 minutes of wall
# time while a second run shared the machine. The recipe of configs/ellipse.yaml otherwise.
# `cspr train docs/levers/ellipse_ilc.yaml --out runs/ellipse_ilc`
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
    w_slack: 5.0                  # slack costs more than a step of perfect tracking earns
    base_controller: ilc          # the residual corrects what the ILC leaves
cspr:
  vec_env: dummy
  seed: 0
  eval_freq: 40000
  eval_episodes: 4
  checkpoint_freq: 50000
  torch_threads: 1
  max_wall_time_s: 1500
