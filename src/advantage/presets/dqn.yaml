# Tuned DQN presets, by environment id, on top of DQNConfig's defaults: rl-baselines3-zoo's
# (hyperparams/dqn.yml), so that runs compare one-to-one with Stable-Baselines3.
CartPole-v1:
  total_steps: 50000
  learning_rate: 2.3e-3
  batch_size: 64
  buffer_size: 100000
  learning_starts: 1000
  gamma: 0.99
  target_update_interval: 10
  train_freq: 256
  gradient_steps: 128
  exploration_fraction: 0.16
  epsilon_final: 0.04
  hidden_sizes: [256, 256]
MountainCar-v0:
  total_steps: 120000
  learning_rate: 4.0e-3
  batch_size: 128
  buffer_size: 10000
  learning_starts: 1000
  gamma: 0.98
  target_update_interval: 600
  train_freq: 16
  gradient_steps: 8
  exploration_fraction: 0.2
  epsilon_final: 0.07
  hidden_sizes: [256, 256]
Acrobot-v1:
  total_steps: 100000
  learning_rate: 6.3e-4
  batch_size: 128
  buffer_size: 50000
  learning_starts: 0
  gamma: 0.99
  target_update_interval: 250
  train_freq: 4
  gradient_steps: 4
  exploration_fraction: 0.12
  epsilon_final: 0.1
  hidden_sizes: [256, 256]

# Atari from pixels (every ALE game: ALE/*-v5 with sticky actions, *NoFrameskip-v4 without),
# with the standard preprocessing of advantage.envs.atari (the atari part's fields, AtariPart).
# Nature DQN as rl-baselines3-zoo runs it: replay of 100k transitions (frames stored once:
# 0.7 GiB; 1M would be 7 GiB), learning from 100k steps, Adam 1e-4, target copied every 1k
# steps, a gradient step of 32 every 4 steps, ε from 1 to 0.01 over the first 10%; Nature CNN
# then a linear head; 10M steps (40M frames). Published: Nature DQN Pong 18.9, CleanRL ~20.
"ALE/*": &dqn-atari
  buffer_size: 100000
  learning_starts: 100000
  learning_rate: 1.0e-4
  batch_size: 32
  target_update_interval: 1000
  train_freq: 4
  gradient_steps: 1
  exploration_fraction: 0.1
  epsilon_final: 0.01
  gamma: 0.99
  encoder: nature_cnn
  hidden_sizes: []
  max_grad_norm: 10.0
  torch_threads: 0
  total_steps: 10000000
"*NoFrameskip-v4": *dqn-atari

# LunarLander-v3 (pip install -e ".[box2d]"): rl-baselines3-zoo's tuned settings (its
# gradient_steps -1, one update per collected step, is 4 updates every 4 steps here), 100k steps.
LunarLander-v3:
  learning_rate: 6.3e-4
  batch_size: 128
  buffer_size: 50000
  learning_starts: 0
  gamma: 0.99
  target_update_interval: 250
  train_freq: 4
  gradient_steps: 4
  exploration_fraction: 0.12
  epsilon_final: 0.1
  hidden_sizes: [256, 256]
  total_steps: 100000
