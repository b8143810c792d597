"""bevnav: robot navigation from 3D point clouds in bird's-eye view.

Quick start::

    import bevnav
    env = bevnav.make_env("square", pedestrians=0, seed=0)
    obs, info = env.reset()
"""

__version__ = "0.1.0"

from bevnav.envs import make_env, make_vec_env  # noqa: E402
from bevnav.errors import BevnavError, ScenarioError  # noqa: E402

__all__ = ["make_env", "make_vec_env", "BevnavError", "ScenarioError", "__version__"]
