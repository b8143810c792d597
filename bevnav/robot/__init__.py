"""What the simulator and the robot share, in numpy alone: the body (size, collision models,
kinematics, frames, the action map), the sensors as data and the past-cloud memory.

Nothing here imports the simulator, numba, gymnasium or torch, so the robot side
(:mod:`bevnav.deploy`, ``bevnav ros-node``) can stand on it alone.
"""

from bevnav.robot.body import (COLLISION_MODELS, P3DX_FOOTPRINT, RobotConfig, action_to_velocity, goal_observation,
                               goal_polar, robot_config, to_base, to_world, velocity_to_action)
from bevnav.robot.history import CloudHistory, HistoryConfig, history_config
from bevnav.robot.sensors import D435, SENSORS, VLP16, SensorConfig, get_sensor

__all__ = ["COLLISION_MODELS", "CloudHistory", "D435", "HistoryConfig", "P3DX_FOOTPRINT", "RobotConfig", "SENSORS",
           "SensorConfig", "VLP16", "action_to_velocity", "get_sensor", "goal_observation", "goal_polar",
           "history_config", "robot_config", "to_base", "to_world", "velocity_to_action"]
