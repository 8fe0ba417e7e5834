# Tuned PPO presets, by environment id: applied on top of PPOConfig's defaults.
# CartPole-v1: solves (deterministic return 500) in 50k steps, ~3 s on one CPU core;
# checked on seeds 0-11 (eleven 500.0, one 499.75 over 20 episodes).
CartPole-v1:
  num_envs: 16
  num_steps: 32
  batch_size: 256
  epochs: 10
  gamma: 0.98
  gae_lambda: 0.8
  learning_rate: 2.0e-3
  anneal_clip: true
  total_steps: 50000

# Pendulum-v1: rl-baselines3-zoo's settings without gSDE; deterministic return about −220
# after 200k steps (~20 s), from about −1200 for a random policy.
Pendulum-v1:
  num_envs: 4
  num_steps: 1024
  batch_size: 64
  epochs: 10
  gamma: 0.9
  gae_lambda: 0.95
  learning_rate: 1.0e-3
  total_steps: 200000
