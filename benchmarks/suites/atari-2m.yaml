description: >-
  The notes' Atari table at a short budget: A2C and PPO on Pong, Breakout and SpaceInvaders
  (ALE/-v5: sticky actions 0.25, full action sets as the games define them) at 2M emulator frames
  (500k agent steps), the presets (PPO: CleanRL's ppo_atari; A2C: rl-zoo's 16 envs x 5 steps,
  RMSprop 7e-4), 3 seeds. Each is scored as rl-zoo and the TRPO paper report, by the mean of the
  last 100 training games (score train); eval.json keeps 10 greedy games as well. The references
  are rl-zoo's at 40M frames on NoFrameskip-v4 (no sticky actions), 20 times this budget, so they
  are where the curves head, not a target at 2M frames. Random play: Pong -20.4, Breakout 1.2,
  SpaceInvaders 179. Each run takes ~30-45 minutes on one core.
seeds: [0, 1, 2]
eval_episodes: 10
runs:
  a2c-pong: {algo: a2c, env: ALE/Pong-v5, steps: 500000, score: train, reference: {score: 17.3, source: "rl-zoo A2C at 40M frames, NoFrameskip-v4"}, set: {checkpoint_every: 50000, torch_threads: 1}}
  ppo-pong: {algo: ppo, env: ALE/Pong-v5, steps: 500000, score: train, reference: {score: 21.0, source: "rl-zoo PPO at 40M frames, NoFrameskip-v4"}, set: {checkpoint_every: 50000, torch_threads: 1}, against: a2c-pong}
  a2c-breakout: {algo: a2c, env: ALE/Breakout-v5, steps: 500000, score: train, reference: {score: 279.8, source: "rl-zoo A2C at 40M frames, NoFrameskip-v4"}, set: {checkpoint_every: 50000, torch_threads: 1}}
  ppo-breakout: {algo: ppo, env: ALE/Breakout-v5, steps: 500000, score: train, reference: {score: 398.0, source: "rl-zoo PPO at 40M frames, NoFrameskip-v4"}, set: {checkpoint_every: 50000, torch_threads: 1}, against: a2c-breakout}
  a2c-spaceinvaders: {algo: a2c, env: ALE/SpaceInvaders-v5, steps: 500000, score: train, reference: {score: 627.2, source: "rl-zoo A2C at 40M frames, NoFrameskip-v4"}, set: {checkpoint_every: 50000, torch_threads: 1}}
  ppo-spaceinvaders: {algo: ppo, env: ALE/SpaceInvaders-v5, steps: 500000, score: train, reference: {score: 960.3, source: "rl-zoo PPO at 40M frames, NoFrameskip-v4"}, set: {checkpoint_every: 50000, torch_threads: 1}, against: a2c-spaceinvaders}
