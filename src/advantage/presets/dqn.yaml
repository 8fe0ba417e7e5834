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
