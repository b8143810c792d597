"""Deployment without the simulator: a real cloud -> the env's observation (numpy), policy
runners (torch checkpoint, ONNX, a scripted goal seeker) and the ONNX export.

Nothing here imports ROS; :mod:`bevnav.ros` wires these pieces to topics.
"""

from bevnav.deploy.cloud import CloudConfig, camera_to_base, parse_pose, prepare_cloud

__all__ = ["CloudConfig", "camera_to_base", "parse_pose", "prepare_cloud"]
