"""PointNav: point-goal navigation in procedurally generated floor plans (``advantage/PointNav-v0``).

"PPO in 1 hour" (notes 000) teaches RL through embodied navigation: an agent in a building is
told where the goal is (GPS+compass), sees depth, moves forward or turns, and says STOP. This is
that task (Habitat's PointNav; Anderson et al. 2018 for success and SPL) on a 2-D occupancy grid:

- **Floor plans** from a seed: the building is split recursively into rooms (a binary space
  partition), some splits leave a corridor between the two sides, every partition wall has a
  door, and rooms get clutter (boxes kept clear of the walls, so no door is blocked); ``size``
  tiny (4×4 m: one room, too narrow to split), small (6×6 m), medium (10×10 m) or large
  (16×12 m). The grid has ``CELL`` = 0.1 m cells; the agent, a disc of radius 0.18 m, may stand
  where no wall is within 0.2 m, in the largest connected region. The ``train`` and ``val``
  splits draw their plans from different seed streams (disjoint).
- **Episodes**: a goal anywhere the agent may stand, a start at least ``min_start_distance``
  away along the shortest path, a random heading. The ``geodesic`` distance is the straight
  one where the segment to the goal keeps clear of the walls (the agent could walk it, as in a
  continuous-space shortest path); elsewhere it comes from one shortest-path field per episode
  over the grid (8-connected, steps of 1 and √2 cells), at a position between cells the least
  (field + straight distance) over the four nearest cells. (The grid alone overestimates: by up
  to 8% along 22.5° and by up to 0.05 m at the 0.2 m success radius, where PPO's policy, which
  sees the straight distance, then STOPs "within" 0.2 m and fails: 30 of its 34 failures on 200
  validation episodes, benchmarks/README.md.)
- **Actions** (Habitat's): 0 STOP, 1 MOVE_FORWARD 0.25 m, 2 TURN_LEFT 10°, 3 TURN_RIGHT 10°.
  A move into a wall goes as far as is free and counts as a collision; the rest of the move then
  slides along the wall (``sliding=True``, Habitat-sim's default; the walls are axis-aligned: the
  component of the rest along the wall), or with ``sliding=False`` the agent stays at the last
  free point (PPO's validation success on small plans at 1M steps: 0.68 with sliding, 0.43
  without; benchmarks/README.md).
  STOP ends the episode (``terminated``); so does the 500th step (``truncated``).
- **Observations**: ``depth``, a ``1 × 64 × 64`` uint8 egocentric depth image (planar depth,
  0–``max_depth`` m as 0–255; 90° field of view; camera 0.88 m up, walls 2.5 m high), rendered by
  casting one ray per column against the walls, with floor and ceiling below and above; and
  ``pointgoal_with_gps_compass``, the goal in the agent's frame, from its distance ρ (m) and
  angle φ (radians, left positive): (ρ, cos φ, sin φ) with ``goal_format="cos_sin"`` (the default:
  what Habitat's policies make of their sensor's (ρ, φ) before embedding it), (ρ, φ) with
  ``"polar"`` (the sensor itself), or (x ahead, y left) m with ``"cartesian"``. The default is
  the one a network learns from: "ahead" (cos φ ≈ 1) is linear in it, and φ itself is not. From
  (ρ, φ), PPO's first iterations see STOP's advantage (−0.01, against a random walk's slack and
  no progress) everywhere and forward's only where |φ| is small, which a near-linear first layer
  cannot tell apart; the policy stops at once in every episode within 20k steps and stays there
  (small plans, Nature CNN); from (ρ, cos φ, sin φ) the same run moves towards the goal.
- **Reward** (Wijmans et al. 2020, §4; Savva et al. 2019): R_t = R_success + R_slack + R_progress,
  with R_success = 2.5 on STOP within 0.2 m (geodesic) of the goal, R_slack = −0.01 per step,
  and R_progress = d_{t−1} − d_t
  (``progress="delta"``: the decrease of the geodesic distance, a potential-based shaping that
  leaves the optimal policy as it is) or −d_t (``progress="distance"``: the plain distance penalty,
  T = 1, 2, 3 at distances 5, 3, 1 m: −5.01, −3.01, 1.49). ``reward="sparse"``: success only.
- ``info``: ``success``, ``spl`` (S · ℓ / max(p, ℓ), ℓ the shortest path from the start, p the
  path the agent took; at the episode's end, else 0), ``distance_to_goal``, ``shortest_path``,
  ``path_length`` and ``collisions``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any

import gymnasium as gym
import numpy as np

from advantage.envs.vec import VecEnv
from advantage.errors import UsageError

CELL = 0.1  # metres per grid cell
RADIUS = 0.18  # the agent's radius
CLEARANCE = 2  # cells (0.2 m ≥ RADIUS) between the agent's centre and any wall
FORWARD = 0.25  # metres per MOVE_FORWARD
TURN = math.radians(10.0)
WALL_HEIGHT, CAMERA_HEIGHT = 2.5, 0.88
SIZES = {"tiny": (4.0, 4.0), "small": (6.0, 6.0), "medium": (10.0, 10.0), "large": (16.0, 12.0)}  # metres
MIN_ROOM = 2.2  # the narrowest room a split may leave, metres
DOOR = 1.0  # door width, metres
STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT = range(4)
CAST_BATCH = 4  # views cast together: 4 stepped 16 envs faster than 8 (the samples outgrow the caches)
GOAL_FORMATS = ("polar", "cos_sin", "cartesian")
SPLIT_STREAMS = {"train": 1, "val": 2}  # plan seeds of the two splits come from separate streams


@dataclass(frozen=True)
class Plan:
    """One floor plan: ``walls`` (cells holding a wall or clutter) and ``free`` (cells where the
    agent's centre may be: clear of walls by CLEARANCE and in the largest connected region)."""

    walls: np.ndarray  # [H, W] bool; cell (i, j) covers y ∈ [i, i+1)·CELL, x ∈ [j, j+1)·CELL
    free: np.ndarray  # [H, W] bool

    @property
    def shape(self) -> tuple[int, int]:
        return self.walls.shape

    @cached_property
    def graph(self) -> Any:
        """The free cells as a sparse graph (scipy CSR): edges to the 8 neighbours, of length 1
        and √2 cells, a diagonal only where both cells beside it are free (no corner cutting)."""
        sparse = _scipy().sparse
        h, w = self.shape
        index = np.full((h + 2, w + 2), -1)
        index[1:-1, 1:-1][self.free] = np.arange(int(self.free.sum()))
        rows, cols, lengths = [], [], []
        here = index[1:-1, 1:-1]
        for di, dj, cost in NEIGHBOURS:
            there = index[1 + di : h + 1 + di, 1 + dj : w + 1 + dj]
            ok = (here >= 0) & (there >= 0)
            if di and dj:
                ok &= (index[1 + di : h + 1 + di, 1:-1] >= 0) & (index[1:-1, 1 + dj : w + 1 + dj] >= 0)
            rows.append(here[ok])
            cols.append(there[ok])
            lengths.append(np.full(int(ok.sum()), cost))
        n = int(self.free.sum())
        matrix = sparse.csr_matrix(
            (np.concatenate(lengths), (np.concatenate(rows), np.concatenate(cols))), (n, n)
        )
        return matrix, here


def plan_seed(split: str, index: int) -> int:
    """The seed of plan ``index`` of a split (``train`` or ``val``)."""
    return int(np.random.SeedSequence([SPLIT_STREAMS[split], index]).generate_state(1)[0])


@lru_cache(maxsize=4096)  # a plan is ~20 kB
def generate_plan(seed: int, size: str = "medium") -> Plan:
    """The floor plan of ``seed``: rooms by binary space partition, corridors, doors, clutter."""
    rng = np.random.default_rng(seed)
    width, height = SIZES[size]
    w, h = round(width / CELL), round(height / CELL)
    walls = np.zeros((h, w), dtype=bool)
    walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
    rooms: list[tuple[int, int, int, int]] = []
    doors: list[tuple[slice, slice]] = []
    _partition(walls, rng, (0, 0, h - 1, w - 1), rooms, doors)
    for door in doors:  # opened last: a later wall may run into an earlier door
        walls[door] = False
    for top, left, bottom, right in rooms:  # clutter, kept ≥ 0.7 m from the room's walls
        for _ in range(rng.poisson(1.2)):
            bh, bw = (round(rng.uniform(0.3, 0.8) / CELL) for _ in range(2))
            margin = round(0.7 / CELL)
            if bottom - top - 2 * margin <= bh or right - left - 2 * margin <= bw:
                continue
            i = rng.integers(top + margin, bottom - margin - bh)
            j = rng.integers(left + margin, right - margin - bw)
            walls[i : i + bh, j : j + bw] = True
    return Plan(walls, _largest_region(~_dilate(walls, CLEARANCE)))


def _partition(walls: np.ndarray, rng: np.random.Generator, box: tuple, rooms: list, doors: list) -> None:
    """Split ``box`` (top, left, bottom, right: wall rows/columns, inclusive) into rooms: draw one
    wall across the longer side with a door, perhaps leaving a corridor strip, and recurse."""
    top, left, bottom, right = box
    room, door = round(MIN_ROOM / CELL), round(DOOR / CELL)
    tall = bottom - top >= right - left
    span = (bottom - top) if tall else (right - left)
    if span < 2 * room:
        rooms.append(box)
        return
    corridor = round(rng.uniform(1.2, 1.6) / CELL) if rng.random() < 0.3 and span >= 2 * room + 16 else 0
    at = int(rng.integers(room, span - room - corridor + 1))
    cuts = [at] if not corridor else [at, at + corridor]
    for cut in cuts:
        if tall:
            row = top + cut
            walls[row, left : right + 1] = True
            d = int(rng.integers(left + 1, right - door))
            doors.append((slice(row, row + 1), slice(d, d + door)))
        else:
            col = left + cut
            walls[top : bottom + 1, col] = True
            d = int(rng.integers(top + 1, bottom - door))
            doors.append((slice(d, d + door), slice(col, col + 1)))
    edges = [0, *cuts, span]
    for k, (a, b) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        part = (top + a, left, top + b, right) if tall else (top, left + a, bottom, left + b)
        if corridor and k == 1:
            rooms.append(part)  # the corridor itself is not split again
        else:
            _partition(walls, rng, part, rooms, doors)


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """``mask`` grown by a disc of ``radius`` cells."""
    out = mask.copy()
    h, w = mask.shape
    for di in range(-radius, radius + 1):
        for dj in range(-radius, radius + 1):
            if di * di + dj * dj > radius * radius or (di == 0 and dj == 0):
                continue
            src = mask[max(0, -di) : h - max(0, di), max(0, -dj) : w - max(0, dj)]
            out[max(0, di) : h - max(0, -di), max(0, dj) : w - max(0, -dj)] |= src
    return out


def _largest_region(free: np.ndarray) -> np.ndarray:
    """The largest 4-connected region of ``free``."""
    labels = np.zeros(free.shape, dtype=np.int32)
    best, best_size, label = 0, 0, 0
    for start in zip(*np.nonzero(free), strict=True):
        if labels[start]:
            continue
        label += 1
        labels[start] = label
        stack, size = [start], 0
        while stack:
            i, j = stack.pop()
            size += 1
            for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if free[a, b] and not labels[a, b]:
                    labels[a, b] = label
                    stack.append((a, b))
        if size > best_size:
            best, best_size = label, size
    return labels == best


SQRT2 = math.sqrt(2.0)
NEIGHBOURS = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0)] + [
    (a, b, SQRT2) for a in (-1, 1) for b in (-1, 1)
]


def distance_field(plan: Plan, goal: tuple[int, int]) -> np.ndarray:
    """Shortest-path distance (metres) from every free cell to the ``goal`` cell over the plan's
    graph (:attr:`Plan.graph`; Dijkstra, scipy); inf where the agent cannot stand."""
    matrix, index = plan.graph
    lengths = _scipy().sparse.csgraph.dijkstra(matrix, indices=int(index[goal]))
    field = np.full(plan.shape, np.inf)
    field[plan.free] = lengths * CELL
    return field


def _scipy() -> Any:
    """scipy (its sparse graphs), or UsageError naming the extra that brings it."""
    try:
        import scipy.sparse  # the [nav] extra
        import scipy.sparse.csgraph  # noqa: F401
    except ImportError:
        raise UsageError("PointNav needs scipy for its shortest paths: pip install -e '.[nav]'") from None
    return scipy


class PointNavEnv(gym.Env):
    """Point-goal navigation with depth and GPS+compass; see the module docstring."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    episode_metrics = ("success", "spl")  # logged and evaluated per episode (EpisodeStats.metrics)

    def __init__(
        self,
        size: str = "medium",
        split: str = "train",
        num_plans: int = 500,
        reward: str = "shaped",
        progress: str = "delta",
        success_reward: float = 2.5,
        slack_reward: float = -0.01,
        success_distance: float = 0.2,
        max_steps: int = 500,
        min_start_distance: float = 1.0,
        depth_size: int = 64,
        max_depth: float = 10.0,
        depth_noise: float = 0.0,
        goal_format: str = "cos_sin",
        sliding: bool = True,
        render_mode: str | None = None,
        render_depth: bool = True,
    ):
        """``num_plans``: how many plans of the split episodes draw from (0: a new plan nearly
        every episode; the splits stay disjoint either way). ``render_depth=False`` leaves
        ``depth`` zero: :class:`PointNavVecEnv` casts it for all its envs at once."""
        if size not in SIZES:
            raise UsageError(f"PointNav size must be one of {', '.join(SIZES)}, got '{size}'")
        if split not in SPLIT_STREAMS:
            raise UsageError(f"PointNav split must be train or val, got '{split}'")
        if reward not in ("shaped", "sparse") or progress not in ("delta", "distance"):
            raise UsageError(
                f"PointNav reward must be shaped or sparse and progress delta or distance, got "
                f"'{reward}' and '{progress}'"
            )
        if goal_format not in GOAL_FORMATS:
            formats = ", ".join(GOAL_FORMATS)
            raise UsageError(f"PointNav goal_format must be one of {formats}, got '{goal_format}'")
        if num_plans < 0 or max_steps < 1 or depth_size < 8 or max_depth <= 0 or depth_noise < 0:
            raise UsageError(
                "PointNav needs num_plans ≥ 0, max_steps ≥ 1, depth_size ≥ 8, max_depth > 0 and "
                "depth_noise ≥ 0"
            )
        self.size, self.split, self.num_plans = size, split, num_plans
        self.reward_kind, self.progress = reward, progress
        self.success_reward, self.slack_reward = success_reward, slack_reward
        self.success_distance, self.max_steps = success_distance, max_steps
        self.min_start_distance = min_start_distance
        self.depth_size, self.max_depth, self.depth_noise = depth_size, max_depth, depth_noise
        self.goal_format, self.sliding = goal_format, bool(sliding)
        self.render_mode = render_mode
        self.render_depth = render_depth
        self.ended: tuple | None = None  # (walls, position, heading) where the last episode ended
        self.action_space = gym.spaces.Discrete(4)
        self.observation_space = gym.spaces.Dict(
            {
                "depth": gym.spaces.Box(0, 255, (1, depth_size, depth_size), np.uint8),
                "pointgoal_with_gps_compass": _goal_space(goal_format, math.hypot(*SIZES[size])),
            }
        )
        self._camera = _camera(depth_size, max_depth)
        self.plan: Plan | None = None

    # ------------------------------------------------------------------ episodes
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """A new episode of the seed's plan, goal, start and heading. ``options`` may set any of
        ``plan`` (a :class:`Plan`), ``goal`` and ``start`` ((x, y) metres) and ``heading`` (radians)."""
        if self.plan is not None:
            self.ended = (self.plan.walls, self.position.copy(), self.heading, self.noise_key)
        super().reset(seed=seed)
        self.episode = seed if seed is not None else int(self.np_random.integers(2**31))
        rng, options = self.np_random, options or {}
        index = int(rng.integers(self.num_plans)) if self.num_plans else int(rng.integers(2**31))
        self.plan = options.get("plan") or generate_plan(plan_seed(self.split, index), self.size)
        cells = np.argwhere(self.plan.free)
        for _ in range(100):
            goal = _cell(options["goal"]) if "goal" in options else tuple(cells[rng.integers(len(cells))])
            field = distance_field(self.plan, goal)
            far = np.argwhere(np.isfinite(field) & (field >= self.min_start_distance))
            if len(far) or "start" in options:
                break
        else:
            raise RuntimeError("no start at min_start_distance from any goal: lower min_start_distance")
        self.field = field
        self.goal = np.asarray(options.get("goal", (np.array(goal[::-1]) + 0.5) * CELL), dtype=np.float64)
        start = (np.array(far[rng.integers(len(far))][::-1]) + 0.5) * CELL if len(far) else None
        self.position = np.asarray(options.get("start", start), dtype=np.float64)
        self.heading = float(options.get("heading", rng.uniform(-math.pi, math.pi)))
        self.steps, self.collisions, self.path_length = 0, 0, 0.0
        self.shortest_path = self.geodesic(self.position)
        self.distance = self.shortest_path
        self.trajectory = [self.position.copy()]
        return self._observe(), self._info(False, False)

    def step(self, action: int) -> tuple[dict, float, bool, bool, dict]:
        if self.plan is None:
            raise RuntimeError("call reset() before step()")
        action = int(action)
        self.steps += 1
        previous = self.distance
        if action == MOVE_FORWARD:
            if self._move():  # only a move changes the distance
                self.distance = self.geodesic(self.position)
        elif action == TURN_LEFT:
            self.heading = _wrap(self.heading + TURN)
        elif action == TURN_RIGHT:
            self.heading = _wrap(self.heading - TURN)
        stopped = action == STOP
        success = stopped and self.distance <= self.success_distance
        truncated = not stopped and self.steps >= self.max_steps
        reward = self.reward(success, previous, self.distance)
        return self._observe(), reward, stopped, truncated, self._info(stopped or truncated, success)

    def reward(self, success: bool, previous: float, distance: float) -> float:
        """R_t = R_success + R_slack + R_progress (notes 000), from the geodesic distance before and
        after the step; ``sparse``: R_success only."""
        reward = self.success_reward if success else 0.0
        if self.reward_kind == "shaped":
            progress = previous - distance if self.progress == "delta" else -distance
            reward += self.slack_reward + progress
        return float(reward)

    def _move(self) -> bool:
        """Forward by FORWARD metres, or as far as :meth:`_reach` lets it (a collision); whether
        the agent moved."""
        position, moved, collided = self._reach(self.heading)
        self.collisions += collided
        if moved:
            self.position = position
            self.path_length += moved
            self.trajectory.append(self.position.copy())
        return bool(moved)

    def _reach(self, heading: float) -> tuple[np.ndarray, float, bool]:
        """Where MOVE_FORWARD along ``heading`` ends: (position, metres moved, whether a wall
        stopped it), checked every 5 cm. With ``sliding``, the rest of a blocked move slides along
        the wall: the walls are axis-aligned, so along the axis whose move alone to the first
        blocked point is free, by the rest's component on it (none into a corner)."""
        direction = np.array([math.cos(heading), math.sin(heading)])
        end, moved = self._march(self.position, direction, FORWARD)
        if moved == FORWARD:
            return end, moved, False
        if self.sliding:
            blocked = self.position + (moved + FORWARD / 5) * direction
            x_free = self._free(np.array([blocked[0], end[1]]))
            if x_free != self._free(np.array([end[0], blocked[1]])):
                axis = 0 if x_free else 1
                along = np.zeros(2)
                along[axis] = math.copysign(1.0, direction[axis])
                slid, length = self._march(end, along, abs(direction[axis]) * (FORWARD - moved))
                return slid, moved + length, True
        return end, moved, True

    def _march(self, start: np.ndarray, direction: np.ndarray, length: float) -> tuple[np.ndarray, float]:
        """The last free point of ``start`` + t·``direction``, t = ``length``·(1/5 … 5/5), the
        first wall stopping it, and its t."""
        last = 0.0
        for t in np.arange(1, 6) / 5 * length:
            if not self._free(start + t * direction):
                break
            last = t
        return start + last * direction, float(last)

    def oracle_action(self) -> int:
        """The shortest-path follower's action (the oracle of Anderson et al. 2018's SPL): STOP
        within ``success_distance``; else, of the 36 headings its turns can reach, the one whose
        forward move ends nearest the goal (geodesic): move if it is the current one, else turn
        the shorter way towards it. STOP where no move gets nearer (it cannot happen on a free
        plan with the goal farther than success_distance)."""
        if self.distance <= self.success_distance:
            return STOP
        turns = np.arange(-17, 19)  # heading + k·TURN; k > 0 is to the left
        ends = [self.geodesic(self._reach(_wrap(self.heading + k * TURN))[0]) for k in turns]
        best = int(np.argmin(ends))
        if ends[best] >= self.distance:
            return STOP
        k = int(turns[best])
        return MOVE_FORWARD if k == 0 else TURN_LEFT if k > 0 else TURN_RIGHT

    def _free(self, point: np.ndarray) -> bool:
        j, i = int(point[0] / CELL), int(point[1] / CELL)
        h, w = self.plan.shape
        return 0 <= i < h and 0 <= j < w and bool(self.plan.free[i, j])

    def geodesic(self, point: np.ndarray) -> float:
        """Shortest-path distance from ``point`` to the goal: the straight distance if the goal is
        in clear sight (:meth:`clear_line`), else over the 4 cells around it, the least field
        value plus the straight distance to that cell's centre."""
        if self.clear_line(point):
            return math.hypot(self.goal[0] - point[0], self.goal[1] - point[1])
        x, y = point[0] / CELL - 0.5, point[1] / CELL - 0.5
        j0, i0 = math.floor(x), math.floor(y)
        best = math.inf
        h, w = self.field.shape
        for i in (i0, i0 + 1):
            for j in (j0, j0 + 1):
                if 0 <= i < h and 0 <= j < w and math.isfinite(self.field[i, j]):
                    best = min(best, self.field[i, j] + CELL * math.hypot(x - j, y - i))
        return best

    def clear_line(self, point: np.ndarray) -> bool:
        """Whether the segment from ``point`` to the goal lies where the agent may stand, sampled
        every half cell (the regions it may not enter are at least 2 × CLEARANCE cells wide)."""
        offset = self.goal - point
        t = np.linspace(0.0, 1.0, int(math.hypot(*offset) / (0.5 * CELL)) + 2)
        j = ((point[0] + t * offset[0]) / CELL).astype(np.intp)
        i = ((point[1] + t * offset[1]) / CELL).astype(np.intp)
        h, w = self.plan.shape
        if i.min() < 0 or j.min() < 0 or i.max() >= h or j.max() >= w:
            return False
        return bool(self.plan.free[i, j].all())

    def _info(self, ended: bool, success: bool) -> dict[str, Any]:
        spl = 0.0
        if success:
            spl = self.shortest_path / max(self.path_length, self.shortest_path)
        return {
            "success": bool(success),
            "spl": float(spl) if ended else 0.0,
            "distance_to_goal": float(self.distance),
            "shortest_path": float(self.shortest_path),
            "path_length": float(self.path_length),
            "collisions": self.collisions,
        }

    # --------------------------------------------------------------- observing
    def _observe(self) -> dict[str, np.ndarray]:
        goal = self.pointgoal()
        if not self.render_depth:
            return {
                "depth": np.zeros((1, self.depth_size, self.depth_size), np.uint8),
                "pointgoal_with_gps_compass": goal,
            }
        return {
            "depth": self.quantized(self.depth(), self.noise_key)[None],
            "pointgoal_with_gps_compass": goal,
        }

    def pointgoal(self) -> np.ndarray:
        """The goal in the agent's frame, as ``goal_format`` says."""
        offset = self.goal - self.position
        rho, angle = math.hypot(*offset), _wrap(math.atan2(offset[1], offset[0]) - self.heading)
        if self.goal_format == "polar":
            return np.array([rho, angle], dtype=np.float32)
        if self.goal_format == "cos_sin":
            return np.array([rho, math.cos(angle), math.sin(angle)], dtype=np.float32)
        return np.array([rho * math.cos(angle), rho * math.sin(angle)], dtype=np.float32)

    @property
    def noise_key(self) -> tuple[int, int]:
        """(episode, step): what the depth noise of this observation is drawn from."""
        return (self.episode, self.steps)

    def quantized(self, depth: np.ndarray, noise_key: tuple[int, int]) -> np.ndarray:
        """Depth in metres → the observation's uint8, Gaussian noise first if ``depth_noise``: drawn
        from (episode, step) alone, so a batch's and a replay's noise are the single env's."""
        if self.depth_noise:
            noise = np.random.default_rng(noise_key).normal(0.0, self.depth_noise, depth.shape)
            depth = np.maximum(depth + noise, 0.0)
        return np.minimum(depth * (255.0 / self.max_depth) + 0.5, 255.0).astype(np.uint8)  # rounded

    def depth(self) -> np.ndarray:
        """Planar depth (metres), ``[depth_size, depth_size]``, of the agent's view (:func:`cast_depth`)."""
        return cast_depth([self.plan.walls], self.position[None], [self.heading], self._camera)[0]

    def render(self) -> np.ndarray:
        """Top-down map (walls dark, the path, the agent and the goal) beside the depth view, RGB."""
        plan = self.plan
        image = np.where(plan.walls[..., None], 40, np.where(plan.free[..., None], 235, 190)).astype(np.uint8)
        image = np.repeat(image, 3, axis=2)
        for p in self.trajectory:
            image[min(int(p[1] / CELL), plan.shape[0] - 1), min(int(p[0] / CELL), plan.shape[1] - 1)] = (
                40,
                110,
                230,
            )
        for centre, colour in ((self.goal, (30, 170, 60)), (self.position, (220, 50, 40))):
            i, j = int(centre[1] / CELL), int(centre[0] / CELL)
            image[max(0, i - 1) : i + 2, max(0, j - 1) : j + 2] = colour
        image = image[::-1]  # y up
        scale = max(1, 256 // image.shape[0])
        image = np.kron(image, np.ones((scale, scale, 1), dtype=np.uint8))
        depth = np.clip(self.depth() / self.max_depth, 0, 1)
        view = np.repeat(np.rint(255 * (1 - depth)).astype(np.uint8)[..., None], 3, axis=2)
        view = np.kron(view, np.ones((max(1, image.shape[0] // view.shape[0]),) * 2 + (1,), dtype=np.uint8))
        rows = max(image.shape[0], view.shape[0])
        canvas = np.full((rows, image.shape[1] + 8 + view.shape[1], 3), 255, dtype=np.uint8)
        canvas[: image.shape[0], : image.shape[1]] = image
        canvas[: view.shape[0], image.shape[1] + 8 :] = view
        return canvas


def cast_depth(
    walls: list[np.ndarray], positions: np.ndarray, headings: list[float], camera: tuple
) -> np.ndarray:
    """Planar depth (metres) ``[N, S, S]`` of N views: each column's ray marched against ``walls``
    (one grid per view) in 5 cm steps; rows below and above the wall see the floor and ceiling.

    The same bits whether a view is cast alone or among others: the rays' directions come from
    the heading's cosine and sine (Python's, per view) by the angle-addition formulas, and the
    rest is elementwise arithmetic, so a vector env's batch replays exactly one env at a time.
    A ray meets the outer wall before it can leave its grid (its 5 cm steps cannot pass a 10 cm
    wall), so the samples past that, clipped into the concatenated grids, are never read."""
    if len(walls) > CAST_BATCH:
        parts = range(0, len(walls), CAST_BATCH)
        return np.concatenate(
            [
                cast_depth(
                    walls[k : k + CAST_BATCH],
                    positions[k : k + CAST_BATCH],
                    headings[k : k + CAST_BATCH],
                    camera,
                )
                for k in parts
            ]
        )
    angles, steps, planes, cos_a, sin_a = camera
    cos_h = np.array([math.cos(h) for h in headings])[:, None]
    sin_h = np.array([math.sin(h) for h in headings])[:, None]
    cos_d, sin_d = cos_h * cos_a - sin_h * sin_a, sin_h * cos_a + cos_h * sin_a  # [N, W]
    widths = np.array([w.shape[1] for w in walls])[:, None, None]
    offsets = np.cumsum([0] + [w.size for w in walls[:-1]])[:, None, None]
    j = (cos_d / CELL)[..., None] * steps + (positions[:, 0] / CELL)[:, None, None]  # [N, W, samples]
    i = (sin_d / CELL)[..., None] * steps + (positions[:, 1] / CELL)[:, None, None]
    flat = offsets + i.astype(np.int64) * widths + j.astype(np.int64)
    grid = walls[0].reshape(-1) if len(walls) == 1 else np.concatenate([w.reshape(-1) for w in walls])
    hit = np.take(grid, flat, mode="clip")
    hit[..., -1] = True  # nothing within max_depth: the farthest sample
    wall = steps[hit.argmax(2)] * np.cos(angles)  # [N, W]: planar depth of each column's wall
    return np.minimum(wall[:, None, :], planes[None, :, None])


def _goal_space(goal_format: str, far: float) -> gym.spaces.Box:
    """Bounds of each goal format's components; ``far``: the plan's diagonal."""
    low, high = {
        "polar": ([0.0, -math.pi], [far, math.pi]),
        "cos_sin": ([0.0, -1.0, -1.0], [far, 1.0, 1.0]),
        "cartesian": ([-far, -far], [far, far]),
    }[goal_format]
    return gym.spaces.Box(np.array(low, dtype=np.float32), np.array(high, dtype=np.float32))


def _camera(size: int, max_depth: float) -> tuple[np.ndarray, ...]:
    """(column angles left to right, ray-march distances, each row's depth of the floor or the
    ceiling, the columns' cosines and sines) of a square pinhole camera with a 90° field of view."""
    focal = size / 2  # tan(45°) = 1
    offsets = (np.arange(size) + 0.5 - size / 2) / focal  # tan of each column's / row's angle
    angles = -np.arctan(offsets)  # column 0 is the leftmost: the largest angle to the left
    steps = np.arange(1, round(max_depth / 0.05) + 1) * 0.05
    below = offsets  # row 0 is the top: tan of the angle below the horizon grows downwards
    with np.errstate(divide="ignore"):
        floor = np.where(below > 0, CAMERA_HEIGHT / np.where(below > 0, below, 1), np.inf)
        ceiling = np.where(below < 0, (WALL_HEIGHT - CAMERA_HEIGHT) / np.where(below < 0, -below, 1), np.inf)
    planes = np.minimum(np.minimum(floor, ceiling), max_depth)
    return angles, steps.astype(np.float32), planes, np.cos(angles), np.sin(angles)


def _cell(point: Any) -> tuple[int, int]:
    """The (row, column) of the cell holding the point (x, y) metres."""
    return int(point[1] / CELL), int(point[0] / CELL)


def _wrap(angle: float) -> float:
    """``angle`` in (−π, π]."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


POINTNAV_ID = "advantage/PointNav-v0"


@dataclass(frozen=True)
class PointNav:
    """How to make PointNav envs (:func:`advantage.envs.make.env_factory` returns one for
    ``advantage/PointNav-v0``): one env by calling it, N stepped together by :meth:`vector`."""

    kwargs: tuple  # PointNavEnv's keyword arguments, as sorted (name, value) pairs

    @classmethod
    def of(cls, kwargs: dict[str, Any]) -> PointNav:
        try:
            PointNavEnv(**kwargs).close()  # bad keywords fail here, before any run folder exists
        except TypeError as exc:
            raise UsageError(f"PointNav rejected its arguments ({exc}); fix env_kwargs") from None
        return cls(tuple(sorted(kwargs.items())))

    def __call__(self) -> PointNavEnv:
        return PointNavEnv(**dict(self.kwargs))

    def vector(self, num_envs: int, seed: int, first_env: int = 0) -> PointNavVecEnv:
        return PointNavVecEnv(self, num_envs, seed, first_env)

    def spaces(self) -> tuple[gym.Space, gym.Space]:
        env = self()
        return env.observation_space, env.action_space


class PointNavVecEnv:
    """N PointNav envs of one process, their depth cast together (:func:`cast_depth`).

    Each env's episode logic (plans, moves, rewards) runs in its own :class:`PointNavEnv` inside a
    :class:`~advantage.envs.vec.VecEnv`, with the VecEnv's contract: same-step resets with the
    real final observation, episodes seeded from (seed, global env index, episode), and a state of
    (episode, actions since its reset) that :meth:`restore` replays exactly. Those envs leave
    ``depth`` blank; this class casts it for every env at once, for the final observations of
    the episodes that ended from where each ended. Depth is a function of an env's pose, so the
    replayed poses give the depth back bit for bit.
    """

    def __init__(self, maker: PointNav, num_envs: int, seed: int, first_env: int = 0):

        blind = dict(maker.kwargs) | {"render_depth": False}
        self.inner = VecEnv(lambda: PointNavEnv(**blind), num_envs, seed, first_env)
        self.single_observation_space = self.inner.single_observation_space
        self.single_action_space = self.inner.single_action_space
        self.num_envs = num_envs

    def __getattr__(self, name: str) -> Any:  # layout, seed, exact, ...: the inner VecEnv's
        return getattr(self.__dict__["inner"], name)

    def _see(self, obs: dict, envs: list[PointNavEnv], poses: list[tuple], rows: Any = slice(None)) -> dict:
        """Fill ``obs``'s depth (rows ``rows``) from ``poses``: (walls, position, heading, noise key)."""
        walls, positions, headings, keys = zip(*poses, strict=True)
        depth = cast_depth(list(walls), np.stack(positions), list(headings), envs[0]._camera)
        obs["depth"][rows, 0] = [env.quantized(d, k) for env, d, k in zip(envs, depth, keys, strict=True)]
        return obs

    def _now(self, obs: dict) -> dict:
        envs = self.inner.envs
        return self._see(obs, envs, [(e.plan.walls, e.position, e.heading, e.noise_key) for e in envs])

    def reset(self) -> dict:
        return self._now(self.inner.reset())

    def step(self, actions: np.ndarray) -> tuple:
        obs, rewards, terminated, truncated, final_obs, episodes = self.inner.step(actions)
        if final_obs is not None:  # the episodes that ended, seen from where each ended
            ended = np.flatnonzero(terminated | truncated)
            envs = [self.inner.envs[i] for i in ended]
            self._see(final_obs, envs, [env.ended for env in envs], ended)
        return self._now(obs), rewards, terminated, truncated, final_obs, episodes

    def restore(self, state: dict) -> dict:
        return self._now(self.inner.restore(state))

    def state(self) -> dict:
        return self.inner.state()

    def close(self) -> None:
        self.inner.close()
