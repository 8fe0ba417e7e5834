# Tuned NPG presets, by environment id: applied on top of NPGConfig's defaults.
# CartPole-v1: TRPO's CartPole settings without the line search, δ = 0.005.
CartPole-v1:
  num_envs: 2
  num_steps: 512
  critic_batch_size: 1024
  critic_epochs: 20
  gae_lambda: 0.98
  max_kl: 0.005
  learning_rate: 1.0e-3
  total_steps: 100000
