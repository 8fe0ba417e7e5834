description: >-
  PPO's implementation details, removed one at a time (Engstrom et al. 2020, "Implementation
  Matters in Deep Policy Gradients"; Andrychowicz et al. 2021): the full PPO (observation
  normalization, reward scaling, value clipping at 0.2, orthogonal init with scaled layers, Adam's
  learning rate annealed, GAE λ 0.95, otherwise the paper's Table 3 settings), then each detail
  off, on Hopper, Walker2d and HalfCheetah (-v5) at 1M steps, 3 seeds.
seeds: [0, 1, 2]
eval_episodes: 10
runs:
  full-hopper: {algo: ppo, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}}
  no-value-clip-hopper: {algo: ppo, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: null, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}, against: full-hopper}
  no-reward-scaling-hopper: {algo: ppo, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: false, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}, against: full-hopper}
  no-ortho-init-hopper: {algo: ppo, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: false, anneal_lr: true, gae_lambda: 0.95}, against: full-hopper}
  no-lr-anneal-hopper: {algo: ppo, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: false, gae_lambda: 0.95}, against: full-hopper}
  no-obs-norm-hopper: {algo: ppo, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: false, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}, against: full-hopper}
  no-gae-hopper: {algo: ppo, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 1.0}, against: full-hopper}
  full-walker2d: {algo: ppo, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}}
  no-value-clip-walker2d: {algo: ppo, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: null, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}, against: full-walker2d}
  no-reward-scaling-walker2d: {algo: ppo, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: false, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}, against: full-walker2d}
  no-ortho-init-walker2d: {algo: ppo, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: false, anneal_lr: true, gae_lambda: 0.95}, against: full-walker2d}
  no-lr-anneal-walker2d: {algo: ppo, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: false, gae_lambda: 0.95}, against: full-walker2d}
  no-obs-norm-walker2d: {algo: ppo, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: false, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}, against: full-walker2d}
  no-gae-walker2d: {algo: ppo, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 1.0}, against: full-walker2d}
  full-halfcheetah: {algo: ppo, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}}
  no-value-clip-halfcheetah: {algo: ppo, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: null, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}, against: full-halfcheetah}
  no-reward-scaling-halfcheetah: {algo: ppo, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: false, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}, against: full-halfcheetah}
  no-ortho-init-halfcheetah: {algo: ppo, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: false, anneal_lr: true, gae_lambda: 0.95}, against: full-halfcheetah}
  no-lr-anneal-halfcheetah: {algo: ppo, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: false, gae_lambda: 0.95}, against: full-halfcheetah}
  no-obs-norm-halfcheetah: {algo: ppo, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: false, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 0.95}, against: full-halfcheetah}
  no-gae-halfcheetah: {algo: ppo, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: true, norm_reward: true, clip_range_vf: 0.2, ortho_init: true, anneal_lr: true, gae_lambda: 1.0}, against: full-halfcheetah}
