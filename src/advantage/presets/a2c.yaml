# Tuned A2C presets, by environment id: applied on top of A2CConfig's defaults.
# CartPole-v1: rl-baselines3-zoo's (8 envs, SB3 defaults otherwise), 500k steps.
CartPole-v1:
  num_envs: 8
  total_steps: 500000
