"""Gymnasium environments: ``NavEnv`` (one world) and ``NavVecEnv`` (N worlds stepped in one batch)."""

from bevnav.envs.core import RewardConfig
from bevnav.envs.nav_env import NavEnv
from bevnav.envs.vec_env import NavVecEnv

__all__ = ["NavEnv", "NavVecEnv", "RewardConfig", "make_env", "make_vec_env"]


def make_env(world="square", pedestrians: int = 0, sensor="d435", depth_image: bool = False, max_steps: int = 500,
             seed: int | None = None, render_mode: str | None = None, **kwargs) -> NavEnv:
    """A single navigation env. ``seed`` seeds its first ``reset()`` (later resets continue the stream)."""
    return NavEnv(world=world, pedestrians=pedestrians, sensor=sensor, depth_image=depth_image, max_steps=max_steps,
                  render_mode=render_mode, seed=seed, **kwargs)


def make_vec_env(world="square", pedestrians: int = 0, sensor="d435", depth_image: bool = False,
                 max_steps: int = 500, seed: int | None = None, num_envs: int = 1, autoreset_mode="next_step",
                 render_mode: str | None = None, **kwargs) -> NavVecEnv:
    """N worlds stepped in one batched call; env i is seeded with ``seed + i``."""
    return NavVecEnv(num_envs=num_envs, world=world, pedestrians=pedestrians, sensor=sensor, depth_image=depth_image,
                     max_steps=max_steps, autoreset_mode=autoreset_mode, render_mode=render_mode, seed=seed, **kwargs)


def _register() -> None:
    import gymnasium as gym

    for env_id, world in (("bevnav/Square-v0", "square"), ("bevnav/Lobby-v0", "lobby")):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="bevnav.envs.nav_env:NavEnv", kwargs={"world": world},
                         max_episode_steps=None)


_register()
