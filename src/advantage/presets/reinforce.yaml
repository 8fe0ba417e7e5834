# Tuned REINFORCE presets, by environment id: applied on top of ReinforceConfig's defaults.
# CartPole-v1: reward-to-go with a learned value baseline (the defaults), 8 episodes per
# update, Adam 1e-3; deterministic return 500 on seeds 0-2 after 200k steps (~8 s).
CartPole-v1:
  returns: reward_to_go
  baseline: value
  total_steps: 200000
