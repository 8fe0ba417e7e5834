description: >-
  The PPO paper's MuJoCo comparison (Schulman et al. 2017, Fig. 3) on the -v5 tasks at 1M steps,
  3 seeds: PPO with the clipped objective and with the adaptive KL penalty, TRPO, A2C and vanilla
  policy gradient (REINFORCE with a learned baseline), each at its own defaults (PPO's are the
  paper's Table 3) with observations normalized and, for PPO, the learning rate annealed as in
  the paper's implementation (OpenAI baselines' ppo1, `schedule='linear'`), no preset. The
  paper gives learning curves (-v1 tasks), not a table: set each row beside its curve in Fig. 3.
  Beside PPO-clip and TRPO is the authors' own code's 1M-step benchmark (OpenAI Baselines'
  benchmarks_mujoco1M, ppo2 and trpo_mpi at commit ea68f3b, the mean training return of 6 seeds
  on the -v2 tasks, so a stochastic policy's, where the rows here are deterministic evaluations).
seeds: [0, 1, 2]
eval_episodes: 10
runs:
  ppo-clip-hopper: {algo: ppo, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true}, reference: {score: "2316.16", source: "OpenAI Baselines ppo2, 1M steps, 6 seeds"}}
  ppo-kl-hopper: {algo: ppo, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true, objective: kl}}
  trpo-hopper: {algo: trpo, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: true}, reference: {score: "1912.9", source: "OpenAI Baselines trpo_mpi, 1M steps, 6 seeds"}}
  a2c-hopper: {algo: a2c, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  reinforce-hopper: {algo: reinforce, env: Hopper-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  ppo-clip-halfcheetah: {algo: ppo, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true}, reference: {score: "1668.58", source: "OpenAI Baselines ppo2, 1M steps, 6 seeds"}}
  ppo-kl-halfcheetah: {algo: ppo, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true, objective: kl}}
  trpo-halfcheetah: {algo: trpo, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: true}, reference: {score: "1289.7", source: "OpenAI Baselines trpo_mpi, 1M steps, 6 seeds"}}
  a2c-halfcheetah: {algo: a2c, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  reinforce-halfcheetah: {algo: reinforce, env: HalfCheetah-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  ppo-clip-walker2d: {algo: ppo, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true}, reference: {score: "3424.95", source: "OpenAI Baselines ppo2, 1M steps, 6 seeds"}}
  ppo-kl-walker2d: {algo: ppo, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true, objective: kl}}
  trpo-walker2d: {algo: trpo, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: true}, reference: {score: "2342.63", source: "OpenAI Baselines trpo_mpi, 1M steps, 6 seeds"}}
  a2c-walker2d: {algo: a2c, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  reinforce-walker2d: {algo: reinforce, env: Walker2d-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  ppo-clip-swimmer: {algo: ppo, env: Swimmer-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true}, reference: {score: "111.19", source: "OpenAI Baselines ppo2, 1M steps, 6 seeds"}}
  ppo-kl-swimmer: {algo: ppo, env: Swimmer-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true, objective: kl}}
  trpo-swimmer: {algo: trpo, env: Swimmer-v5, steps: 1000000, preset: false, set: {norm_obs: true}, reference: {score: "94.96", source: "OpenAI Baselines trpo_mpi, 1M steps, 6 seeds"}}
  a2c-swimmer: {algo: a2c, env: Swimmer-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  reinforce-swimmer: {algo: reinforce, env: Swimmer-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  ppo-clip-invertedpendulum: {algo: ppo, env: InvertedPendulum-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true}, reference: {score: "809.43", source: "OpenAI Baselines ppo2, 1M steps, 6 seeds"}}
  ppo-kl-invertedpendulum: {algo: ppo, env: InvertedPendulum-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true, objective: kl}}
  trpo-invertedpendulum: {algo: trpo, env: InvertedPendulum-v5, steps: 1000000, preset: false, set: {norm_obs: true}, reference: {score: "905.1", source: "OpenAI Baselines trpo_mpi, 1M steps, 6 seeds"}}
  a2c-invertedpendulum: {algo: a2c, env: InvertedPendulum-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  reinforce-invertedpendulum: {algo: reinforce, env: InvertedPendulum-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  ppo-clip-inverteddoublependulum: {algo: ppo, env: InvertedDoublePendulum-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true}, reference: {score: "7102.91", source: "OpenAI Baselines ppo2, 1M steps, 6 seeds"}}
  ppo-kl-inverteddoublependulum: {algo: ppo, env: InvertedDoublePendulum-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true, objective: kl}}
  trpo-inverteddoublependulum: {algo: trpo, env: InvertedDoublePendulum-v5, steps: 1000000, preset: false, set: {norm_obs: true}, reference: {score: "6731.63", source: "OpenAI Baselines trpo_mpi, 1M steps, 6 seeds"}}
  a2c-inverteddoublependulum: {algo: a2c, env: InvertedDoublePendulum-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  reinforce-inverteddoublependulum: {algo: reinforce, env: InvertedDoublePendulum-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  ppo-clip-reacher: {algo: ppo, env: Reacher-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true}, reference: {score: "-6.71", source: "OpenAI Baselines ppo2, 1M steps, 6 seeds"}}
  ppo-kl-reacher: {algo: ppo, env: Reacher-v5, steps: 1000000, preset: false, set: {norm_obs: true, anneal_lr: true, objective: kl}}
  trpo-reacher: {algo: trpo, env: Reacher-v5, steps: 1000000, preset: false, set: {norm_obs: true}, reference: {score: "-4.82", source: "OpenAI Baselines trpo_mpi, 1M steps, 6 seeds"}}
  a2c-reacher: {algo: a2c, env: Reacher-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
  reinforce-reacher: {algo: reinforce, env: Reacher-v5, steps: 1000000, preset: false, set: {norm_obs: true}}
