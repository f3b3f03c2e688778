# Issue 21's lever "an off-policy learner at equal wall time": SAC (stable-baselines3) on the recipe's
# env (configs/combined.yaml: the residual on the task-space PI, the same reward and plants), the replay
# buffer in every checkpoint. SB3's SAC defaults otherwise (tau 0.005, the entropy coefficient learned
# to a target of -6, one per action), two gradient steps per step of the 4 envs (half an update per
# transition), the recipe's discount and a network of the recipe's size.
# RL Zoo format: `rl_zoo3.train --algo sac --env cspr_gym/Combined-v0 --gym-packages cspr_gym -conf docs/levers/combined_sac.yaml`
cspr_gym/Combined-v0:
  n_timesteps: 2000000
  policy: MlpPolicy
  n_envs: 4
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(net_arch=[128, 128])"
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  gamma: 0.98
  learning_rate: 3.0e-4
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
