description: >-
  PettingZoo's cooperative navigation, MPE simple_spread (3 agents, 3 landmarks, 25-step episodes;
  mpe2.simple_spread_v3, its default local_ratio 0.5), with one policy shared by the agents:
  IPPO (the critic reads what the actor reads) and MAPPO (a centralized critic on the global state
  and the agent's own observation, MAPPO's agent-specific state), both with the MAPPO paper's MPE
  settings (Yu et al. 2022, appendix: lr 7e-4, 10 epochs of one minibatch, clip 0.2, entropy
  0.01, γ 0.99, GAE λ 0.95, 64-wide ReLU MLPs, value normalization, gradient norm 10, the agent's
  index as an input), 32 envs × 100 steps per iteration, at 1M env steps (the paper trains 20M on
  its own MPE port, whose rewards are scaled otherwise, so its figures are not set beside these).
  The return is each agent's, averaged over the agents; random actions score -27.6.
seeds: [0, 1, 2]
eval_episodes: 100
runs:
  ippo-spread: {algo: ppo, env: mpe2.simple_spread_v3, steps: 1000000, preset: false, set: {agent_id: true, norm_value: true, num_envs: 32, num_steps: 100, batch_size: 9600, epochs: 10, learning_rate: 0.0007, ent_coef: 0.01, max_grad_norm: 10.0, activation: relu}}
  mappo-spread: {algo: ppo, env: mpe2.simple_spread_v3, steps: 1000000, preset: false, set: {agent_id: true, critic: agent_state, norm_value: true, num_envs: 32, num_steps: 100, batch_size: 9600, epochs: 10, learning_rate: 0.0007, ent_coef: 0.01, max_grad_norm: 10.0, activation: relu}, against: ippo-spread}
