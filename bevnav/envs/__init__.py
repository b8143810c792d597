"""Gymnasium environments: ``NavEnv`` (one world) and ``NavVecEnv`` (N worlds stepped in one batch)."""

from bevnav.envs.core import RewardConfig
from bevnav.envs.nav_env import NavEnv
from bevnav.envs.vec_env import NavVecEnv
from bevnav.task import EnvSpec

__all__ = ["EnvSpec", "NavEnv", "NavVecEnv", "RewardConfig", "RosNavEnv", "make_env", "make_vec_env"]


def __getattr__(name: str):
    """``RosNavEnv`` on first use: importing it imports ROS, which the core package never does."""
    if name == "RosNavEnv":
        from bevnav.ros.env import RosNavEnv

        return RosNavEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def make_env(spec: EnvSpec | str = "square", *, seed: int | None = None, render_mode: str | None = None,
             **changes) -> NavEnv:
    """A single navigation env posing ``spec`` (an :class:`~bevnav.task.EnvSpec`, or a world name
    or path) with ``changes`` (EnvSpec fields, e.g. ``make_env("lobby", pedestrians=20)``).
    ``seed`` seeds its first ``reset()`` (later resets continue the stream)."""
    return NavEnv(spec, render_mode=render_mode, seed=seed, **changes)


def make_vec_env(spec: EnvSpec | str = "square", *, num_envs: int = 1, seed: int | None = None,
                 autoreset_mode="next_step", render_mode: str | None = None, **changes) -> NavVecEnv:
    """``num_envs`` copies of ``spec`` (as :func:`make_env`'s) stepped in one batched call; env i
    is seeded with ``seed + i``."""
    return NavVecEnv(spec, num_envs=num_envs, autoreset_mode=autoreset_mode, render_mode=render_mode, seed=seed,
                     **changes)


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
