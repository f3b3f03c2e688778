# Lever tried (not shipped): configs/combined.yaml with 1 epoch a rollout instead of 10 (a two-seed pilot): one pass over each rollout, the fewest PPO can take.
# RL Zoo format: `rl_zoo3.train --algo ppo --env cspr_gym/Combined-v0 --gym-packages cspr_gym -conf docs/levers/combined_epochs1.yaml`
cspr_gym/Combined-v0:
  n_timesteps: 2000000
  policy: MlpPolicy
  n_envs: 4
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
  n_steps: 1024
  batch_size: 256
  n_epochs: 1                     # the lever: 2 epochs (docs/levers/combined_epochs2.yaml, six seeds) ended above 3 epochs
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  env_kwargs:
    periods: 3
    w_slack: 5.0                  # slack costs more than a step of perfect tracking earns
    base_controller: task_pi      # the residual corrects what the task-space PI leaves
    position_scale_mm: 15.0       # the baseline's error here is 10-15 mm RMS: keep the reward's slope there
    orientation_scale_deg: 3.0
cspr:
  vec_env: dummy
  seed: 0
  eval_freq: 40000
  eval_episodes: 4
  checkpoint_freq: 50000
  torch_threads: 1
