"""``NavEnv``: one robot in one world, as a Gymnasium env (a batch of one ``BatchedWorld``)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from bevnav.envs.core import NavCore, check_actions, noise_streams
from bevnav.task import EnvSpec, env_spec


class NavEnv(gym.Env):
    """Goal-driven map-less navigation from a depth-camera point cloud.

    Args:
        spec: the task (:class:`bevnav.task.EnvSpec`: world, pedestrians, sensor, collision model,
            episode limit, reward weights, past clouds), or a world name or path; keyword
            arguments named as EnvSpec's fields change it (``NavEnv("lobby", pedestrians=20)``).
        seed: seeds the first ``reset()`` called without a seed (later resets continue the stream).
            Episodes come from the env's ``np_random``, sensor noise from a child stream of it, so
            the k-th episode after a seeded reset does not depend on the actions taken before it.
        render_mode: ``None`` or ``"rgb_array"`` (top-down view beside the cloud seen from above).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, spec: EnvSpec | str = "square", *, render_mode: str | None = None, seed: int | None = None,
                 **changes):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.env_spec = env_spec(spec, **changes)  # (gym.Env.spec is the registry's entry)
        self.core = NavCore(self.env_spec, 1)
        self.world = self.core.world
        self.observation_space = self.core.observation_space()
        self.action_space = self.core.action_space()
        self._needs_reset = True
        self._last_obs = None
        self._renderer = None
        self._first_seed = seed
        self._noise = None  # the sensor-noise stream, spawned from np_random on a seeded reset

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode. ``options={"start": (x, y, yaw), "goal": (x, y)}`` fixes either part
        (the rest, random boxes and pedestrians included, is still drawn from the env's RNG)."""
        if seed is None and self._first_seed is not None:
            seed = self._first_seed
        self._first_seed = None
        super().reset(seed=seed)
        if seed is not None or self._noise is None:
            self._noise = noise_streams([self.np_random])
        self.core.reset_envs([0], [self.np_random], options)
        self._needs_reset = False
        obs = self._obs()
        return obs, _first(self.core.reset_info())

    def _obs(self):
        obs = {k: v[0] for k, v in self.core.observe(self._noise).items()}
        self._last_obs = obs
        return obs

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("step() called before reset() or after the episode ended; call reset()")
        a = check_actions(action, 1)  # raises before any state changes
        reward, terminated, truncated, info = self.core.step(a)
        obs = self._obs()
        info = _first(info)
        self._needs_reset = bool(terminated[0] or truncated[0])
        return obs, float(reward[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from bevnav.sim.render import Renderer  # matplotlib, only when frames are asked for

        if self._renderer is not None and self._renderer.scenario is not self.world.scenarios[0]:
            self._renderer.close()  # a new world since the last frame (EnvSpec.new_world_every)
            self._renderer = None
        if self._renderer is None:
            self._renderer = Renderer(self.world)
        return self._renderer.draw(0, self._last_obs["points"] if self._last_obs is not None else None,
                                   self.core.trajectories[0])

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _first(info: dict[str, np.ndarray]) -> dict[str, Any]:
    """Env 0's entries of a batched info dict, as Python scalars."""
    return {k: (bool(v[0]) if v.dtype == bool else float(v[0])) for k, v in info.items()}
