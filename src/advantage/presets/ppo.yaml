# Tuned PPO presets, by environment id: applied on top of PPOConfig's defaults.
# CartPole-v1: solves (deterministic return 500) in 50k steps, ~3 s on one CPU core;
# checked on seeds 0-11 (eleven 500.0, one 499.75 over 20 episodes).
CartPole-v1:
  anneal_lr: true
  num_envs: 16
  num_steps: 32
  batch_size: 256
  epochs: 10
  gamma: 0.98
  gae_lambda: 0.8
  learning_rate: 2.0e-3
  anneal_clip: true
  total_steps: 50000

# MountainCar-v0: rl-baselines3-zoo's settings (16 envs × 16 steps, 4 epochs, GAE 0.98,
# observation and reward normalization), 1M steps. The reward is −1 a step until the car is up
# the hill; an exploration bonus (--set intrinsic=rnd) finds the top sooner: benchmarks/README.md.
MountainCar-v0:
  num_envs: 16
  num_steps: 16
  epochs: 4
  gae_lambda: 0.98
  anneal_lr: false
  norm_obs: true
  norm_reward: true
  total_steps: 1000000

# Pendulum-v1: rl-baselines3-zoo's settings without gSDE; deterministic return about −220
# after 200k steps (~20 s), from about −1200 for a random policy.
Pendulum-v1:
  anneal_lr: true
  num_envs: 4
  num_steps: 1024
  batch_size: 64
  epochs: 10
  gamma: 0.9
  gae_lambda: 0.95
  learning_rate: 1.0e-3
  total_steps: 200000

# MuJoCo locomotion (the PPO paper's set): the paper's / CleanRL's ppo_continuous_action settings
# (1 env, 2048 steps, 10 epochs of minibatch 64, lr 3e-4 annealed, value clipping, observation
# normalization and reward scaling), 1M steps. Published: CleanRL Hopper-v4 2382 ± 272.
Hopper-v5: &ppo-mujoco
  num_envs: 1
  num_steps: 2048
  batch_size: 64
  epochs: 10
  learning_rate: 3.0e-4
  anneal_lr: true
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  clip_range_vf: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  norm_obs: true
  norm_reward: true
  total_steps: 1000000
HalfCheetah-v5: *ppo-mujoco
Walker2d-v5: *ppo-mujoco
Swimmer-v5: *ppo-mujoco
InvertedPendulum-v5: *ppo-mujoco
InvertedDoublePendulum-v5: *ppo-mujoco
# Humanoid with the same settings, as CleanRL runs ppo_continuous_action on it; published, 1M
# steps: CleanRL Humanoid-v4 529 ± 69 / 573 ± 142 / 664 ± 141 (seeds 5 / 1 / 3, their model cards).
Humanoid-v5: *ppo-mujoco

# Atari from pixels (every ALE game: ALE/*-v5 with sticky actions, *NoFrameskip-v4 without),
# with the standard preprocessing of advantage.envs.atari (the atari part's fields, AtariPart).
# CleanRL ppo_atari / rl-baselines3-zoo: 8 envs × 128 steps, 4 epochs of 4 minibatches, lr 2.5e-4
# and clip 0.1 both annealed, value clipping 0.1, entropy 0.01, Nature CNN shared by the linear
# policy and value heads; 10M steps (40M frames). Published (CleanRL, PongNoFrameskip-v4, 10M
# steps): Pong 20.4 ± 0.8, Breakout ~400, BeamRider ~2,800.
"ALE/*": &ppo-atari
  num_envs: 8
  num_steps: 128
  batch_size: 256
  epochs: 4
  learning_rate: 2.5e-4
  anneal_lr: true
  clip_range: 0.1
  anneal_clip: true
  clip_range_vf: 0.1
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  gamma: 0.99
  gae_lambda: 0.95
  encoder: nature_cnn
  share_encoder: true
  hidden_sizes: []
  torch_threads: 0
  total_steps: 10000000
"*NoFrameskip-v4": *ppo-atari

# PointNav (advantage/PointNav-v0, notes 000): DD-PPO's recipe (Wijmans et al. 2020: an LSTM over
# the depth and an embedding of the goal (32 wide), PPO with clip 0.2, lr 2.5e-4, 128-step
# rollouts, learning rate and clip range decayed linearly as habitat-baselines does) on small
# plans, scaled to a CPU: depth 16×16 read by the MLP tower (a Nature CNN trains at 0.63× over
# 36×36 depth, 0.32× over 64×64: benchmarks/README.md), relu, entropy 0.02 decayed to 0 (0.01
# from the start stops at once for 140k steps and more: STOP after a few steps is the best answer
# to a random walk), sliding along walls (the env's default). Validation success / SPL at 5M
# steps: 0.960 / 0.799 (seed 0), 0.930 / 0.747 (seed 1); at 3M ~0.90 / 0.69; benchmarks/README.md.
# Also under torchrun.
advantage/PointNav-v0:
  env_kwargs: {size: small, depth_size: 16}
  num_envs: 16
  num_steps: 128
  batch_size: 512
  epochs: 4
  learning_rate: 2.5e-4
  anneal_lr: true
  anneal_clip: true
  ent_coef: 0.02
  anneal_ent: true
  vector_embedding: 32
  encoder: mlp
  activation: relu
  hidden_sizes: [128]
  memory: lstm
  memory_size: 128
  seq_len: 32
  total_steps: 5000000

# BabyAI (every BabyAI-* level, notes 001): the instruction fused into the 7×7 grid by gated
# attention (Chaplot et al. 2018), BabyAI 1.1's bag-of-words grid embedding and residual 3×3
# conv blocks at 32 channels (theirs: 128, with FiLM), PPO as rl-starter-files trains MiniGrid
# (16 envs × 128 steps, 4 epochs of 256, Adam 1e-3 constant, GAE 0.95) with BabyAI's entropy
# 0.01, and an LSTM of 128 over the fused features (their memory). GoToRedBallGrey: success
# 0.95 by ~37k steps without the LSTM. Figures: benchmarks/README.md.
"BabyAI-*": &babyai
  num_envs: 16
  num_steps: 128
  batch_size: 256
  epochs: 4
  learning_rate: 1.0e-3
  anneal_lr: false
  ent_coef: 0.01
  fusion: gated_attention
  grid_channels: 32
  hidden_sizes: [64]
  memory: lstm
  memory_size: 128
  seq_len: 32
  total_steps: 2000000

# GoToLocal (one object of eight, named by colour and type): Adam 3e-4. With the other levels'
# 1e-3 the approximate KL stays ~0.03 and success plateaus at 0.73 (1.25M steps); with 3e-4 it
# reaches 0.95 (last 100 episodes) at 1.41M steps. benchmarks/README.md.
BabyAI-GoToLocal-v0:
  <<: *babyai
  learning_rate: 3.0e-4
  total_steps: 3000000

# MiniGrid (every MiniGrid-* level; the sparse-reward tasks of the curiosity figures): the BabyAI
# preset's PPO and grid encoder, without the LSTM (the view shows what the agent carries). For
# exploration add a bonus: --set intrinsic=rnd (or rnd+episodic, icm, icm+episodic), with RND's
# advantage weights (extrinsic 2, intrinsic 1) and γ_int 0.99. Figures: benchmarks/README.md.
"MiniGrid-*":
  num_envs: 16
  num_steps: 128
  batch_size: 256
  epochs: 4
  learning_rate: 1.0e-3
  anneal_lr: false
  ent_coef: 0.01
  grid_channels: 32
  hidden_sizes: [64]
  total_steps: 2000000

# Box2D (pip install -e ".[box2d]"; notes 000/001's LunarLander and BipedalWalker):
# rl-baselines3-zoo's settings, with its constant learning rates (anneal_lr off).
# Figures next to rl-zoo's: benchmarks/README.md.
LunarLander-v3:
  num_envs: 16
  num_steps: 1024
  batch_size: 64
  epochs: 4
  gae_lambda: 0.98
  gamma: 0.999
  ent_coef: 0.01
  anneal_lr: false
  total_steps: 1000000
BipedalWalker-v3:
  norm_obs: true
  norm_reward: true
  num_envs: 32
  num_steps: 2048
  batch_size: 64
  epochs: 10
  gae_lambda: 0.95
  gamma: 0.999
  learning_rate: 3.0e-4
  anneal_lr: false
  clip_range: 0.18
  total_steps: 5000000
# rl-zoo's tuned MountainCarContinuous: gSDE (state-dependent exploration, its σ matrix at
# log −3.29, one noise matrix per 8-step rollout) and a minibatch of the whole rollout.
MountainCarContinuous-v0:
  norm_obs: true
  norm_reward: true
  num_envs: 1
  num_steps: 8
  batch_size: 8
  epochs: 10
  gamma: 0.9999
  gae_lambda: 0.9
  learning_rate: 7.77e-5
  anneal_lr: false
  ent_coef: 0.00429
  clip_range: 0.1
  max_grad_norm: 5.0
  vf_coef: 0.19
  ortho_init: false
  use_sde: true
  log_std_init: -3.29
  total_steps: 20000
