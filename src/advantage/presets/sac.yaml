# Tuned SAC presets, by environment id, on top of SACConfig's defaults (Stable-Baselines3's):
# rl-baselines3-zoo's (hyperparams/sac.yml), so that runs compare one-to-one with SB3.
Pendulum-v1:
  total_steps: 20000
  learning_rate: 1.0e-3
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
# rl-zoo trains Humanoid-v3 for 2M steps; the 1M budget is the others' and the published figure's
# (CleanRL sac_continuous_action, Humanoid-v4, 1M steps: 5742 ± 32, seed 5's model card).
Humanoid-v5:
  total_steps: 1000000
  learning_starts: 10000

# Box2D (pip install -e ".[box2d]"): rl-baselines3-zoo's tuned settings. Figures: benchmarks/README.md.
BipedalWalker-v3:
  learning_rate: 7.3e-4
  buffer_size: 300000
  batch_size: 256
  gamma: 0.98
  tau: 0.02
  train_freq: 64
  gradient_steps: 64
  learning_starts: 10000
  hidden_sizes: [400, 300]
  use_sde: true
  log_std_init: -3.0
  total_steps: 500000
# MountainCarContinuous: rl-zoo's, gSDE included (white noise averages out before the car
# reaches the flag; a noise matrix held for train_freq steps pushes it one way long enough).
MountainCarContinuous-v0:
  learning_rate: 3.0e-4
  buffer_size: 50000
  batch_size: 512
  alpha: 0.1
  train_freq: 32
  gradient_steps: 32
  gamma: 0.9999
  tau: 0.01
  learning_starts: 0
  hidden_sizes: [64, 64]
  use_sde: true
  log_std_init: -3.67
  total_steps: 50000
