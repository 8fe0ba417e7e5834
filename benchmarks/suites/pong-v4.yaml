description: >-
  Pong on the published protocol of CleanRL and rl-baselines3-zoo: PongNoFrameskip-v4 (no sticky
  actions, the full game), the PPO preset (CleanRL's ppo_atari: 8 envs x 128 steps, the learning
  rate and clip range annealed over 10M agent steps, 40M frames), scored by the mean of the last
  100 training games (score train) as CleanRL reports it, with 30 greedy games kept in eval.json.
  One seed, run across sessions from its carried checkpoints (~9 hours on one core); the
  ALE/Pong-v5 run with sticky actions stays as it is in the hand-written Atari section. The
  issue's target is a score above 20.
seeds: [0]
eval_episodes: 30
runs:
  ppo-pong-v4:
    algo: ppo
    env: PongNoFrameskip-v4
    score: train
    reference: {score: "20.4 ± 0.8", source: "CleanRL ppo_atari, 10M steps"}
    set: {checkpoint_every: 100000, torch_threads: 1}
