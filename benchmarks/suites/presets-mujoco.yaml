description: >-
  The MuJoCo presets (-v5) at their own 1M-step budgets, 3 seeds: PPO and TRPO on-policy (~5
  minutes a run on one core), SAC and TD3 off-policy (hours a run on one core: this suite is
  continued across sessions, a committed seed at a time), the published figures beside them where
  a library reports one for the setting.
seeds: [0, 1, 2]
eval_episodes: 10
runs:
  ppo-hopper:
    algo: ppo
    env: Hopper-v5
    reference: {score: "2382 ± 272", source: "CleanRL PPO, Hopper-v4"}
  trpo-hopper:
    algo: trpo
    env: Hopper-v5
    reference: {score: "3372 ± 215", source: "sb3-contrib TRPO"}
  ppo-halfcheetah: {algo: ppo, env: HalfCheetah-v5}
  ppo-walker2d: {algo: ppo, env: Walker2d-v5}
  ppo-invertedpendulum: {algo: ppo, env: InvertedPendulum-v5}
  ppo-inverteddoublependulum: {algo: ppo, env: InvertedDoublePendulum-v5}
  trpo-halfcheetah: {algo: trpo, env: HalfCheetah-v5}
  sac-halfcheetah: {algo: sac, env: HalfCheetah-v5}
  sac-hopper: {algo: sac, env: Hopper-v5}
  sac-walker2d: {algo: sac, env: Walker2d-v5}
  td3-halfcheetah: {algo: td3, env: HalfCheetah-v5}
  td3-hopper: {algo: td3, env: Hopper-v5}
  td3-walker2d: {algo: td3, env: Walker2d-v5}
  ppo-humanoid:
    algo: ppo
    env: Humanoid-v5
    reference: {score: "529–664 over seeds 5, 1, 3", source: "CleanRL PPO, Humanoid-v4, its model cards"}
  sac-humanoid:
    algo: sac
    env: Humanoid-v5
    reference: {score: "5742 ± 32 (seed 5)", source: "CleanRL SAC, Humanoid-v4, its model card"}
