"""``NavVecEnv``: N worlds stepped in one batched call (numba kernels over all envs at once)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from bevnav.envs.core import INFO_KEYS, NavCore, check_actions, noise_streams
from bevnav.task import EnvSpec, env_spec

_MODES = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP}


class NavVecEnv(VectorEnv):
    """A vector of navigation envs sharing one :class:`BatchedWorld`.

    Env ``i`` has its own generator, seeded with ``seed + i`` on ``reset(seed=seed)``, so the
    vector behaves exactly like N :class:`NavEnv` seeded ``seed + i`` given the same actions.
    Episodes (start, goal, boxes, pedestrians) come from that generator, sensor noise from a
    child of it (:func:`~bevnav.envs.core.noise_streams`), so env ``i``'s k-th episode is the
    same whatever the policy did in the episodes before it.
    Autoreset follows Gymnasium: ``"next_step"`` (default; the step after an episode ends resets
    that env and returns its first observation, reward 0) or ``"same_step"`` (reset at once;
    the last observation is in ``info["final_obs"]`` and its info in ``info["final_info"]``).
    ``spec`` and its keyword changes: as :class:`~bevnav.envs.nav_env.NavEnv`'s.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, spec: EnvSpec | str = "square", *, num_envs: int = 1, autoreset_mode: str = "next_step",
                 render_mode: str | None = None, seed: int | None = None, **changes):
        if num_envs < 1:
            raise ValueError(f"num_envs: must be >= 1, got {num_envs}")
        if autoreset_mode not in _MODES:
            raise ValueError(f"autoreset_mode: expected one of {list(_MODES)}, got {autoreset_mode!r}")
        self.num_envs = int(num_envs)
        self.env_spec = env_spec(spec, **changes)
        self.core = NavCore(self.env_spec, self.num_envs)
        self.world = self.core.world
        self.single_observation_space = self.core.observation_space()
        self.single_action_space = self.core.action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.autoreset_mode = _MODES[autoreset_mode]
        self.metadata = dict(self.metadata, autoreset_mode=self.autoreset_mode)
        self.render_mode = render_mode
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._noise = noise_streams(self._rngs)
        self._first_seed = seed
        self._done = np.zeros(self.num_envs, bool)
        self._started = False
        self._last_obs = None
        self._renderer = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        if seed is None and self._first_seed is not None:
            seed = self._first_seed
        self._first_seed = None
        if seed is not None:
            seeds = list(seed) if isinstance(seed, (list, tuple)) else [seed + i for i in range(self.num_envs)]
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed: expected {self.num_envs} seeds, got {len(seeds)}")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
            self._noise = noise_streams(self._rngs)
        ids = np.arange(self.num_envs)
        self.core.reset_envs(ids, self._rngs)
        self._done[:] = False
        self._started = True
        obs = self._observe()
        info = self._mask(self.core.reset_info())
        return obs, info

    def reseed_env(self, e: int, seed: int) -> None:
        """Env ``e`` draws its next episode and noise as a new env seeded ``seed`` would (a world
        set hands an env that finished its world the next one)."""
        self._rngs[e] = seeding.np_random(seed)[0]
        self._noise[e] = noise_streams([self._rngs[e]])[0]

    def _observe(self):
        obs = self.core.observe(self._noise)
        self._last_obs = obs
        return obs

    def _mask(self, info: dict) -> dict:
        out = dict(info)
        for k in info:
            out["_" + k] = np.ones(self.num_envs, bool)
        return out

    def step(self, actions):
        if not self._started:
            raise RuntimeError("step() called before reset()")
        a = check_actions(actions, self.num_envs)
        E = self.num_envs
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            resetting = self._done.copy()
            if resetting.any():
                self.core.reset_envs(np.flatnonzero(resetting), self._rngs)
            reward, term, trunc, info = self.core.step(a, ~resetting)
            obs = self._observe()
            self._done = term | trunc
            return obs, reward, term, trunc, self._mask(info)
        # SAME_STEP: step all, observe, then reset the finished envs and observe them again
        reward, term, trunc, info = self.core.step(a)
        obs = self._observe()
        done = term | trunc
        info = self._mask(info)
        if done.any():
            ids = np.flatnonzero(done)
            info["final_obs"] = np.array([None] * E, dtype=object)
            info["final_info"] = np.array([None] * E, dtype=object)
            for e in ids:
                info["final_obs"][e] = {k: v[e].copy() for k, v in obs.items()}
                info["final_info"][e] = {k: info[k][e] for k in INFO_KEYS}
            info["_final_obs"] = done.copy()
            info["_final_info"] = done.copy()
            self.core.reset_envs(ids, self._rngs)
            # a fresh observation for the reset envs; every env draws its noise from its own stream
            fresh = self.core.observe(self._noise, ids)
            for k in obs:
                obs[k][ids] = fresh[k]
            self._last_obs = obs
        return obs, reward, term, trunc, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return tuple(self.render_env(e) for e in range(self.num_envs))

    def render_env(self, e: int):
        """The frame of env ``e`` alone (top-down view beside its cloud), whatever the render mode."""
        from bevnav.sim.render import Renderer  # matplotlib, only when frames are asked for

        if self._renderer is not None and self._renderer.scenario is not self.world.scenarios[e]:
            self._renderer.close()  # env e plays in another world than the one drawn (EnvSpec.new_world_every)
            self._renderer = None
        if self._renderer is None:
            self._renderer = Renderer(self.world, scenario=self.world.scenarios[e])
        pts = self._last_obs["points"][e] if self._last_obs is not None else None
        return self._renderer.draw(e, pts, self.core.trajectories[e])

    def close_extras(self, **kwargs):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
