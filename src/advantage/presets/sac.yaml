# Tuned SAC presets, by environment id, on top of SACConfig's defaults (Stable-Baselines3's):
# rl-baselines3-zoo's (hyperparams/sac.yml), so that runs compare one-to-one with SB3.
Pendulum-v1:
  total_steps: 20000
  learning_rate: 1.0e-3
MountainCarContinuous-v0:  # rl-zoo's; gSDE left out: a longer warm-up of random actions instead
  total_steps: 50000
  learning_rate: 3.0e-4
  buffer_size: 50000
  batch_size: 512
  learning_starts: 0
  gamma: 0.9999
  tau: 0.01
  train_freq: 32
  gradient_steps: 32
  hidden_sizes: [64, 64]
# MuJoCo (`pip install -e ".[mujoco]"`): rl-zoo's 1M-step settings for the -v3/-v4 tasks
HalfCheetah-v5:
  total_steps: 1000000
  learning_starts: 10000
Hopper-v5:
  total_steps: 1000000
  learning_starts: 10000
Walker2d-v5:
  total_steps: 1000000
  learning_starts: 10000
