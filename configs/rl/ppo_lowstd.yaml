# A third PPO trial for ShakerForceRL-v1: ppo_lowlr.yaml (a better validation score than ppo.yaml) with
# still less exploration noise (its validation curves still peak at 61 k steps). Same keys as ppo.yaml;
# selected against the others on the validation split only.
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
    log_std_init: -2.0       # ppo.yaml: -1.0, ppo_lowlr.yaml: -1.5
    ortho_init: true
    net_arch: {pi: [64, 64], vf: [64, 64]}
