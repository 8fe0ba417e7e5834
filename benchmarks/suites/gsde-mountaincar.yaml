description: >-
  gSDE for PPO on MountainCarContinuous-v0 (Raffin, Kober & Stulp 2021): advantage's preset
  (rl-baselines3-zoo's tuned setting: gSDE with its σ matrix at log -3.29, one noise matrix per
  8-step rollout, 1 env, 20k steps, observations and rewards normalized), the same preset with
  white Gaussian noise in its place (use_sde off, log σ 0: the preset before gSDE), and SB3's PPO
  at rl-zoo's setting (its VecNormalize, gSDE), 8 seeds each, each scored on the same 20
  deterministic evaluation episodes. A seed that reaches the flag scores about 90; one that does
  not learns to stand still (about 0) or spends fuel without reaching it (below 0).
seeds: [0, 1, 2, 3, 4, 5, 6, 7]
eval_episodes: 20
runs:
  ppo-gsde:
    algo: ppo
    env: MountainCarContinuous-v0
    reference: {score: "88.3 ± 2.6", source: "rl-zoo's one run, gSDE"}
    against: sb3-ppo-gsde
  ppo-white-noise:
    algo: ppo
    env: MountainCarContinuous-v0
    set: {use_sde: false, log_std_init: 0.0}
    against: ppo-gsde
  sb3-ppo-gsde:
    lib: sb3
    algo: ppo
    env: MountainCarContinuous-v0
    steps: 20000
    set: {normalize: true, n_steps: 8, batch_size: 256, gamma: 0.9999, learning_rate: 7.77e-5, ent_coef: 0.00429, clip_range: 0.1, n_epochs: 10, gae_lambda: 0.9, max_grad_norm: 5, vf_coef: 0.19, use_sde: true, policy_kwargs: {log_std_init: -3.29, ortho_init: false}}
