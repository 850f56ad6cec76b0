# SAC for the RL-friendly variants, RL-Baselines3-Zoo style (see ppo.yaml). Read by scripts/rl_baselines.py.
# The budget in gradient updates: n_timesteps / train_freq * gradient_steps after learning_starts
# (baselines.rl.train records them per evaluation as gradient_updates).
ShakerForceRL-v1: &sac
  n_envs: 1
  n_timesteps: 48000        # env steps; (48000 - 2000) / 4 * 2 = 23 000 gradient updates, as many as the
                            # earlier 24 k-step run (train_freq 1, gradient_steps 1: ~50 steps/s here, CPU-
                            # bound by the updates) had, for twice the env steps
  patience: 8
  policy: MlpPolicy
  normalize: true
  normalize_reward: false
  learning_rate: 3.0e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 2000
  tau: 0.005
  gamma: 0.98
  train_freq: 4             # env steps between updates
  gradient_steps: 2         # gradient updates per train_freq
  ent_coef: auto
  use_sde: false
  policy_kwargs:
    net_arch: [64, 64]
ShakerForceBouncing-v1: *sac
ShakerForceWalking-v1: *sac
ShakerForceRandomLow-v1: *sac
ShakerForceRandomHigh-v1: *sac
