# Tuned tabular Q-learning presets, by environment id, on top of QLearningConfig's defaults.
# Each reaches the return of the exact optimal policy from `advantage solve` (see
# tests/algos/test_q_learning.py and the closing note of the issue for the margins).
FrozenLake-v1:
  total_steps: 300000
  learning_rate: 0.1
  learning_rate_final: 0.01
  epsilon_final: 0.05
  exploration_fraction: 0.6
  gamma: 0.99
Taxi-v4:
  total_steps: 300000
  learning_rate: 0.5
  learning_rate_final: 0.1
  epsilon_final: 0.02
  exploration_fraction: 0.5
  gamma: 0.99
CliffWalking-v1:
  total_steps: 50000
  learning_rate: 0.5
  learning_rate_final: 0.1
  epsilon_final: 0.05
  exploration_fraction: 0.5
  gamma: 0.99
