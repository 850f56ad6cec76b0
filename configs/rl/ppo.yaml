# PPO for the RL-friendly variants, RL-Baselines3-Zoo style (one entry per env id; keys are the
# zoo's: n_envs, n_timesteps, policy, normalize and the SB3 constructor's arguments). Unlike the zoo,
# policy_kwargs is a YAML mapping, not a Python string. Read by scripts/rl_baselines.py.
# Every selection is made on the validation split (baselines.rl.train keeps the best checkpoint by its
# validation score; patience stops after that many evaluations without a new best); never on test.
ShakerForceRL-v1: &ppo
  n_envs: 8
  n_timesteps: 327680       # 160 rollouts of 2048 steps; the constant-rate run of 164 k steps peaked at
                            # 82 k and fell (results/rl_baselines.json): hence the decay, the KL target
                            # and the best validation checkpoint
  patience: 8               # validation evaluations without a new best before stopping
  policy: MlpPolicy
  normalize: true          # VecNormalize on observations (the force windows are small in 400 N units)
  normalize_reward: false  # the relative reward is already O(1) per step
  n_steps: 256
  batch_size: 256
  gamma: 0.98              # a 10 ms step: 0.98 sees about 0.5 s, the observation's horizon
  gae_lambda: 0.95
  n_epochs: 10
  learning_rate: lin_3.0e-4  # decays linearly to 0 over n_timesteps (zoo syntax)
  target_kl: 0.02           # stops a rollout's epochs once the KL to the old policy passes 1.5 x this
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -1.0
    ortho_init: true
    net_arch: {pi: [64, 64], vf: [64, 64]}
ShakerForceBouncing-v1: *ppo
ShakerForceWalking-v1: *ppo
ShakerForceRandomLow-v1: *ppo
ShakerForceRandomHigh-v1: *ppo
