"""The embedded simulator: 2.5D prism worlds, a depth camera / lidar, a social-force crowd.

Pipeline: scenario TOML -> :class:`BatchedWorld` (robots, random boxes, crowd) -> :class:`Sensor`
(exact ray casts) -> base_link point clouds. The Gymnasium layer lives in :mod:`bevnav.envs`.
"""

from bevnav.sim.crowd import Crowd, SocialForceParams
from bevnav.sim.scenario import Scenario, load_scenario, select_pedestrians
from bevnav.sim.sensors import D435, SENSORS, VLP16, Sensor, SensorConfig
from bevnav.sim.world import BatchedWorld, RobotConfig

__all__ = ["BatchedWorld", "Crowd", "D435", "RobotConfig", "SENSORS", "Scenario", "Sensor", "SensorConfig",
           "SocialForceParams", "VLP16", "load_scenario", "select_pedestrians"]
