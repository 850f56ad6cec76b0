# A second PPO trial for ShakerForceRL-v1, chosen from configs/rl/ppo.yaml's validation curves (they peak
# at 61-82 k steps and fall while the rate is still ~0.8 x 3e-4): a third of the learning rate and less
# exploration noise. Same keys as ppo.yaml; selected against it on the validation split only.
ShakerForceRL-v1:
  n_envs: 8
  n_timesteps: 327680
  patience: 8
  policy: MlpPolicy
  normalize: true
  normalize_reward: false
  n_steps: 256
  batch_size: 256
  gamma: 0.98
  gae_lambda: 0.95
  n_epochs: 10
  learning_rate: lin_1.0e-4  # ppo.yaml: lin_3.0e-4
  target_kl: 0.02
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -1.5       # ppo.yaml: -1.0
    ortho_init: true
    net_arch: {pi: [64, 64], vf: [64, 64]}
