"""Episode logic shared by the single and the vector env, on batches of E worlds.

Action, observation and reward follow DESIGN.md:

* action ``a`` in [-1, 1]^2 -> linear ``v = (a0 + 1) / 2 * max_v``, angular ``w = a1 * max_w``;
* observation ``points`` (N, 3) base_link cloud (followed by past clouds with ``history``:
  :mod:`bevnav.robot.history`), ``goal`` = (distance, heading error),
  ``prev_action`` = last (v, w), optional ``depth`` (H, W) metres (0 = no return);
* reward (paper eq. 1): ``+80`` when the goal distance < 0.2 m, else ``-100`` on collision,
  else ``v - |w| + (d_prev - d)``; goal and collision terminate, the step limit truncates.
  A collision is a negative clearance of the robot (:meth:`BatchedWorld.clearances`): its
  0.3 m disc, or its rectangle with ``RobotConfig.footprint``.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from gymnasium import spaces

from bevnav.errors import ScenarioError
from bevnav.robot.body import action_to_velocity, goal_observation, velocity_to_action  # noqa: F401 - re-exported
from bevnav.robot.history import CloudHistory
from bevnav.robot.paths import nearest_segment, point_along, remaining_length
from bevnav.sim.procedural import HELD_OUT, parse_proc_name
from bevnav.sim.scenario import load_scenario, world_members
from bevnav.sim.world import BatchedWorld
from bevnav.task import EnvSpec, RewardConfig  # noqa: F401 - RewardConfig re-exported


INFO_KEYS = ("is_success", "collision", "timeout", "path_length", "optimal_path_length",
             "min_obstacle_distance", "min_pedestrian_distance", "time")


#: with subgoals, the path is planned again once the robot is this far from it (m)
REPLAN_DISTANCE = 1.0


def eq1_reward(v, w, dist, prev_dist, collided, rc: RewardConfig, progress=None):
    """Paper eq. 1 on arrays: ``(reward, success, collision)``. Success (``dist < goal_radius``)
    wins over a collision in the same step; otherwise the shaping
    ``velocity_weight * (v - |w|) + progress_weight * (d_prev - d)``, less ``stall_penalty``
    while ``v < stall_speed``; ``progress`` replaces ``d_prev - d`` where given (with subgoals:
    the progress along the planned path)."""
    success = np.asarray(dist) < rc.goal_radius
    collision = ~success & np.asarray(collided, bool)
    progress = np.asarray(prev_dist) - np.asarray(dist) if progress is None else np.asarray(progress)
    shaping = rc.velocity_weight * (np.asarray(v) - np.abs(w)) + rc.progress_weight * progress
    if rc.stall_penalty:
        shaping = shaping - rc.stall_penalty * (np.asarray(v) < rc.stall_speed)
    reward = np.where(success, rc.goal_reward, np.where(collision, rc.collision_reward, shaping))
    return reward, success, collision


@functools.lru_cache(maxsize=16)
def _fixed_world(world: str):
    """A mix's world that is not procedural, loaded once per process (its episodes still differ)."""
    return load_scenario(world)


def noise_streams(rngs: list[np.random.Generator]) -> list[np.random.Generator]:
    """One sensor-noise generator per env, spawned from the env's episode generator.

    Episodes and noise must not share a stream: noise is drawn every step, so with one stream
    an env's next episode would depend on how long the policy took over the last one, and two
    policies evaluated "on the same seed" would meet different episodes after the first of
    each env. ``Generator.spawn`` leaves the parent's own draws untouched.
    """
    return [r.spawn(1)[0] for r in rngs]


#: draws of a new world with room for a run's pedestrians before giving up (lanes worlds hold 12
#: but for a crowded hall's fewer lanes: a handful of draws at most)
WORLD_DRAWS = 100


def next_world(world: str, rng: np.random.Generator, pedestrians: int = 0):
    """The next world of ``world``'s procedural family (``proc:FAMILY:SEED``), its seed drawn from
    ``rng`` below :data:`~bevnav.sim.procedural.HELD_OUT` (the test worlds' seeds); with
    ``pedestrians``, the next one with room for that many (worlds with fewer are drawn past).
    For a mix ``A+B+...`` (:func:`~bevnav.sim.scenario.world_members`) one of its worlds first,
    drawn uniformly from ``rng``: a procedural one as above, any other as it is."""
    if len(members := world_members(world)) > 1:
        world = members[int(rng.integers(len(members)))]
        if not world.startswith("proc:"):
            return _fixed_world(world)
    family, _ = parse_proc_name(world)
    for _ in range(WORLD_DRAWS):
        sc = load_scenario(f"proc:{family}:{int(rng.integers(HELD_OUT))}")
        if sc.max_pedestrians >= pedestrians:
            return sc
    raise ScenarioError(world, "pedestrians", f"no world of proc:{family} in {WORLD_DRAWS} draws holds {pedestrians}")


def check_actions(actions: np.ndarray, num_envs: int) -> np.ndarray:
    """(E, 2) float actions clipped to [-1, 1]; NaN/inf or a wrong shape raise ValueError."""
    a = np.asarray(actions, dtype=np.float64)
    if a.shape == (2,) and num_envs == 1:
        a = a[None]
    if a.shape != (num_envs, 2):
        raise ValueError(f"action: expected shape {(num_envs, 2) if num_envs > 1 else (2,)}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action: must be finite, got {a.tolist()}")
    return np.clip(a, -1.0, 1.0)


class NavCore:
    """Rewards, terminations and observations for ``num_envs`` copies of the task ``spec``
    (one :class:`BatchedWorld`)."""

    def __init__(self, spec: EnvSpec, num_envs: int = 1):
        self.spec = spec
        self.world = world = BatchedWorld(spec.world, num_envs, spec.pedestrians, spec.sensor, spec.robot())
        for member in world_members(spec.world)[1:]:  # a mix: a bad world fails now, not hours into a run
            if member.startswith("proc:"):
                parse_proc_name(member)
            else:
                _fixed_world(member)
        history = spec.history()
        self.history = None  # past clouds: a bevnav.robot.history.CloudHistory
        if history is not None:
            self.history = CloudHistory(world.num_envs, world.sensor.cfg.num_points, history)
        self.max_steps = spec.max_steps
        self.depth_image = spec.depth_image
        self.reward_cfg = spec.reward()
        E = world.num_envs
        self.episodes = np.zeros(E, np.int64)  # episodes each env has begun
        self.steps = np.zeros(E, np.int64)
        self.prev_dist = np.zeros(E)
        self.path_length = np.zeros(E)
        self.path_segment = np.zeros(E, np.int64)  # with subgoals: the planned path's segment each robot is on
        self.trajectories: list[list[tuple[float, float]]] = [[] for _ in range(E)]

    # ----------------------------------------------------------------------------------
    def observation_space(self) -> spaces.Dict:
        cfg = self.world.sensor.cfg
        r = self.world.robot
        lim = float(cfg.max_range) * 2
        x0, x1, y0, y1 = self.world.scenario.extent
        # with a new world every N episodes the worlds' sizes vary: a bound no family's world reaches
        diag = float(math.hypot(x1 - x0, y1 - y0)) if not self.spec.new_world_every else 100.0
        d = {
            "points": spaces.Box(-lim, lim, (self.history.cfg.size(cfg.num_points) if self.history else cfg.num_points,
                                             3), np.float32),
            "goal": spaces.Box(np.array([0.0, -math.pi], np.float32), np.array([diag, math.pi], np.float32),
                               dtype=np.float32),
            "prev_action": spaces.Box(np.array([0.0, -r.max_w], np.float32), np.array([r.max_v, r.max_w], np.float32),
                                      dtype=np.float32),
        }
        if self.depth_image:
            d["depth"] = spaces.Box(0.0, float(cfg.max_range) + 1.0, (cfg.rows, cfg.columns), np.float32)
        return spaces.Dict(d)

    @staticmethod
    def action_space() -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (2,), np.float32)

    # ----------------------------------------------------------------------------------
    def reset_envs(self, ids, rngs, options: dict | None = None) -> None:
        """Reset envs ``ids``; ``options`` may fix ``"start"`` (x, y, yaw) and ``"goal"`` (x, y)."""
        options = options or {}
        unknown = set(options) - {"start", "goal"}
        if unknown:
            raise ValueError(f"options: unknown keys {sorted(unknown)} (expected 'start', 'goal')")
        every = self.spec.new_world_every
        for e in ids:
            if every and self.episodes[e] % every == 0:
                self.world.set_scenario(int(e), next_world(self.spec.world, rngs[e], self.world.num_pedestrians))
            self.episodes[e] += 1
            self.world.reset_env(int(e), rngs[e], options.get("start"), options.get("goal"))
            if self.spec.subgoals:  # the path to follow keeps a margin from obstacles (SPL keeps the shortest)
                self.world.guide(int(e))
            self.steps[e] = 0
            self.path_length[e] = 0.0
            self.path_segment[e] = 0
            self.trajectories[e] = [tuple(self.world.pose[e, :2])]
        if self.history is not None:
            self.history.reset(ids)
        self.prev_dist[ids] = self.world.goal_polar()[ids, 0]

    def reset_info(self) -> dict[str, np.ndarray]:
        """The info of every env right after a reset (E,) arrays, keys :data:`INFO_KEYS`."""
        E = self.world.num_envs
        clear, ped = self.world.clearances()
        no = np.zeros(E, bool)
        return {"is_success": no, "collision": no.copy(), "timeout": no.copy(), "path_length": np.zeros(E),
                "optimal_path_length": self.world.optimal_path_length.copy(), "min_obstacle_distance": clear,
                "min_pedestrian_distance": ped, "time": np.zeros(E)}

    def observe(self, rngs, ids=None) -> dict[str, np.ndarray]:
        """Observations of all envs, or of ``ids`` only (batched); env e's sensor noise comes from rngs[e]."""
        w = self.world
        sel = np.arange(w.num_envs) if ids is None else np.asarray(ids)
        seeds = np.array([rngs[e].integers(2**62) for e in sel], np.int64)
        points, depth = w.observe(seeds, self.depth_image, None if ids is None else sel)
        if self.history is not None:
            points = self.history(points, w.pose[sel], sel)
        obs = {"points": points, "goal": goal_observation(w.pose[sel], self.targets(sel)),
               "prev_action": w.vel[sel].astype(np.float32)}
        if self.depth_image:
            obs["depth"] = depth
        return obs

    def targets(self, sel: np.ndarray) -> np.ndarray:
        """Where the policy of each env in ``sel`` is sent, ``(len(sel), 2)``: its goal, or with
        ``spec.subgoals`` the point that far along the path planned to it, re-planned from where
        the robot is once it strays :data:`REPLAN_DISTANCE` from that path, and never past a
        corner of the path that the robot cannot see past on the grid it was planned on."""
        w = self.world
        out = w.goal[sel].copy()
        if not self.spec.subgoals:
            return out
        for k, e in enumerate(sel):
            if w.paths[e] is None:
                continue
            xy = w.pose[e, :2]
            seg, off = nearest_segment(w.paths[e], xy, self.path_segment[e])
            if off > REPLAN_DISTANCE and (path := w.guide(e)) is not None:
                seg, _ = nearest_segment(path, xy)
            self.path_segment[e] = seg
            grid = w.path_grids[e]
            out[k] = point_along(w.paths[e], xy, seg, self.spec.subgoals, None if grid is None else grid.segment_free)
        return out

    def path_progress(self, old: np.ndarray, dist: np.ndarray, active: np.ndarray) -> np.ndarray:
        """(E,) how much nearer each robot came to its goal this step going along the path its
        subgoals follow (:func:`~bevnav.robot.paths.remaining_length` from ``old`` and from
        where it stands, on the same path), the straight-line progress (to ``dist``, this step's
        goal distances) where there is no path. Straight-line progress would punish the detour
        through a door that the subgoals lead."""
        w = self.world
        out = self.prev_dist - dist
        for e in np.flatnonzero(active):
            if w.paths[e] is not None:
                seg = self.path_segment[e]
                out[e] = remaining_length(w.paths[e], old[e], seg) - remaining_length(w.paths[e], w.pose[e, :2], seg)
        return out

    def step(self, actions: np.ndarray, active: np.ndarray | None = None):
        """Apply (E, 2) checked actions to the envs in ``active`` (all by default).

        Returns (reward, terminated, truncated, info) as (E,) arrays; inactive envs get zeros.
        """
        w, rc = self.world, self.reward_cfg
        E = w.num_envs
        active = np.ones(E, bool) if active is None else active
        v, om = action_to_velocity(actions, w.robot.max_v, w.robot.max_w)
        old = w.pose[:, :2].copy()
        w.step(v, om, active)
        moved = np.hypot(*(w.pose[:, :2] - old).T)
        dist = w.goal_polar()[:, 0]
        clear, ped = w.clearances()
        progress = self.path_progress(old, dist, active) if self.spec.subgoals else None
        reward, success, collision = eq1_reward(v, om, dist, self.prev_dist, clear < 0.0, rc, progress)
        success, collision = active & success, active & collision
        reward = np.where(active, reward, 0.0)
        self.steps += active
        self.path_length += np.where(active, moved, 0.0)
        self.prev_dist = np.where(active, dist, self.prev_dist)
        terminated = success | collision
        truncated = active & ~terminated & (self.steps >= self.max_steps)
        for e in np.flatnonzero(active):
            self.trajectories[e].append((float(w.pose[e, 0]), float(w.pose[e, 1])))
        info = {
            "is_success": success,
            "collision": collision,
            "timeout": truncated.copy(),
            "path_length": self.path_length.copy(),
            "optimal_path_length": w.optimal_path_length.copy(),
            "min_obstacle_distance": clear,
            "min_pedestrian_distance": ped,
            "time": self.steps * w.robot.dt,
        }
        return reward.astype(np.float64), terminated, truncated, info
