# Tuned PPO presets, by environment id: applied on top of PPOConfig's defaults.
CartPole-v1:
  num_envs: 8
  num_steps: 32
  batch_size: 256
  epochs: 20
  gamma: 0.98
  gae_lambda: 0.8
  learning_rate: 1.0e-3
  anneal_clip: true
  total_steps: 100000
