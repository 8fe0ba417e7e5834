description: >-
  The LunarLander presets and SAC's MountainCarContinuous preset at their own budgets, 3 seeds,
  beside rl-baselines3-zoo's benchmark.md figures (one run each, deterministic evaluation;
  LunarLander-v2 there, -v3 here).
seeds: [0, 1, 2]
eval_episodes: 20
runs:
  ppo-lunarlander:
    algo: ppo
    env: LunarLander-v3
    reference: {score: "242.1 ± 31.8", source: rl-zoo}
  a2c-lunarlander:
    algo: a2c
    env: LunarLander-v3
    reference: {score: "155.8 ± 80.4", source: rl-zoo}
    note: >-
      below rl-zoo's single run. SB3 at the same setting, side by side over 7 seeds
      (`vs_sb3.py --only a2c-lunarlander`, the hand-written section above), gave seed means
      averaging 40.5 against advantage's -3.7, a difference of 44 ± 37 that the seeds cannot tell
      from noise; both far below rl-zoo. Not fixed: retuning the preset (`advantage tune`) is the
      lever left.
  dqn-lunarlander:
    algo: dqn
    env: LunarLander-v3
    reference: {score: "154.4 ± 79.2", source: rl-zoo}
  sac-mountaincarcontinuous:
    algo: sac
    env: MountainCarContinuous-v0
    reference: {score: "94.7 ± 1.1", source: "rl-zoo, gSDE"}
