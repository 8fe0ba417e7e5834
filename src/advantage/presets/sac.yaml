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
