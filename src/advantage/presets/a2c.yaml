# Tuned A2C presets, by environment id: applied on top of A2CConfig's defaults.
# CartPole-v1: rl-baselines3-zoo's (8 envs, SB3 defaults otherwise), 500k steps.
CartPole-v1:
  num_envs: 8
  total_steps: 500000

# Atari from pixels (every ALE game: ALE/*-v5 with sticky actions, *NoFrameskip-v4 without),
# with the standard preprocessing of advantage.envs.atari (the atari part's fields, AtariPart).
# rl-baselines3-zoo (Mnih et al. 2016's A2C): 16 envs × 5 steps, RMSprop lr 7e-4 (α 0.99,
# ε 1e-5), entropy 0.01, value weight 0.25, Nature CNN shared; 10M steps (40M frames).
"ALE/*": &a2c-atari
  num_envs: 16
  num_steps: 5
  learning_rate: 7.0e-4
  optimizer: rmsprop
  rms_alpha: 0.99
  optim_eps: 1.0e-5
  ent_coef: 0.01
  vf_coef: 0.25
  max_grad_norm: 0.5
  gamma: 0.99
  encoder: nature_cnn
  share_encoder: true
  hidden_sizes: []
  torch_threads: 0
  total_steps: 10000000
"*NoFrameskip-v4": *a2c-atari

# LunarLander-v3 (pip install -e ".[box2d]"): rl-baselines3-zoo's settings (8 envs × 5 steps,
# RMSprop 8.3e-4 annealed, γ 0.995, entropy 1e-5), 200k steps.
LunarLander-v3:
  num_envs: 8
  num_steps: 5
  gamma: 0.995
  learning_rate: 8.3e-4
  anneal_lr: true
  ent_coef: 1.0e-5
  total_steps: 200000
