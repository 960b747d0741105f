"""``HousesEnv``: the procedural-houses simulator as a gymnasium ``Env`` over VLN-CE episodes."""

from __future__ import annotations

import math
import zlib
import re
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from decovln.core import geometry
from decovln.core.actions import Action
from decovln.core.interfaces import SIMULATORS, SceneSemantics, Simulator
from decovln.core.types import AgentState, Episode, EpisodeError, Goal, Instruction
from decovln.plugins.simulators.houses.layout import HouseSpec, generate_house, wall_boxes
from decovln.plugins.simulators.houses.navgrid import NavGrid, rasterize
from decovln.plugins.simulators.houses.render import HouseRenderer

SPLIT_PREFIX = {"train": "train", "val_seen": "train", "val_unseen": "unseen"}
_SCENE_RE = re.compile(r"^(train|unseen)_(\d{3,})$")


MAX_LAYOUT_ATTEMPTS = 20
POSE_LIMIT = 1000.0  # metres; bounds of the pose observation
SLIDE_NORMAL_CELLS = 4  # move_continuous: an obstacle's normal is estimated from the cells this near


def scene_seed(seed: int, scene_id: str, attempt: int = 0) -> int:
    """The house seed of ``scene_id``: independent of how many scenes a split has."""
    prefix, index = _SCENE_RE.match(scene_id).groups()
    seq = np.random.SeedSequence([int(seed), 0 if prefix == "train" else 1, int(index), int(attempt)])
    return int(seq.generate_state(1)[0])


@SIMULATORS.register("houses")
class HousesEnv(Simulator):
    """Seeded multi-room houses; actions, geometry and metrics as VLN-CE.

    Actions: 0 STOP, 1 forward ``forward_step`` m, 2 / 3 turn left / right ``turn_angle`` degrees;
    a blocked move slides along the wall (its x or y component) and sets ``info["collided"]``.
    ``forward_noise`` (m) and ``turn_noise`` (deg) are standard deviations added to each move, drawn
    from a generator seeded by (``seed``, episode id). ``trajectory`` holds the start and one position per step
    (and per ``move_continuous``).
    ``render_observations=False`` returns black frames without rendering, for rollouts that only
    need geometry (expert ground truth); ``render_frame`` still renders.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    runtime_options = ("forward_noise", "turn_noise", "render_observations", "field_cache_size")

    def __init__(self, seed: int = 0, num_train_scenes: int = 20, num_val_unseen_scenes: int = 6,
                 min_rooms: int = 3, max_rooms: int = 8, resolution: int = 64, hfov: float = 90.0,
                 camera_height: float = 1.25, forward_step: float = 0.25, turn_angle: float = 15.0,
                 max_steps: int = 500, success_distance: float = 3.0, agent_radius: float = 0.18,
                 grid_resolution: float = 0.05, forward_noise: float = 0.0, turn_noise: float = 0.0,
                 max_depth: float = 10.0, scene_cache_size: int = 8, field_cache_size: int = 128,
                 render_observations: bool = True, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        for name, value in (("num_train_scenes", num_train_scenes), ("resolution", resolution),
                            ("max_steps", max_steps), ("scene_cache_size", scene_cache_size),
                            ("field_cache_size", field_cache_size)):
            if int(value) < 1:
                raise ValueError(f"simulator option {name} must be >= 1, got {value}")
        self.seed_base = int(seed)
        self.num_train_scenes, self.num_val_unseen_scenes = int(num_train_scenes), int(num_val_unseen_scenes)
        self.min_rooms, self.max_rooms = int(min_rooms), int(max_rooms)
        self.forward_step, self.turn_angle = float(forward_step), float(turn_angle)
        self.max_steps, self.success_distance = int(max_steps), float(success_distance)
        self.agent_radius, self.grid_resolution = float(agent_radius), float(grid_resolution)
        self.set_step_noise(forward_noise, turn_noise)
        self.max_depth = float(max_depth)
        self.render_observations = bool(render_observations)
        self._observing = True
        self.render_mode = render_mode
        self.renderer = HouseRenderer(resolution, hfov, camera_height, max_depth=max_depth)
        r = int(resolution)
        self.action_space = spaces.Discrete(4)
        self.observation_space = spaces.Dict({
            "rgb": spaces.Box(0, 255, (r, r, 3), np.uint8),
            "depth": spaces.Box(0.0, self.max_depth, (r, r, 1), np.float32),
            "pose": spaces.Box(-POSE_LIMIT, POSE_LIMIT, (3,), np.float32),
            "heading": spaces.Box(-math.pi, math.pi, (1,), np.float32),
            "step": spaces.Discrete(self.max_steps + 1),
        })
        self._specs: dict[str, HouseSpec] = {}
        self._grids: OrderedDict[str, NavGrid] = OrderedDict()
        self._scene_cache_size, self._field_cache_size = int(scene_cache_size), int(field_cache_size)
        self._scene_id: str | None = None
        self._episode: Episode | None = None
        self._state = AgentState(np.zeros(2), 0.0)
        self._goal = np.zeros(2)
        self._goal_field: np.ndarray | None = None
        self._positions: list[np.ndarray] = []
        self._steps = 0
        self._path_length = 0.0
        self._oracle = False
        self._stopped = False
        self._last_obs: dict[str, Any] | None = None

    def set_step_noise(self, forward: float, turn: float) -> None:
        if forward < 0 or turn < 0:
            raise ValueError(f"forward_noise and turn_noise must be >= 0, got {forward}, {turn}")
        self.forward_noise, self.turn_noise = float(forward), float(turn)

    # ------------------------------------------------------------------ scenes
    def scene_ids(self, split: str) -> list[str]:
        if split not in SPLIT_PREFIX:
            raise ValueError(f"unknown split {split!r}; valid: {', '.join(SPLIT_PREFIX)}")
        prefix = SPLIT_PREFIX[split]
        n = self.num_train_scenes if prefix == "train" else self.num_val_unseen_scenes
        return [f"{prefix}_{i:03d}" for i in range(n)]

    def scene_spec(self, scene_id: str) -> HouseSpec:
        """The house of ``scene_id``: the first of its seeded layouts whose doorways are all on
        one walkable region (furniture never cuts a room off)."""
        if scene_id not in self._specs:
            m = _SCENE_RE.match(scene_id)
            limit = {"train": self.num_train_scenes, "unseen": self.num_val_unseen_scenes}
            if m is None or int(m.group(2)) >= limit[m.group(1)]:
                raise ValueError(
                    f"unknown scene {scene_id!r}; valid: train_000..train_{self.num_train_scenes - 1:03d}"
                    + (f", unseen_000..unseen_{self.num_val_unseen_scenes - 1:03d}" if self.num_val_unseen_scenes else "")
                )
            for attempt in range(MAX_LAYOUT_ATTEMPTS):
                spec = generate_house(scene_id, scene_seed(self.seed_base, scene_id, attempt),
                                      self.min_rooms, self.max_rooms)
                grid = build_navgrid(spec, self.grid_resolution, self.agent_radius, self._field_cache_size)
                if all(grid.is_navigable(d.position) for d in spec.doorways):
                    break
            else:
                raise RuntimeError(f"scene {scene_id}: no connected layout in {MAX_LAYOUT_ATTEMPTS} attempts "
                                   f"(agent_radius={self.agent_radius} too large for doorways?)")
            self._specs[scene_id] = spec
            self._remember_grid(scene_id, grid)
        return self._specs[scene_id]

    def _remember_grid(self, scene_id: str, grid: NavGrid) -> None:
        self._grids[scene_id] = grid
        if len(self._grids) > self._scene_cache_size:
            self._grids.popitem(last=False)

    def _grid_for(self, scene_id: str) -> NavGrid:
        grid = self._grids.get(scene_id)
        if grid is None:
            spec = self.scene_spec(scene_id)
            grid = self._grids.get(scene_id) or build_navgrid(spec, self.grid_resolution, self.agent_radius, self._field_cache_size)
            self._remember_grid(scene_id, grid)
        else:
            self._grids.move_to_end(scene_id)
        return grid

    def load_scene(self, scene_id: str) -> SceneSemantics:
        spec = self.scene_spec(scene_id)
        self._grid_for(scene_id)
        if self.renderer.scene_id != scene_id:
            self.renderer.build(spec)
        self._scene_id = scene_id
        return spec.semantics()

    def _current(self) -> str:
        if self._scene_id is None:
            self.load_scene(self.scene_ids("train")[0])
        return self._scene_id

    @property
    def grid(self) -> NavGrid:
        return self._grid_for(self._current())

    def semantics(self) -> SceneSemantics:
        return self.scene_spec(self._current()).semantics()

    def navigation_map(self) -> tuple[np.ndarray, tuple[float, float, float, float]]:
        """``(blocked, (xmin, ymin, xmax, ymax))`` of the current scene, for ``plot_topdown``."""
        g = self.grid
        return ~g.navigable, g.bounds

    # ------------------------------------------------------------------ navigation queries
    def sample_navigable_point(self, rng: np.random.Generator) -> np.ndarray:
        return self.grid.sample(rng)

    def is_navigable(self, xy: Sequence[float]) -> bool:
        return self.grid.is_navigable(xy)

    def shortest_path(self, start: Sequence[float], goal: Sequence[float]) -> np.ndarray:
        return self.grid.shortest_path(start, goal)

    def geodesic_distance(self, position: Sequence[float], goal: Sequence[float]) -> float:
        g = self.grid
        return g.lookup(g.goal_field(goal), position)

    def distance_to_path(self, position: Sequence[float], path: np.ndarray) -> float:
        g = self.grid
        return g.lookup(g.path_field(path), position)

    # ------------------------------------------------------------------ episodes
    @property
    def episode(self) -> Episode | None:
        return self._episode

    @property
    def agent_state(self) -> AgentState:
        return self._state.copy()

    @property
    def trajectory(self) -> np.ndarray:
        return np.array(self._positions, dtype=np.float64).reshape(-1, 2)

    def _random_episode(self) -> Episode:
        """A start and a reachable goal 2 m or more apart in the current scene (``np_random``)."""
        scene = self._current()
        g = self.grid
        rng = self.np_random
        start = g.sample(rng)
        from_start = g.goal_field(start)  # geodesic distance is symmetric: one field for all candidates
        goal, path = start, np.zeros((0, 2))
        for _ in range(50):
            goal = g.sample(rng)
            if np.isfinite(g.lookup(from_start, goal)) and np.linalg.norm(goal - start) >= 2.0:
                path = g.shortest_path(start, goal)
                if len(path):
                    break
        if len(path) == 0:
            path = np.array([start, goal])
        heading = float(rng.uniform(-math.pi, math.pi))
        return Episode(
            episode_id=f"random_{int(rng.integers(10**9)):09d}", trajectory_id=0, scene_id=scene,
            start_position=geometry.xy_to_position(start), start_rotation=geometry.heading_to_quaternion(heading),
            goals=[Goal(geometry.xy_to_position(goal), self.success_distance)],
            reference_path=[geometry.xy_to_position(p) for p in path],
            instruction=Instruction("Walk to the goal."), info={"geodesic_distance": g.lookup(from_start, goal)},
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        episode = options.get("episode")
        if episode is None:
            if "scene_id" in options:
                self.load_scene(str(options["scene_id"]))
            episode = self._random_episode()
        elif isinstance(episode, dict):
            episode = Episode.from_dict(episode)
        elif not isinstance(episode, Episode):
            raise TypeError(f"options['episode'] must be an Episode or a VLN-CE dict, got {type(episode).__name__}")
        self.load_scene(episode.scene_id)
        start = geometry.position_to_xy(episode.start_position)
        if not self.is_navigable(start):
            raise EpisodeError(f"episode {episode.episode_id}: field 'start_position' {episode.start_position} "
                               f"is not navigable in scene {episode.scene_id}")
        self._goal = geometry.position_to_xy(episode.goal_position)
        self._goal_field = self.grid.goal_field(self._goal)
        if not np.isfinite(self._goal_distance(start)):
            raise EpisodeError(f"episode {episode.episode_id}: field 'goals[0].position' {episode.goal_position} "
                               f"is not reachable from the start in scene {episode.scene_id}")
        self._episode = episode
        # step noise drawn per episode, so a rollout does not depend on which worker or slot runs it
        self._noise = np.random.default_rng([self.seed_base, zlib.crc32(episode.episode_id.encode())])
        self._state = AgentState(start.copy(), geometry.quaternion_to_heading(episode.start_rotation))
        self._positions = [start.copy()]
        self._steps = 0
        self._path_length = 0.0
        self._stopped = False
        d = self._goal_distance(start)
        self._oracle = d < self.success_distance
        obs = self._observe()
        return obs, self._info(d, collided=False)

    def step(self, action):
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be one of 0 STOP, 1 MOVE_FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT; got {action!r}")
        action = Action(int(action))
        collided = False
        if action == Action.STOP:
            self._stopped = True
        elif action == Action.MOVE_FORWARD:
            collided = self._move()
        else:
            turn = self.turn_angle + (self._noise.normal(0.0, self.turn_noise) if self.turn_noise else 0.0)
            sign = 1.0 if action == Action.TURN_LEFT else -1.0
            self._state.heading = geometry.wrap_angle(self._state.heading + sign * math.radians(turn))
        self._steps += 1
        self._positions.append(self._state.position.copy())
        d = self._goal_distance(self._state.position)
        self._oracle = self._oracle or d < self.success_distance
        terminated = self._stopped
        truncated = not terminated and self._steps >= self.max_steps
        info = self._info(d, collided)
        if terminated or truncated:
            info["metrics"] = self._episode_metrics()
        return self._observe(), 0.0, terminated, truncated, info

    def _move(self) -> bool:
        """Forward move with sliding; returns whether the full move was blocked."""
        step = self.forward_step + (self._noise.normal(0.0, self.forward_noise) if self.forward_noise else 0.0)
        h = self._state.heading
        return self._translate(np.array([math.cos(h), math.sin(h)]) * step)

    def _translate(self, delta: np.ndarray, corners: bool = False) -> bool:
        """Move by ``delta`` (ground plane), else slide along its larger then its smaller axis
        component (a wall); with ``corners``, then along ``delta`` turned 45 degrees either way, scaled
        by cos 45 (a corner met head-on, which no axis slide gets past). Returns whether the full move
        was blocked."""
        p = self._state.position
        g = self.grid
        candidates = [delta]
        axes = [np.array([delta[0], 0.0]), np.array([0.0, delta[1]])]
        candidates += sorted(axes, key=lambda v: -abs(v).sum())
        if corners:
            half = math.sqrt(0.5)
            candidates += [half * np.array([half * delta[0] - sign * half * delta[1],
                                            sign * half * delta[0] + half * delta[1]]) for sign in (1.0, -1.0)]
        for k, dv in enumerate(candidates):
            if np.abs(dv).sum() < 1e-9:
                continue
            target = p + dv
            if g.is_free(target) and g.is_free(p + 0.5 * dv):
                self._path_length += float(np.linalg.norm(dv))
                self._state.position = target
                return k > 0
        return bool(np.abs(delta).sum() >= 1e-9)

    def move_continuous(self, forward: float, turn: float, lateral: float = 0.0,
                        observe: bool = False) -> tuple[dict[str, Any] | None, dict[str, Any]]:
        """Midpoint-heading integration of one small motion; a blocked translation slides along the
        obstacle (``_slide``). ``trajectory`` gains the new position; ``steps`` is unchanged."""
        if self._episode is None:
            raise RuntimeError("call reset() before move_continuous()")
        if not all(math.isfinite(v) for v in (forward, turn, lateral)):
            raise ValueError(f"move_continuous: forward={forward}, turn={turn}, lateral={lateral} must be finite")
        mid = self._state.heading + 0.5 * turn
        c, s = math.cos(mid), math.sin(mid)
        collided = self._slide(np.array([c * forward - s * lateral, s * forward + c * lateral]))
        self._state.heading = geometry.wrap_angle(self._state.heading + turn)
        self._positions.append(self._state.position.copy())
        d = self._goal_distance(self._state.position)
        self._oracle = self._oracle or d < self.success_distance
        return (self._observe() if observe else None), self._info(d, collided)

    def _slide(self, delta: np.ndarray) -> bool:
        """A small continuous translation against the navigation grid: ``delta`` if free, else its part
        along the obstacle (``delta`` less its component into the obstacle, whose outward normal is
        ``_obstacle_normal``: the edge the 5 cm cells' staircase outline approximates), else that part's
        larger then smaller axis component (which step along the staircase cell by cell), else the
        forward step's slides (``_translate`` with corners). Never longer than ``delta``; returns
        whether the full move was blocked."""
        if np.abs(delta).sum() < 1e-9:
            return False
        if self._try_move(delta):
            return False
        normal = self._obstacle_normal(self._state.position)
        into = float(delta @ normal) if normal is not None else 0.0
        if into < 0.0:
            along = delta - into * normal
            axes = sorted([np.array([along[0], 0.0]), np.array([0.0, along[1]])], key=lambda v: -abs(v).sum())
            for dv in (along, *axes):
                if np.abs(dv).sum() >= 1e-9 and self._try_move(dv):
                    return True
        self._translate(delta, corners=True)
        return True

    def _try_move(self, delta: np.ndarray) -> bool:
        """Move by ``delta`` when its end and its midpoint are free."""
        p = self._state.position
        g = self.grid
        target = p + delta
        if not (g.is_free(target) and g.is_free(p + 0.5 * delta)):
            return False
        self._path_length += float(np.linalg.norm(delta))
        self._state.position = target
        return True

    def _obstacle_normal(self, xy: np.ndarray, radius_cells: int = SLIDE_NORMAL_CELLS) -> np.ndarray | None:
        """Unit vector away from the blocked cells within ``radius_cells`` of ``xy`` (each weighted by
        how much nearer than the radius it is; cells off the grid count as blocked): the outward
        normal of the obstacle edge there, smooth across the staircase of cells. ``None`` in the open."""
        g = self.grid
        i0, j0 = g.cell(xy)
        offsets = np.arange(-radius_cells, radius_cells + 1)
        ii, jj = np.meshgrid(i0 + offsets, j0 + offsets, indexing="ij")
        h, w = g.shape
        inside = (ii >= 0) & (ii < h) & (jj >= 0) & (jj < w)
        blocked = ~inside
        blocked[inside] = ~g.free[ii[inside], jj[inside]]
        centres = np.stack([g.origin[0] + jj * g.res, g.origin[1] + ii * g.res], axis=-1)
        away = (np.asarray(xy, dtype=np.float64)[:2] - centres)[blocked]
        dist = np.linalg.norm(away, axis=1)
        weight = np.clip(radius_cells * g.res - dist, 0.0, None) / np.maximum(dist, 1e-9)
        normal = (away * weight[:, None]).sum(axis=0)
        norm = float(np.linalg.norm(normal))
        return normal / norm if norm > 1e-9 else None

    def _episode_metrics(self) -> dict[str, float]:
        """The evaluation's own metrics (``rollout.score_episode``): against the episode's dense expert
        locations (``info["gt_locations"]``) when it has them, else its reference path."""
        from decovln.core.rollout import score_episode

        return score_episode(self._episode, self.trajectory, self, self._stopped, self._steps)

    def _goal_distance(self, xy: Sequence[float]) -> float:
        """Geodesic distance to the episode goal (its field is held for the whole episode)."""
        return self.grid.lookup(self._goal_field, xy)

    def set_agent_state(self, state: AgentState) -> dict[str, Any]:
        if self._episode is None:
            raise RuntimeError("set_agent_state needs an episode: call reset() first")
        xy = np.asarray(state.position, dtype=np.float64)[:2]
        if not self.grid.is_free(xy):
            raise ValueError(f"set_agent_state: position {xy.tolist()} is not free in scene {self._scene_id}")
        self._state = AgentState(xy.copy(), geometry.wrap_angle(float(state.heading)))
        d = self._goal_distance(xy)
        self._oracle = self._oracle or d < self.success_distance
        return self._observe()

    # ------------------------------------------------------------------ observations
    def set_observations(self, render: bool) -> None:
        self._observing = bool(render)  # (render_observations=False stays blind whatever is asked)

    def render_frame(self, state: AgentState) -> dict[str, np.ndarray]:
        self._current()
        return self.renderer.render(np.asarray(state.position), float(state.heading), segmentation=True)

    def _observe(self) -> dict[str, Any]:
        if self.render_observations and self._observing:
            frame = self.renderer.render(self._state.position, self._state.heading)
        else:
            space = self.observation_space
            frame = {"rgb": np.zeros(space["rgb"].shape, np.uint8), "depth": np.zeros(space["depth"].shape, np.float32)}
        x, y = self._state.position
        h = self._state.heading
        obs = {
            "rgb": frame["rgb"], "depth": frame["depth"],
            "pose": np.array([x, y, h], dtype=np.float32),
            "heading": np.array([h], dtype=np.float32),
            "step": min(self._steps, self.max_steps),
        }
        self._last_obs = obs
        return obs

    def _info(self, distance: float, collided: bool) -> dict[str, Any]:
        return {
            "episode_id": self._episode.episode_id if self._episode else "",
            "distance_to_goal": float(distance),
            "path_length": self._path_length,
            "collided": bool(collided),
            "stopped": self._stopped,
            "success": bool(self._stopped and distance < self.success_distance),
            "oracle_success": bool(self._oracle),
            "steps": self._steps,
            "position": self._state.position.copy(),
        }

    def render(self):
        if self.render_mode == "rgb_array" and self._last_obs is not None:
            return self._last_obs["rgb"].copy()
        return None

    def close(self) -> None:
        self.renderer.close()


def build_navgrid(spec: HouseSpec, resolution: float, agent_radius: float, cache_size: int = 128) -> NavGrid:
    """Walls and furniture footprints rasterised, inflated by the agent radius."""
    boxes = [b for _, b in wall_boxes(spec)]
    for o in spec.objects:
        (cx, cy), (sx, sy, _) = o.position, o.size
        boxes.append((cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2))
    blocked, origin = rasterize(boxes, spec.bounds, resolution)
    return NavGrid(blocked, origin, resolution, agent_radius, cache_size)


if "DecoVLN/Houses-v0" not in gym.registry:
    gym.register(id="DecoVLN/Houses-v0", entry_point="decovln.plugins.simulators.houses.env:HousesEnv")
