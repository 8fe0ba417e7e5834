"""MiniGrid and BabyAI (``minigrid``): grid worlds with an instruction, as the network seam reads them.

Every ``BabyAI-*`` and ``MiniGrid-*`` id is made through :class:`Symbolic`, which gives its
observation spaces the seam understands (:mod:`advantage.core.spaces`):

==========  =======================================  ======================================
key         space                                     what it holds
==========  =======================================  ======================================
image       MultiDiscrete ``(7, 7, 3)``: a grid leaf  the agent's egocentric view, per cell
                                                      (object, colour, state) codes
direction   Discrete(4)                               the agent's heading
mission     :class:`~advantage.core.spaces.Words`     the instruction, one token per word
==========  =======================================  ======================================

The vocabulary is :data:`VOCABULARY`: every word of BabyAI's grammar (Chevalier-Boisvert et
al. 2019, its ``verifier`` surface forms) and of MiniGrid's missions, fixed here so that one
agent reads every level alike; a word outside it becomes ``<unk>``. The level generator's
"Sampling rejected" lines (minigrid prints them while it retries a level) are kept from the
terminal. Two env keywords are advantage's own, for zero-shot generalization (Chaplot et al.
2018's held-out instructions): ``exclude_missions``, phrases no training mission may
contain, and ``only_missions``, phrases one of which each mission must contain (train with
``--set env_kwargs='{exclude_missions: [red ball]}'``, evaluate the held-out ones with
``advantage eval RUN --env-kwargs only_missions='["red ball"]' exclude_missions=[]``); a level
whose mission does not qualify is generated again, from the env's own random state, so an
episode still follows from its seed. ``info["success"]`` is 1 where the episode ended with a
positive reward (the mission done), logged and evaluated per episode. Rendered frames carry the
mission as a caption.

minigrid builds each observation by copying the view into a new grid, rotating it cell by cell
and encoding it; :func:`egocentric` reads the same cells straight from
the grid in view coordinates, with minigrid's own visibility rule, and gives the same array
(checked against minigrid on every MiniGrid family; faster: benchmarks/README.md, BabyAI).
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import io

import gymnasium as gym
import numpy as np

from advantage.core.spaces import Words, words
from advantage.errors import UsageError

PREFIXES = ("BabyAI-", "MiniGrid-")
OWN_KEYWORDS = ("exclude_missions", "only_missions")
MAX_REDRAWS = 1000
INSTALL = "pip install 'advantage[babyai]'"
OBJECTS, COLOURS, STATES = 11, 6, 3  # minigrid's OBJECT_TO_IDX, COLOR_TO_IDX, STATE_TO_IDX
MAX_WORDS = 48  # BabyAI's longest missions (BossLevel) have under 40
VOCABULARY = tuple(
    # BabyAI: go to / pick up / open / put … next to, joined by "and", ", then", "after you"
    "go to pick up open put next and then after you , a the object "
    "box ball key door red green blue purple yellow grey in front of behind on your left right "
    # MiniGrid's own missions
    "get avoid lava goal square find opening use reach traverse rooms matching at end hallway "
    "fetch must near from room unlock".split()
)
CAPTION = 28  # pixels of the caption strip above a rendered frame


def is_minigrid(name: str) -> bool:
    return ":" not in name and name.startswith(PREFIXES)


def register() -> None:
    """Import minigrid, which registers its ids; UsageError naming the extra when it is missing."""
    if importlib.util.find_spec("minigrid") is None:
        raise UsageError(f"MiniGrid and BabyAI levels need the babyai extra: {INSTALL}")
    import minigrid  # the [babyai] extra

    gym.register_envs(minigrid)


class Symbolic(gym.Wrapper):
    """A MiniGrid/BabyAI env with the observation spaces of this module's table."""

    episode_metrics = ("success",)

    def __init__(self, env: gym.Env, exclude_missions=(), only_missions=()):
        super().__init__(env)
        self.exclude, self.only = (
            _phrases("exclude_missions", exclude_missions),
            _phrases("only_missions", only_missions),
        )
        inner = env.observation_space
        if not isinstance(inner, gym.spaces.Dict) or "image" not in inner.spaces:
            raise UsageError(
                f"{env.spec.id if env.spec else env} observes {inner}, not minigrid's image/direction/"
                "mission dict; make it without observation wrappers"
            )
        base = self.env.unwrapped
        if type(base).gen_obs is _minigrid_gen_obs():  # an env with its own gen_obs keeps it
            base.gen_obs = lambda: {
                "image": egocentric(base),
                "direction": base.agent_dir,
                "mission": base.mission,
            }
        cells = np.broadcast_to([OBJECTS, COLOURS, STATES], (*inner["image"].shape[:2], 3)).copy()
        self.observation_space = gym.spaces.Dict(
            {
                "direction": gym.spaces.Discrete(4),
                "image": gym.spaces.MultiDiscrete(cells),
                "mission": Words(VOCABULARY, MAX_WORDS),
            }
        )

    def reset(self, *, seed=None, options=None):
        with contextlib.redirect_stdout(io.StringIO()):  # "Sampling rejected: …" while generating
            obs, info = self.env.reset(seed=seed, options=options)
            for _ in range(MAX_REDRAWS):
                if self.qualifies(obs["mission"]):
                    return obs, info
                obs, info = self.env.reset(options=options)  # the next level of the same seed
        raise UsageError(
            f"no mission of {MAX_REDRAWS} drawn qualifies (exclude_missions {list(self.exclude)}, "
            f"only_missions {list(self.only)}); name phrases this level's missions contain"
        )

    def qualifies(self, mission: str) -> bool:
        """Whether ``mission`` has no excluded phrase and (if any are named) one of ``only``'s,
        phrases matched as whole words ("red ball" is not in "tired ball")."""
        text = f" {' '.join(words(mission))} "
        return not any(f" {p} " in text for p in self.exclude) and (
            not self.only or any(f" {p} " in text for p in self.only)
        )

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["success"] = float(terminated and reward > 0)
        return obs, reward, terminated, truncated, info

    def render(self):
        frame = self.env.render()
        if frame is None:
            return None
        return captioned(frame, self.env.unwrapped.mission)


def _minigrid_gen_obs():
    from minigrid.minigrid_env import MiniGridEnv  # the [babyai] extra

    return MiniGridEnv.gen_obs


_AHEAD = ((1, 0), (0, 1), (-1, 0), (0, -1))  # minigrid's DIR_TO_VEC: right, down, left, up


def egocentric(env) -> np.ndarray:
    """minigrid's ``gen_obs()["image"]`` of ``env`` (a MiniGridEnv), read from its grid directly.

    View cell (a, b), a across from the left and b down from the far edge (the agent at
    (V // 2, V − 1)), is grid cell t + a·right − b·ahead, t the view's far-left corner; cells
    off the grid are walls. Visibility is minigrid's ``process_vis``: from the agent's cell,
    light passes through every cell that ``see_behind`` and spreads sideways and one row ahead;
    unseen cells are (0, 0, 0), seen empty ones (1, 0, 0). The agent's own cell shows what it
    carries."""
    from minigrid.core.world_object import Wall  # the [babyai] extra

    v = env.agent_view_size
    half = v // 2
    dx, dy = _AHEAD[env.agent_dir]
    rx, ry = -dy, dx
    ax, ay = env.agent_pos
    tx, ty = ax + dx * (v - 1) - rx * half, ay + dy * (v - 1) - ry * half
    w, h, cells = env.grid.width, env.grid.height, env.grid.grid
    wall = Wall()
    objs = [[None] * v for _ in range(v)]
    clear = [[True] * v for _ in range(v)]
    for a in range(v):
        for b in range(v):
            x, y = tx + a * rx - b * dx, ty + a * ry - b * dy
            o = cells[y * w + x] if 0 <= x < w and 0 <= y < h else wall
            objs[a][b] = o
            clear[a][b] = o is None or o.see_behind()
    if env.see_through_walls:
        seen = [[True] * v for _ in range(v)]
    else:
        seen = [[False] * v for _ in range(v)]
        seen[half][v - 1] = True
        for j in reversed(range(v)):
            for i in range(v - 1):
                if seen[i][j] and clear[i][j]:
                    seen[i + 1][j] = True
                    if j > 0:
                        seen[i + 1][j - 1] = seen[i][j - 1] = True
            for i in reversed(range(1, v)):
                if seen[i][j] and clear[i][j]:
                    seen[i - 1][j] = True
                    if j > 0:
                        seen[i - 1][j - 1] = seen[i][j - 1] = True
    objs[half][v - 1] = env.carrying
    codes = [
        [((1, 0, 0) if o is None else o.encode()) if s else (0, 0, 0) for o, s in zip(row, mask, strict=True)]
        for row, mask in zip(objs, seen, strict=True)
    ]
    return np.array(codes, dtype=np.uint8)


@functools.cache
def _font():
    """pygame's bundled font, loaded once for every frame of every video."""
    import pygame.freetype  # the [babyai] extra

    pygame.freetype.init()
    return pygame.freetype.Font(None, 16)


def captioned(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` below a black strip with ``text`` in white (pygame's bundled font)."""
    import pygame  # the [babyai] extra

    surface, _ = _font().render(text, (255, 255, 255), (0, 0, 0))
    glyphs = np.transpose(pygame.surfarray.array3d(surface), (1, 0, 2))
    strip = np.zeros((CAPTION, frame.shape[1], 3), dtype=np.uint8)
    h, w = min(glyphs.shape[0], CAPTION - 4), min(glyphs.shape[1], frame.shape[1] - 8)
    top = (CAPTION - h) // 2
    strip[top : top + h, 4 : 4 + w] = glyphs[:h, :w]
    return np.concatenate([strip, frame[..., :3].astype(np.uint8)], 0)


def _phrases(name: str, value) -> tuple[str, ...]:
    """A keyword's phrases, as :func:`words` writes them (so "Red  ball" matches "red ball")."""
    if isinstance(value, str) or not all(isinstance(p, str) and words(p) for p in value):
        raise UsageError(f"{name} must be a list of phrases, e.g. ['red ball'], got {value!r}")
    return tuple(" ".join(words(p)) for p in value)
