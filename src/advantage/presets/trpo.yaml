# Tuned TRPO presets, by environment id: applied on top of TRPOConfig's defaults.
# CartPole-v1: rl-baselines3-zoo's settings (2 envs, 512 steps, critic batch 1024, 20 critic
# passes, δ = 0.005, GAE λ 0.98), 100k steps.
CartPole-v1:
  num_envs: 2
  num_steps: 512
  critic_batch_size: 1024
  critic_epochs: 20
  gae_lambda: 0.98
  max_kl: 0.005
  learning_rate: 1.0e-3
  total_steps: 100000

# MuJoCo locomotion: rl-baselines3-zoo's sb3-contrib TRPO settings (2 envs × 1024 steps,
# critic minibatch 128, 20 critic passes, 25 CG iterations, δ = 0.01, normalized observations
# and rewards), 1M steps; HalfCheetah δ = 0.04 and Swimmer γ = 0.9999 as there.
# Published: sb3-contrib TRPO Hopper 3372 ± 215.
Hopper-v5: &trpo-mujoco
  num_envs: 2
  num_steps: 1024
  critic_batch_size: 128
  critic_epochs: 20
  cg_iters: 25
  cg_damping: 0.1
  max_kl: 0.01
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: 1.0e-3
  norm_obs: true
  norm_reward: true
  total_steps: 1000000
HalfCheetah-v5:
  <<: *trpo-mujoco
  max_kl: 0.04
Walker2d-v5: *trpo-mujoco
Swimmer-v5:
  <<: *trpo-mujoco
  gamma: 0.9999
InvertedPendulum-v5: *trpo-mujoco
InvertedDoublePendulum-v5: *trpo-mujoco

# Atari from pixels (every ALE game: ALE/*-v5 with sticky actions, *NoFrameskip-v4 without),
# with the standard preprocessing of advantage.envs.atari (the atari part's fields, AtariPart).
# The TRPO paper's Atari table (B. Rider, Breakout, Enduro, Pong, Q*bert, Seaquest, S. Invaders)
# as OpenAI Baselines' trpo_mpi runs it: δ = 0.001, γ 0.98, GAE λ 1, 10 CG iterations of damping
# 1e-3, critic Adam 1e-4 for 3 passes; 8 envs × 512 steps per iteration, Nature CNN; 10M steps.
"ALE/*": &trpo-atari
  num_envs: 8
  num_steps: 512
  max_kl: 0.001
  gamma: 0.98
  gae_lambda: 1.0
  cg_iters: 10
  cg_damping: 1.0e-3
  learning_rate: 1.0e-4
  critic_epochs: 3
  critic_batch_size: 256
  encoder: nature_cnn
  hidden_sizes: []
  torch_threads: 0
  total_steps: 10000000
"*NoFrameskip-v4": *trpo-atari
