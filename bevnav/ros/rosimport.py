"""Import rospy from Debian's ROS packages into any Python 3.11, the venv's included.

Debian (bookworm) packages ROS 1 Noetic for its system Python:
``apt-get install python3-rospy python3-sensor-msgs python3-geometry-msgs python3-nav-msgs
python3-visualization-msgs python3-std-srvs python3-tf2-msgs ros-core`` installs the pure
Python modules (and a few C extensions built for CPython 3.11) into
``/usr/lib/python3/dist-packages``, which a virtual environment does not see.

When ``import rospy`` fails, :func:`import_rospy` appends that folder to the *end* of
``sys.path`` and tries again: rospy and its helpers (rospkg, catkin_pkg, genpy, the message
modules) are found there, while every package the venv has (numpy, torch, yaml, ...) still
wins, because the venv's site-packages come first. The venv must be a CPython 3.11 (the
Debian C extensions' ABI). Nothing in bevnav imports ROS at import time; only the ROS
commands and :class:`bevnav.ros.env.RosNavEnv` call this.
"""

from __future__ import annotations

import importlib
import sys

from bevnav.errors import BevnavError

DEBIAN_DIST_PACKAGES = "/usr/lib/python3/dist-packages"
APT_PACKAGES = ("python3-rospy python3-sensor-msgs python3-geometry-msgs python3-nav-msgs "
                "python3-visualization-msgs python3-std-srvs python3-tf2-msgs ros-core")


class RosUnavailable(BevnavError, ImportError):
    """rospy (or a message package) cannot be imported."""


def import_rospy():
    """``rospy``, after adding Debian's dist-packages to the end of ``sys.path`` if needed."""
    try:
        return importlib.import_module("rospy")
    except ImportError:
        pass
    if DEBIAN_DIST_PACKAGES not in sys.path:
        sys.path.append(DEBIAN_DIST_PACKAGES)
    try:
        return importlib.import_module("rospy")
    except ImportError as exc:
        raise RosUnavailable(f"ROS 1 is not installed ({exc}); on Debian: apt-get install {APT_PACKAGES}") from None


def import_ros_messages():
    """The message and service modules bevnav uses, as a namespace (rospy imported first)."""
    import_rospy()
    try:
        from types import SimpleNamespace

        import geometry_msgs.msg as geometry_msgs
        import nav_msgs.msg as nav_msgs
        import sensor_msgs.msg as sensor_msgs
        import std_msgs.msg as std_msgs
        import std_srvs.srv as std_srvs
        import visualization_msgs.msg as visualization_msgs
    except ImportError as exc:
        raise RosUnavailable(f"a ROS message package is missing ({exc}); on Debian: apt-get install "
                             f"{APT_PACKAGES}") from None
    try:
        import tf2_msgs.msg as tf2_msgs
    except ImportError:
        tf2_msgs = None  # optional: tf publishing / listening then stays off
    return SimpleNamespace(geometry=geometry_msgs, nav=nav_msgs, sensor=sensor_msgs, std=std_msgs,
                           srv=std_srvs, viz=visualization_msgs, tf2=tf2_msgs)


def check_topic(name: str, what: str) -> str:
    """A legal ROS graph name, or :class:`BevnavError` naming the parameter."""
    import_rospy()
    import rosgraph.names

    if not name or not rosgraph.names.is_legal_name(name):
        raise BevnavError(f"{what}: {name!r} is not a legal ROS name (letters, digits, _ and /, "
                          f"starting with a letter, / or ~)")
    return name


def check_frame(name: str, what: str) -> str:
    """A tf frame id: non-empty, no spaces."""
    if not name or any(c.isspace() for c in name):
        raise BevnavError(f"{what}: {name!r} is not a valid frame id")
    return name
