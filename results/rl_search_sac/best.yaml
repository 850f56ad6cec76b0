# scripts/rl_search.py: trial 1 of 6, best validation 0.6007 at 48000 env steps (23000 gradient updates in the run); chosen on the validation split only.
# python scripts/rl_search.py --algo sac --trials 6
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
