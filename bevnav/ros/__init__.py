"""ROS 1 deployment: ``bevnav ros-node`` (a policy drives a robot), ``bevnav ros-sim`` (the
simulator as a ROS node) and :class:`bevnav.ros.env.RosNavEnv` (a Gymnasium env over topics).

ROS is optional: importing :mod:`bevnav` or this package imports no rospy. The modules that
talk to ROS import it when called, through :func:`bevnav.ros.rosimport.import_rospy` (which
finds Debian's ROS packages from a virtual environment). :mod:`bevnav.ros.messages`,
:mod:`bevnav.ros.tf` and the ``*Core`` classes run without ROS.
"""
