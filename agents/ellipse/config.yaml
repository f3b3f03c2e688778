# Stage 2 of agents/ellipse: fine-tune stage 1 (configs/ellipse.yaml, shipped as agents/ellipse_base) with the
# slack penalty doubled and a dense one added as a cable nears slack. Stage 1 then stage 2 reproduce agents/ellipse:
#   cspr train configs/ellipse.yaml --out runs/ellipse_base && cspr ship runs/ellipse_base agents/ellipse_base
#   cspr train configs/ellipse_finetune.yaml --out runs/ellipse && cspr ship runs/ellipse agents/ellipse
# RL Zoo format: `rl_zoo3.train --algo ppo --env cspr_gym/Ellipse-v0 --gym-packages cspr_gym -conf configs/ellipse_finetune.yaml -i agents/ellipse_base/model.zip` (RL Zoo reads cspr: init_from as nothing)
cspr_gym/Ellipse-v0:
  n_timesteps: 1500000
  policy: MlpPolicy
  n_envs: 4
  normalize: "dict(norm_obs=True, norm_reward=False)"
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[128, 128], vf=[128, 128]))"
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 1.0e-4         # a third of stage 1's: stay near its solution
  clip_range: 0.2
  ent_coef: 0.0
  env_kwargs:
    periods: 3
    w_slack: 20.0                 # four times stage 1's
    w_tension_margin: 8.0         # and a dense penalty as the lowest tension falls below 0.2 N
    tension_margin_N: 0.2
cspr:
  vec_env: dummy
  seed: 0
  eval_freq: 40000
  eval_episodes: 4
  checkpoint_freq: 50000
  torch_threads: 1
  init_from: agents/ellipse_base
