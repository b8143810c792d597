"""bevnav: robot navigation from 3D point clouds in bird's-eye view.

Quick start::

    import bevnav
    env = bevnav.make_env("square", pedestrians=0, seed=0)
    obs, info = env.reset()
    spec = bevnav.EnvSpec("lobby", pedestrians=20, collision="footprint")  # the task as data
    env = bevnav.make_vec_env(spec, num_envs=8, seed=0)

``import bevnav`` loads nothing heavy: ``make_env`` and ``make_vec_env`` import the simulator
and gymnasium when first used, so the robot side (:mod:`bevnav.deploy`, ``bevnav ros-node``)
runs without them.
"""

__version__ = "0.1.0"

from bevnav.errors import BevnavError, ScenarioError  # noqa: E402

__all__ = ["EnvSpec", "make_env", "make_vec_env", "BevnavError", "ScenarioError", "__version__"]


def __getattr__(name: str):  # PEP 562: the env constructors on first use
    if name in ("make_env", "make_vec_env"):
        from bevnav import envs

        return getattr(envs, name)
    if name == "EnvSpec":  # light: bevnav.task imports the robot layer only
        from bevnav.task import EnvSpec

        return EnvSpec
    raise AttributeError(f"module 'bevnav' has no attribute {name!r}")
