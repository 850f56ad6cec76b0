# A fourth PPO trial for ShakerForceRL-v1, chosen from ppo_lowstd.yaml's validation curves
# (results/rl_runs_ppo_lowstd_s*.json): seeds 0, 1 and 4 still climbed at the end of its 328 k-step
# budget (kept at 307 k, 328 k and 328 k), and seeds 2 and 3 were stopped by patience at 225 k after a
# dip at 80-120 k steps while they climbed again. So: twice the budget, and a patience of 8
# evaluations at half the rate (327 k steps without a new best, against 164 k). Everything else is
# ppo_lowstd.yaml's; selected against the other PPO trials on the validation split only.
ShakerForceRL-v1: &ppo_long
  n_envs: 8
  n_timesteps: 655360        # ppo_lowstd.yaml: 327680
  patience: 8                # evaluated every 40 960 steps (rl_seeds.py's row), not 20 480
  policy: MlpPolicy
  normalize: true
  normalize_reward: false
  n_steps: 256
  batch_size: 256
  gamma: 0.98
  gae_lambda: 0.95
  n_epochs: 10
  learning_rate: lin_1.0e-4
  target_kl: 0.02
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -2.0
    ortho_init: true
    net_arch: {pi: [64, 64], vf: [64, 64]}
ShakerForceRL-v2: *ppo_long  # the same trial trained on generator-v2 references (rl_seeds.py's ppo_long_v2 row)
