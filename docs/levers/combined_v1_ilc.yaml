# A pilot of issue 30: residual PPO on the ILC base (the shipped Combined-v1 table, 20 mm bound), one seed,
# 1,500 s of wall time while a second run shared the machine; otherwise the recipe of configs/combined.yaml.
# `cspr train docs/levers/combined_v1_ilc.yaml --out runs/combined_v1_ilc`
cspr_gym/Combined-v1:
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
    base_controller: ilc          # the residual corrects what the ILC (PI + the table learned across trials) leaves
    position_scale_mm: 15.0       # the baseline's error here is 10-15 mm RMS: keep the reward's slope there
    orientation_scale_deg: 3.0
cspr:
  vec_env: dummy
  seed: 0
  eval_freq: 40000
  eval_episodes: 4
  checkpoint_freq: 50000
  torch_threads: 1
  max_wall_time_s: 1500
