"""A turn-based game of three players, which advantage refuses (it plays two-player games)."""

import gymnasium as gym
from pettingzoo import AECEnv


class Trio(AECEnv):
    metadata = {"name": "trio_v0"}

    def __init__(self):
        self.possible_agents = ["a", "b", "c"]

    def observation_space(self, agent):
        return gym.spaces.Discrete(3)

    def action_space(self, agent):
        return gym.spaces.Discrete(3)


def env(**kwargs) -> Trio:
    return Trio(**kwargs)
