"""MPE's cooperative navigation as the MAPPO paper trains it, on PettingZoo's mpe2 physics.

    advantage train ppo benchmarks.mappo_spread     # from the repository's root

Yu et al. 2022 ("The Surprising Effectiveness of PPO in Cooperative Multi-Agent Games") train
Spread on their own port of OpenAI's particle world (marlbenchmark/on-policy, ``onpolicy/envs/mpe``).
Its physics, observations (18 numbers an agent) and 25-step episodes are mpe2's ``simple_spread_v3``;
two things differ, and this module makes them the paper's:

- the landmarks start within 0.8 of the centre (mpe2: anywhere in [-1, 1]²);
- every agent receives the team's reward, the sum over the agents of each one's
  ``-Σ_landmarks min_agents distance - collisions``, where an agent's collisions count itself
  (the particle world's ``is_collision(a, a)`` is true), so the sum carries -A a step. mpe2 gives
  each agent ``0.5 · (-Σ min distance) + 0.5 · (-its collisions with others)`` by default.

An episode's return is then the figure the paper plots ("average episode rewards", the mean step
reward of the rollouts times the episode length): the team's return, which advantage logs as the
mean of the agents' returns. Only the action's meaning is left as mpe2 has it (action 1 pushes
left where on-policy's pushes right): a relabelling that learning does not see.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from mpe2._mpe_utils.simple_env import make_env
from mpe2.simple_spread.simple_spread import Scenario, raw_env
from pettingzoo.utils.conversions import parallel_wrapper_fn


class PaperScenario(Scenario):
    """mpe2's Spread scenario with the MAPPO paper's landmark draw and team reward."""

    def reset_world(self, world: Any, np_random: np.random.Generator) -> None:
        super().reset_world(world, np_random)
        for landmark in world.landmarks:  # on-policy: 0.8 * uniform(-1, 1); mpe2 drew uniform(-1, 1)
            landmark.state.p_pos = 0.8 * landmark.state.p_pos

    def reward(self, agent: Any, world: Any) -> float:
        """The team's reward: Σ over agents i of (-Σ_landmarks min_agents distance - the agents
        that overlap i, i itself included), = -A·D - (overlapping ordered pairs, with the A pairs
        (i, i)). mpe2 asks it of every agent after each world step, the first agent first: the
        others get the first one's."""
        if agent is not world.agents[0]:
            return self.team
        agents = np.array([a.state.p_pos for a in world.agents])
        landmarks = np.array([lm.state.p_pos for lm in world.landmarks])
        nearest = np.sqrt(((agents[:, None] - landmarks[None]) ** 2).sum(-1)).min(0).sum()
        sizes = np.array([a.size for a in world.agents])
        apart = np.sqrt(((agents[:, None] - agents[None]) ** 2).sum(-1))
        self.team = float(-len(agents) * nearest - (apart < sizes[:, None] + sizes[None]).sum())
        return self.team


class paper_env(raw_env):
    """mpe2's raw Spread env (3 agents, 25 steps) on :class:`PaperScenario`'s rewards."""

    def __init__(self, N: int = 3, max_cycles: int = 25, render_mode: str | None = None) -> None:
        super().__init__(N=N, max_cycles=max_cycles, render_mode=render_mode)
        self.scenario = PaperScenario()
        self.local_ratio = None  # each agent's reward is the scenario's, the team's
        self.metadata = {**self.metadata, "name": "mappo_spread"}  # mpe2's class dict stays its own


env = make_env(paper_env)
parallel_env = parallel_wrapper_fn(env)  # advantage steps it directly (envs.multiagent.DirectParallel)
