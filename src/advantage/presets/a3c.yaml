# Tuned A3C presets, by environment id: applied on top of A3CConfig's defaults.
# CartPole-v1: 2 workers × 1 env, 5-step returns, shared RMSprop at 1e-3 annealed; 100k steps
# (deterministic return 500 in ~35 s on 2 cores).
CartPole-v1:
  num_workers: 2
  num_envs: 1
  num_steps: 5
  learning_rate: 1.0e-3
  total_steps: 100000

# BabyAI (every BabyAI-* level): the notes' setting, Chaplot et al. 2018's A3C with gated
# attention and an LSTM over the fused features (GAE, entropy bonus; the shared RMSprop at their
# 1e-3), on the PPO preset's network (BabyAI 1.1's grid embedding, 32 channels, LSTM 128);
# 2 workers × 8 envs, 20-step returns, advantages normalized (without, a feed-forward policy
# does not move from uniform in 60k steps of GoToRedBallGrey).
"BabyAI-*":
  num_workers: 2
  num_envs: 8
  num_steps: 20
  learning_rate: 1.0e-3
  anneal_lr: false
  gae_lambda: 0.95
  norm_adv: true
  ent_coef: 0.01
  fusion: gated_attention
  grid_channels: 32
  hidden_sizes: [64]
  memory: lstm
  memory_size: 128
  total_steps: 1000000
