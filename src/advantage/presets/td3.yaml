# Tuned TD3 presets, by environment id, on top of TD3Config's defaults (Stable-Baselines3's, the
# paper's, with N(0, 0.1) exploration noise): rl-baselines3-zoo's (hyperparams/td3.yml).
Pendulum-v1:
  total_steps: 20000
  learning_rate: 1.0e-3
# MuJoCo (`pip install -e ".[mujoco]"`): rl-zoo's 1M-step settings
HalfCheetah-v5:
  total_steps: 1000000
  learning_starts: 10000
Hopper-v5:
  total_steps: 1000000
  learning_starts: 10000
Walker2d-v5:
  total_steps: 1000000
  learning_starts: 10000
