# Issue 30, a lever of the residual PPO on the ILC base (Ellipse-v0), residual_scale=0.3 (the residual's own bound,
# a fraction of action_scale_mm), position_scale_mm=3.0 (the reward's width);
# 600 s of wall time, two runs sharing the machine. The recipe of configs/combined.yaml otherwise.
# `cspr train docs/levers/ilc_base/ellipse_rs03_ps3.yaml --seed SEED --out runs/ilc30_ellipse_rs03_ps3_sSEED`
cspr_gym/Ellipse-v0:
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
    w_slack: 5.0
    base_controller: ilc
    residual_scale: 0.3
    position_scale_mm: 3.0
cspr:
  vec_env: dummy
  seed: 0
  eval_freq: 40000
  eval_episodes: 4
  checkpoint_freq: 50000
  torch_threads: 1
  max_wall_time_s: 600
