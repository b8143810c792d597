"""``RosNavEnv``: a Gymnasium env over ROS topics, for training or evaluating in Gazebo.

Observation, action and reward are :class:`bevnav.envs.NavEnv`'s, built by the same functions
as the ROS node: the cloud through :func:`bevnav.deploy.cloud.prepare_cloud`, the goal
through :func:`bevnav.robot.body.goal_observation` from odometry, ``prev_action`` = the last
commanded (v, w), reward :func:`bevnav.envs.core.eq1_reward` (paper eq. 1).

* ``step(a)`` publishes the Twist of ``a``, waits ``control_period`` s (0.1, the env's), then
  for a cloud and an odometry message (and a collision flag) received after the Twist. With
  ``lockstep=True`` (a simulator that steps once per Twist, ``bevnav ros-sim --lockstep``) it
  does not wait the period, and publishes no Twist but the step's own: each one would be a
  step, so episodes and seeded resets replay exactly (``check_env``'s determinism checks pass).
  Otherwise a zero Twist is published when an episode ends and on ``close()``.
* ``reset()`` calls ``reset_service`` (``std_srvs/Empty``, e.g.
  ``/bevnav_sim/reset`` or Gazebo's ``/gazebo/reset_world``). When ``reset_params`` names a
  namespace, the episode's seed (drawn from the env's RNG) and ``options`` ``start`` / ``goal``
  are first set there as ``reset_seed`` / ``reset_start`` / ``reset_goal`` (``ros-sim`` reads
  them). The goal is ``options["goal"]``, else ``goal_sampler(np_random)``, else the next
  ``PoseStamped`` on ``goal_topic`` (``ros-sim`` publishes each episode's goal there); goals are
  in the odometry frame.
* ``history`` (a :class:`bevnav.robot.history.HistoryConfig`) appends past clouds to each
  observation's, moved into the current base_link with the odometry, as ``NavEnv(history=...)``
  does with the simulator's pose (a policy trained with ``--cloud-history``); forgotten at reset.
* Collisions come from ``collision_topic`` (``std_msgs/Bool``; ``ros-sim`` publishes
  ``/bevnav_sim/collision``; in Gazebo, a bumper or contact sensor republished as a Bool).
  With ``collision_topic=None`` no collision is detected (episodes end at the goal or the
  step limit).

ROS is imported when the env is built (not when :mod:`bevnav.envs` is); the process becomes
a ROS node (``node_name``, anonymous) unless it already is one.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from bevnav.deploy.cloud import CloudConfig, camera_to_base, parse_pose, prepare_cloud
from bevnav.envs.core import RewardConfig, check_actions, eq1_reward
from bevnav.errors import BevnavError
from bevnav.robot.body import action_to_velocity, goal_observation
from bevnav.robot.history import CloudHistory, HistoryConfig
from bevnav.ros.keeper import keep_subscribed, watch_subscriptions
from bevnav.ros.messages import CloudError, decode_pointcloud2, pose2d
from bevnav.ros.rosimport import check_topic, import_ros_messages, import_rospy
from bevnav.sim.world import RobotConfig


class _Latest:
    """The latest message of a topic and how many arrived (callbacks from rospy's threads)."""

    def __init__(self, cond: threading.Condition):
        self.cond, self.msg, self.count = cond, None, 0

    def __call__(self, msg) -> None:
        with self.cond:
            self.msg, self.count = msg, self.count + 1
            self.cond.notify_all()


class RosNavEnv(gym.Env):
    """Goal-driven navigation over ROS topics (see the module docstring for the protocol).

    Args:
        cloud_topic, odom_topic, cmd_topic, goal_topic: the node's topics (same defaults).
        reset_service: ``std_srvs/Empty`` service called by ``reset()``.
        reset_params: namespace for the reset parameters (``None``: set none).
        collision_topic: ``std_msgs/Bool`` collision flag, or ``None``.
        camera_pose: the cloud frame's pose in base_link, a 4 x 4 matrix or
            ``"x y z roll pitch yaw"`` (default: the D435 optical frame at (0, 0, 0.35)).
        control_period: s between a Twist and the observation it is answered with.
        lockstep: the simulator steps once per Twist (no period, no extra zero Twists).
        max_steps: steps before truncation. ``robot``, ``reward``, ``cloud``: as the env's.
        goal_sampler: ``rng -> (x, y)`` picking each episode's goal (odometry frame).
        max_goal_distance: upper bound of the goal distance in the observation space.
        timeout: s to wait for a message or the reset service before raising BevnavError.
        history: past clouds to append to each observation's (``HistoryConfig``); None: none.
    """

    metadata = {"render_modes": []}

    def __init__(self, cloud_topic: str = "/camera/depth/points", odom_topic: str = "/odom",
                 cmd_topic: str = "/cmd_vel", goal_topic: str = "/move_base_simple/goal",
                 reset_service: str = "/bevnav_sim/reset", reset_params: str | None = "/bevnav_sim",
                 collision_topic: str | None = "/bevnav_sim/collision", camera_pose=None,
                 control_period: float = 0.1, lockstep: bool = False, max_steps: int = 500, robot: RobotConfig = RobotConfig(),
                 reward: RewardConfig = RewardConfig(), cloud: CloudConfig = CloudConfig(), goal_sampler=None,
                 max_goal_distance: float = 100.0, timeout: float = 5.0, node_name: str = "bevnav_env",
                 history: HistoryConfig | None = None):

        if max_steps < 1:
            raise ValueError(f"max_steps: must be >= 1, got {max_steps}")
        self.rospy = rospy = import_rospy()
        self.m = m = import_ros_messages()
        for name, what in ((cloud_topic, "cloud_topic"), (odom_topic, "odom_topic"), (cmd_topic, "cmd_topic"),
                           (goal_topic, "goal_topic"), (reset_service, "reset_service")):
            check_topic(name, what)
        if collision_topic is not None:
            check_topic(collision_topic, "collision_topic")
        if camera_pose is None:
            camera_pose = camera_to_base()
        self.to_base = parse_pose(camera_pose) if isinstance(camera_pose, str) else np.asarray(camera_pose, float)
        self.robot, self.reward_cfg, self.cloud_cfg = robot, reward, cloud
        self.lockstep = lockstep
        self.control_period, self.max_steps, self.timeout = control_period, int(max_steps), timeout
        self.reset_service, self.reset_params, self.goal_sampler = reset_service, reset_params, goal_sampler
        self.goal_topic = goal_topic
        self._history = CloudHistory(1, cloud.num_points, history) if history else None
        lim = 2.0 * cloud.max_range
        n = history.size(cloud.num_points) if history else cloud.num_points
        self.observation_space = spaces.Dict({
            "points": spaces.Box(-lim, lim, (n, 3), np.float32),
            "goal": spaces.Box(np.array([0.0, -math.pi], np.float32),
                               np.array([max_goal_distance, math.pi], np.float32), dtype=np.float32),
            "prev_action": spaces.Box(np.array([0.0, -robot.max_w], np.float32),
                                      np.array([robot.max_v, robot.max_w], np.float32), dtype=np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)

        if not rospy.core.is_initialized():
            rospy.init_node(node_name, anonymous=True, disable_signals=True)
        self._cond = threading.Condition()
        self._cloud, self._odom = _Latest(self._cond), _Latest(self._cond)
        self._goal_msg = _Latest(self._cond)
        self._collision = _Latest(self._cond) if collision_topic else None
        self._subs = [keep_subscribed(rospy, cloud_topic, m.sensor.PointCloud2, self._cloud, queue_size=1,
                                      buff_size=2**24),
                      keep_subscribed(rospy, odom_topic, m.nav.Odometry, self._odom, queue_size=1),
                      keep_subscribed(rospy, goal_topic, m.geometry.PoseStamped, self._goal_msg, queue_size=1)]
        if self._collision is not None:
            self._subs.append(keep_subscribed(rospy, collision_topic, m.std.Bool, self._collision, queue_size=1))
        self._keeper_timer = watch_subscriptions(rospy, self._subs)
        self._cmd = rospy.Publisher(cmd_topic, m.geometry.Twist, queue_size=1)
        self._goal_pub = rospy.Publisher(goal_topic, m.geometry.PoseStamped, queue_size=1, latch=True)
        self._needs_reset = True
        self.goal = np.zeros(2)
        self.prev = np.zeros(2)
        self._wait_for_connections()

    # --- plumbing -----------------------------------------------------------------------
    def _wait_for_connections(self) -> None:
        """Wait (up to ``timeout``) until something listens to our Twists and publishes odometry,
        so the first reset's messages are not lost to a connection still being set up."""
        end = time.monotonic() + self.timeout
        while time.monotonic() < end:
            if self._cmd.get_num_connections() > 0 and self._subs[1].sub.get_num_connections() > 0:
                return
            time.sleep(0.02)

    def _publish_twist(self, v: float, w: float) -> None:
        t = self.m.geometry.Twist()
        t.linear.x, t.angular.z = float(v), float(w)
        self._cmd.publish(t)

    def _counts(self) -> dict:
        subs = {"cloud": self._cloud, "odom": self._odom}
        if self._collision is not None:
            subs["collision"] = self._collision
        return {k: s.count for k, s in subs.items()}

    def _wait(self, after: dict, extra=None) -> None:
        """Wait until every topic of ``after`` has a message newer than its count there."""
        subs = {"cloud": self._cloud, "odom": self._odom, "collision": self._collision, "goal": self._goal_msg}
        need = dict(after, **(extra or {}))
        end = time.monotonic() + self.timeout
        with self._cond:
            while True:
                late = [k for k, c in need.items() if subs[k].count <= c]
                if not late:
                    return
                left = end - time.monotonic()
                if left <= 0 or self.rospy.is_shutdown():
                    raise BevnavError(f"RosNavEnv: no message on {', '.join(late)} within {self.timeout:g} s")
                self._cond.wait(min(left, 0.1))

    def _observe(self) -> dict[str, np.ndarray]:
        with self._cond:
            cloud_msg, odom_msg = self._cloud.msg, self._odom.msg
        try:
            pts = decode_pointcloud2(cloud_msg)
        except CloudError as exc:
            self.rospy.logwarn_throttle(2.0, f"RosNavEnv: malformed cloud ({exc}): treated as empty")
            pts = np.zeros((0, 3))
        self.pose = np.array(pose2d(odom_msg.pose.pose))
        points = prepare_cloud(pts, self.to_base, self.np_random, self.cloud_cfg)
        if self._history is not None:  # this step's cloud, then the past ones in its frame
            points = self._history(points[None], self.pose[None], np.zeros(1, np.int64))[0]
        return {"points": points, "goal": goal_observation(self.pose, self.goal)[0], "prev_action": self.prev.astype(np.float32)}

    # --- Gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"start", "goal"}
        if unknown:
            raise ValueError(f"options: unknown keys {sorted(unknown)} (expected 'start', 'goal')")
        rospy = self.rospy
        goal = options.get("goal")
        if goal is None and self.goal_sampler is not None:
            goal = self.goal_sampler(self.np_random)
        if self.reset_params:
            ns = self.reset_params.rstrip("/")
            rospy.set_param(f"{ns}/reset_seed", int(self.np_random.integers(2**31 - 1)))
            if options.get("start") is not None:
                rospy.set_param(f"{ns}/reset_start", [float(v) for v in options["start"]])
            if goal is not None:
                rospy.set_param(f"{ns}/reset_goal", [float(v) for v in goal])
        before = self._counts()
        goal_before = self._goal_msg.count
        try:
            rospy.wait_for_service(self.reset_service, timeout=self.timeout)
            rospy.ServiceProxy(self.reset_service, self.m.srv.Empty)()
        except (rospy.ROSException, rospy.ServiceException) as exc:
            raise BevnavError(f"RosNavEnv: reset service {self.reset_service} failed ({exc})") from None
        if goal is None:
            self._wait(before, {"goal": goal_before})
            p = self._goal_msg.msg.pose.position
            goal = (p.x, p.y)
        else:
            self._wait(before)
            g = self.m.geometry.PoseStamped()
            g.header.stamp = rospy.Time.now()
            g.pose.position.x, g.pose.position.y = float(goal[0]), float(goal[1])
            g.pose.orientation.w = 1.0
            self._goal_pub.publish(g)
        self.goal = np.asarray(goal, np.float64)
        self.prev = np.zeros(2)
        self.steps, self.path_length = 0, 0.0
        if self._history is not None:
            self._history.reset([0])
        obs = self._observe()
        self.prev_dist = float(obs["goal"][0])
        self._needs_reset = False
        info = {"is_success": False, "collision": False, "timeout": False, "path_length": 0.0, "time": 0.0}
        return obs, info

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("step() called before reset() or after the episode ended; call reset()")
        a = check_actions(action, 1)[0]
        v, w = action_to_velocity(a, self.robot.max_v, self.robot.max_w)
        before = self._counts()
        t0 = time.monotonic()
        self._publish_twist(v, w)
        if self.control_period > 0 and not self.lockstep:
            time.sleep(max(0.0, t0 + self.control_period - time.monotonic()))
        self._wait(before)
        self.prev = np.array([v, w])
        old = self.pose[:2].copy()
        obs = self._observe()
        self.path_length += float(np.hypot(*(self.pose[:2] - old)))
        collided = bool(self._collision.msg.data) if self._collision is not None else False
        dist = float(obs["goal"][0])
        reward, success, collision = eq1_reward(v, w, dist, self.prev_dist, collided, self.reward_cfg)
        self.prev_dist = dist
        self.steps += 1
        terminated = bool(success or collision)
        truncated = not terminated and self.steps >= self.max_steps
        if terminated or truncated:
            if not self.lockstep:
                self._publish_twist(0.0, 0.0)
            self._needs_reset = True
        info = {"is_success": bool(success), "collision": bool(collision), "timeout": truncated,
                "path_length": self.path_length, "time": self.steps * self.robot.dt}
        return obs, float(reward), terminated, truncated, info

    def close(self):
        if getattr(self, "_subs", None):
            if not self.lockstep:
                self._publish_twist(0.0, 0.0)
            self._keeper_timer.shutdown()
            for s in self._subs:
                s.close()
            self._cmd.unregister()
            self._goal_pub.unregister()
            self._subs = []
