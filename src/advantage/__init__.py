"""advantage: reinforcement learning, from MDPs to DD-PPO: correct, fast and safe.

    from advantage import PPO
    model = PPO("CartPole-v1", seed=0).learn(50_000)
    action = model.predict(obs, deterministic=True)
    model.save("ppo.safetensors"); model = PPO.load("ppo.safetensors")

Underneath, each algorithm is a plain function: ``advantage.algos.ppo.train(config)``.
"""

import gc

# Importing torch, gymnasium and this package makes ~10^6 long-lived objects and almost no
# garbage, yet the cyclic collector traverses them all several times on the way: ~0.5 s of a
# ~2 s import (measured on `import advantage`). It is paused for the imports and restored after.
_collecting = gc.isenabled()
gc.disable()
try:
    import gymnasium

    from advantage.api import A2C, A3C, DDPG, DQN, NPG, PPO, REINFORCE, SAC, TD3, TRPO, QLearning
    from advantage.core.spaces import Words
    from advantage.errors import TrainingError, UsageError
    from advantage.run.callbacks import CheckpointEvery, EvalCallback, Progress, StopOnReward
finally:
    if _collecting:
        gc.enable()
    del _collecting

gymnasium.register("advantage/PointNav-v0", entry_point="advantage.envs.pointnav:PointNavEnv")

__version__ = "0.1.0"
__all__ = [
    "A2C",
    "A3C",
    "CheckpointEvery",
    "DDPG",
    "DQN",
    "EvalCallback",
    "NPG",
    "PPO",
    "Progress",
    "QLearning",
    "REINFORCE",
    "SAC",
    "StopOnReward",
    "TD3",
    "TRPO",
    "TrainingError",
    "UsageError",
    "Words",
    "__version__",
]
