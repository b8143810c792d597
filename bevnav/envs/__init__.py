"""Gymnasium environments: ``NavEnv`` (one world) and ``NavVecEnv`` (N worlds stepped in one batch)."""

from bevnav.envs.core import RewardConfig
from bevnav.envs.nav_env import NavEnv
from bevnav.envs.vec_env import NavVecEnv

__all__ = ["NavEnv", "NavVecEnv", "RewardConfig", "RosNavEnv", "make_env", "make_vec_env"]


def __getattr__(name: str):
    """``RosNavEnv`` on first use: importing it imports ROS, which the core package never does."""
    if name == "RosNavEnv":
        from bevnav.ros.env import RosNavEnv

        return RosNavEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
    if "bevnav/Ros-v0" not in gym.registry:  # the entry point (and so rospy) loads on gym.make only
        gym.register(id="bevnav/Ros-v0", entry_point="bevnav.ros.env:RosNavEnv", max_episode_steps=None,
                     nondeterministic=True)


_register()
