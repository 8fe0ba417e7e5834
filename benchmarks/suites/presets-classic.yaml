description: >-
  Every short-budget preset of the classic-control and toy-text tasks at its own budget, 3 seeds:
  the headline figure of each preset as the median over seeds with its interval, the published
  figure beside it (rl-baselines3-zoo's benchmark.md, one run, deterministic evaluation).
seeds: [0, 1, 2]
eval_episodes: 20
runs:
  ppo-cartpole:
    algo: ppo
    env: CartPole-v1
    reference: {score: 500, source: "the task's maximum"}
  dqn-cartpole:
    algo: dqn
    env: CartPole-v1
    reference: {score: 500, source: "the task's maximum"}
  trpo-cartpole:
    algo: trpo
    env: CartPole-v1
    reference: {score: 500, source: "the task's maximum"}
  reinforce-cartpole:
    algo: reinforce
    env: CartPole-v1
    reference: {score: 500, source: "the task's maximum"}
  ppo-mountaincarcontinuous:
    algo: ppo
    env: MountainCarContinuous-v0
    reference: {score: "88.3 ± 2.6", source: "rl-zoo, gSDE"}
    note: >-
      the preset explores by gSDE, as rl-zoo's does, since 2100a6a. Before, with white Gaussian
      noise (log σ 0) in its place, it reached the flag on seed 0 only (92.9, -26.2, -72.3 on
      seeds 0-2, in git history). Over 8 seeds it fails on some as SB3's PPO at the same setting
      does (suite gsde-mountaincar).
  sac-pendulum:
    algo: sac
    env: Pendulum-v1
  td3-pendulum:
    algo: td3
    env: Pendulum-v1
  dqn-acrobot:
    algo: dqn
    env: Acrobot-v1
  q-learning-frozenlake:
    algo: q-learning
    env: FrozenLake-v1
