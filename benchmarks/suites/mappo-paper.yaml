description: >-
  MPE Spread as the MAPPO paper trains it (Yu et al. 2022; `benchmarks/mappo_spread.py`: mpe2's
  physics and observations, the paper's landmark draw and team reward, 3 agents, 25-step
  episodes), at the paper's budget of 20M env steps and its MPE settings (the on-policy
  repository's `train_mpe_spread.sh`: 128 envs × 25 steps an iteration, 10 epochs of one
  minibatch, Adam 7e-4, clip 0.2, entropy 0.01, γ 0.99, GAE λ 0.95, 64-wide ReLU MLPs, value
  normalization, gradient norm 10), one policy shared by the agents with the agent's index as an
  input: IPPO (the critic reads the agent's observation) and MAPPO (a centralized critic on every
  agent's observation, the paper's MPE global state). The return is the team's, the paper's
  "average episode rewards", which the paper and the table below take from the training
  episodes (score train; eval.json keeps the 100 deterministic evaluation episodes as well);
  random actions score -228.7. What the paper's script does that ippo-paper-spread and
  mappo-paper-spread do not: a recurrent policy (rMAPPO, a GRU of 64), LayerNorms in its MLPs and
  value clipping (0.2, on the normalized values); rmappo-paper-spread does all three (a GRU of 64
  per network on the whole 25-step episodes, before the MLP, whose input and hidden layers are
  layer-normalized).
seeds: [0, 1, 2]
eval_episodes: 100
runs:
  ippo-paper-spread: {algo: ppo, env: benchmarks.mappo_spread, steps: 20000000, preset: false, score: train, set: {agent_id: true, norm_value: true, num_envs: 128, num_steps: 25, batch_size: 9600, epochs: 10, learning_rate: 0.0007, ent_coef: 0.01, max_grad_norm: 10.0, activation: relu, checkpoint_every: 500000, torch_threads: 1}}
  mappo-paper-spread: {algo: ppo, env: benchmarks.mappo_spread, steps: 20000000, preset: false, score: train, reference: {score: -120, source: "on-policy's MAPPO at 20M as its users reproduce it, its issues 49 and 112"}, set: {agent_id: true, critic: joint, norm_value: true, num_envs: 128, num_steps: 25, batch_size: 9600, epochs: 10, learning_rate: 0.0007, ent_coef: 0.01, max_grad_norm: 10.0, activation: relu, checkpoint_every: 500000, torch_threads: 1}, against: ippo-paper-spread}
  rmappo-paper-spread: {algo: ppo, env: benchmarks.mappo_spread, steps: 20000000, preset: false, score: train, reference: {score: -120, source: "on-policy's MAPPO at 20M as its users reproduce it, its issues 49 and 112"}, set: {agent_id: true, critic: joint, norm_value: true, num_envs: 128, num_steps: 25, batch_size: 9600, epochs: 10, learning_rate: 0.0007, ent_coef: 0.01, max_grad_norm: 10.0, activation: relu, memory: gru, memory_size: 64, seq_len: 25, layer_norm: true, clip_range_vf: 0.2, checkpoint_every: 500000, torch_threads: 1}, against: mappo-paper-spread}
