# SAC for ShakerForceRL-v1, chosen by scripts/rl_search.py on the validation split only (results/rl_search_sac/:
# 6 Optuna trials, 23 000 gradient updates each, one training seed); the base is configs/rl/sac.yaml.
# Read by scripts/rl_baselines.py --hyperparams sac=configs/rl/sac_tuned.yaml.
ShakerForceRL-v1:
  n_envs: 1
  n_timesteps: 48000
  patience: 8
  policy: MlpPolicy
  normalize: true
  normalize_reward: false
  learning_rate: 0.00068
  buffer_size: 300000
  batch_size: 128
  learning_starts: 2000
  tau: 0.02
  gamma: 0.95
  train_freq: 4
  gradient_steps: 2
  ent_coef: auto
  use_sde: false
  policy_kwargs:
    net_arch:
    - 256
    - 256
