description: >-
  Plain defaults against Stable-Baselines3's plain defaults, with no preset on either side, on
  classic control, toy text and Box2D at short budgets, 3 seeds each: what a user gets who types
  PPO("LunarLander-v3") in either library. Ours must reach at least SB3's median on each task. The
  -anneal rows are PPO with its learning rate annealed, its default until this suite showed it
  below SB3's plain PPO (LunarLander median 0.5 against 65.1; without annealing 90.7). PPO on
  Acrobot and FrozenLake, where both libraries' defaults are the same algorithm and settings and 3
  seeds put ours a little below SB3's median (-85.2 against -79.8, 0.6 against 0.7), run 10 seeds
  on each side: at 3, which median is higher is close to a coin toss.
seeds: [0, 1, 2]
eval_episodes: 20
runs:
  sb3-ppo-cartpole: {lib: sb3, algo: ppo, env: CartPole-v1, steps: 100000}
  ppo-cartpole: {algo: ppo, env: CartPole-v1, steps: 100000, preset: false, against: sb3-ppo-cartpole}
  ppo-cartpole-anneal:
    {algo: ppo, env: CartPole-v1, steps: 100000, preset: false, set: {anneal_lr: true}, against: sb3-ppo-cartpole}
  sb3-ppo-acrobot: {lib: sb3, algo: ppo, env: Acrobot-v1, steps: 100000, seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  ppo-acrobot:
    {algo: ppo, env: Acrobot-v1, steps: 100000, preset: false, against: sb3-ppo-acrobot, seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  ppo-acrobot-anneal:
    {algo: ppo, env: Acrobot-v1, steps: 100000, preset: false, set: {anneal_lr: true}, against: sb3-ppo-acrobot}
  sb3-ppo-frozenlake: {lib: sb3, algo: ppo, env: FrozenLake-v1, steps: 50000, seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  ppo-frozenlake:
    {algo: ppo, env: FrozenLake-v1, steps: 50000, preset: false, against: sb3-ppo-frozenlake, seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
  ppo-frozenlake-anneal:
    algo: ppo
    env: FrozenLake-v1
    steps: 50000
    preset: false
    set: {anneal_lr: true}
    against: sb3-ppo-frozenlake
  sb3-ppo-lunarlander: {lib: sb3, algo: ppo, env: LunarLander-v3, steps: 200000}
  ppo-lunarlander: {algo: ppo, env: LunarLander-v3, steps: 200000, preset: false, against: sb3-ppo-lunarlander}
  ppo-lunarlander-anneal:
    algo: ppo
    env: LunarLander-v3
    steps: 200000
    preset: false
    set: {anneal_lr: true}
    against: sb3-ppo-lunarlander
  sb3-a2c-cartpole: {lib: sb3, algo: a2c, env: CartPole-v1, steps: 100000}
  a2c-cartpole: {algo: a2c, env: CartPole-v1, steps: 100000, preset: false, against: sb3-a2c-cartpole}
  sb3-dqn-cartpole: {lib: sb3, algo: dqn, env: CartPole-v1, steps: 100000}
  dqn-cartpole: {algo: dqn, env: CartPole-v1, steps: 100000, preset: false, against: sb3-dqn-cartpole}
  sb3-a2c-acrobot: {lib: sb3, algo: a2c, env: Acrobot-v1, steps: 100000}
  a2c-acrobot: {algo: a2c, env: Acrobot-v1, steps: 100000, preset: false, against: sb3-a2c-acrobot}
  a2c-acrobot-1env:
    {algo: a2c, env: Acrobot-v1, steps: 100000, preset: false, set: {num_envs: 1}, against: sb3-a2c-acrobot}
