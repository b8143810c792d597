"""``bevnav ros-sim``: the embedded simulator as a ROS node.

It publishes what a robot with a RealSense publishes: the camera's raw cloud as
``sensor_msgs/PointCloud2`` in the camera optical frame (every return of the 80 x 60 rays,
floor included, noise on the depth; the node does the filtering and sampling itself),
``nav_msgs/Odometry`` (odom -> base_link), tf (``/tf`` odom -> base_link, ``/tf_static``
base_link -> the camera frame) and the world as ``visualization_msgs/MarkerArray`` (walls,
boxes, pedestrians, goal) for rviz. It takes ``geometry_msgs/Twist`` on ``/cmd_vel``.

Two clocks: real time (``--rate 10``: one 0.1 s step every 0.1 s wall-clock, the last Twist
held, zero after 0.5 s without one, like a base controller) or ``--lockstep`` (one step per
Twist received, so an env over topics steps exactly like :class:`bevnav.envs.NavEnv`).

Episodes: ``~reset`` (``std_srvs/Empty``) starts a new one; before calling it a client may
set the parameters ``~reset_seed`` (int), ``~reset_start`` ([x, y, yaw]) and
``~reset_goal`` ([x, y]), read (and deleted) by the reset. The episode's goal is published
(latched) on the goal topic; a goal published there by someone else (rviz) becomes the
sim's goal. ``~collision`` (``std_msgs/Bool``) and ``~status`` (``std_msgs/String``:
running, success, collision) follow every step; after a success or collision the robot
stays put until the next reset.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from bevnav.cli import given_spec_fields
from bevnav.deploy.cloud import OPTICAL_RPY, rpy_matrix, transform_matrix
from bevnav.robot.body import goal_observation, velocity_to_action
from bevnav.ros import messages
from bevnav.ros.keeper import keep_subscribed, watch_subscriptions
from bevnav.ros.rosimport import check_frame, check_topic, import_ros_messages, import_rospy
from bevnav.task import env_spec


def sensor_to_base(sensor_cfg) -> np.ndarray:
    """The cloud frame's pose in base_link: an optical frame (z forward) for a camera, the
    base_link axes for a lidar, at the sensor's mount."""
    rot = rpy_matrix(*OPTICAL_RPY) if sensor_cfg.kind == "camera" else np.eye(3)
    return transform_matrix(sensor_cfg.mount, rot)


def raw_cloud(world, e: int, rng: np.random.Generator | None, noise: bool = True) -> np.ndarray:
    """Every ray of env ``e``'s sensor as a point in the sensor's cloud frame, ``(R * C, 3)``
    float32 in image order (row-major, top row first), NaN where the ray has no return within
    the range limits. Floor returns are kept (a camera sees the floor). Noise
    ``N(0, noise_std)`` is added to each return's depth (camera) or range (lidar)."""
    sensor, cfg = world.sensor, world.sensor.cfg
    t = sensor.cast(world.pose[e:e + 1], world.boxes[e:e + 1], world.nb[e:e + 1], world.cyls[e:e + 1],
                    world.nc[e:e + 1])[0]  # (C, R) horizontal hit distances
    rays = sensor.rays
    m = t * rays.scale  # what the sensor measures (depth / range)
    valid = np.isfinite(m) & (m >= cfg.min_range) & (m <= cfg.max_range)
    if noise and rng is not None and cfg.noise_std > 0:
        m = m + rng.normal(0.0, cfg.noise_std, m.shape)
    with np.errstate(invalid="ignore"):
        tn = np.where(valid, m / rays.scale, np.nan)
    mx, my, h0 = cfg.mount
    base = np.stack([mx + tn * np.cos(rays.az)[:, None], my + tn * np.sin(rays.az)[:, None],
                     h0 + rays.slope * tn], axis=-1)  # (C, R, 3) base_link
    to_base = sensor_to_base(cfg)
    local = (base - to_base[:3, 3]) @ to_base[:3, :3]  # base_link -> sensor frame
    return np.ascontiguousarray(local.transpose(1, 0, 2).reshape(-1, 3), dtype=np.float32)


class SimCore:
    """One NavEnv world stepped by velocity commands (ROS-free, thread-safe)."""

    def __init__(self, spec="square", seed: int = 0, start=None, goal=None, **changes):
        """``spec`` (a :class:`bevnav.task.EnvSpec`, or a world) with ``changes`` (EnvSpec fields):
        the task, whose episodes never time out here."""
        from bevnav.envs import make_env

        self.env = make_env(env_spec(spec, **changes).replace(max_steps=10**9), seed=seed)
        self.world = self.env.world
        self.lock = threading.RLock()
        self.start, self.fixed_goal = start, goal
        self.status = "running"
        self.episode = 0
        self.rng = np.random.default_rng(seed)
        self.reset()

    def reset(self, seed: int | None = None, start=None, goal=None) -> None:
        """A new episode (``start`` / ``goal`` default to those fixed at construction)."""
        with self.lock:
            opts = {}
            if start is not None or self.start is not None:
                opts["start"] = tuple(start if start is not None else self.start)
            if goal is not None or self.fixed_goal is not None:
                opts["goal"] = tuple(goal if goal is not None else self.fixed_goal)
            self.env.reset(seed=seed, options=opts or None)
            self.rng = np.random.default_rng(self.env.np_random.integers(2**63))
            self.status = "running"
            self.episode += 1

    def step(self, v: float, w: float) -> None:
        """One control period with (v, w) (clipped to the robot's limits); a finished episode holds."""
        with self.lock:
            if self.status != "running":
                return
            r = self.world.robot
            _, _, term, _, info = self.env.step(velocity_to_action(v, w, r.max_v, r.max_w))
            if term:
                self.status = "success" if info["is_success"] else "collision"

    def set_goal(self, xy) -> bool:
        """Move the goal (from rviz); False when it is the current goal already."""
        with self.lock:
            xy = np.asarray(xy, np.float64)
            if np.allclose(self.world.goal[0], xy, atol=1e-6):
                return False
            self.world.goal[0] = xy
            self.env.core.prev_dist[0] = goal_observation(self.world.pose[0], xy)[0, 0]
            if self.status == "success":
                self.status = "running"
            return True

    def cloud(self) -> np.ndarray:
        with self.lock:
            return raw_cloud(self.world, 0, self.rng)

    def collided(self) -> bool:
        with self.lock:
            return bool(self.world.clearances()[0][0] < 0.0)


# --- ROS wiring -----------------------------------------------------------------------------

def _markers(m, sim: SimCore, frame: str, stamp, static: bool):
    """MarkerArray of the world: static prisms (``static=True``) or the moving part."""
    arr = m.viz.MarkerArray()
    w = sim.world

    def marker(ns, i, kind, x, y, z, sx, sy, sz, yaw, rgba):
        mk = m.viz.Marker()
        mk.header.frame_id, mk.header.stamp = frame, stamp
        mk.ns, mk.id, mk.type, mk.action = ns, i, kind, m.viz.Marker.ADD
        mk.pose.position.x, mk.pose.position.y, mk.pose.position.z = x, y, z
        mk.pose.orientation.z, mk.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        mk.scale.x, mk.scale.y, mk.scale.z = max(sx, 1e-3), max(sy, 1e-3), max(sz, 1e-3)
        mk.color.r, mk.color.g, mk.color.b, mk.color.a = rgba
        arr.markers.append(mk)

    CUBE, CYL, SPHERE = m.viz.Marker.CUBE, m.viz.Marker.CYLINDER, m.viz.Marker.SPHERE
    nbs, ncs = w.static_nb[0], w.static_nc[0]
    if static:
        for i, (cx, cy, yaw, hx, hy, z0, z1) in enumerate(w.boxes[0, :nbs]):
            marker("walls", i, CUBE, cx, cy, (z0 + z1) / 2, 2 * hx, 2 * hy, z1 - z0, yaw, (0.6, 0.6, 0.6, 1.0))
        for i, (cx, cy, r, z0, z1) in enumerate(w.cyls[0, :ncs]):
            marker("poles", i, CYL, cx, cy, (z0 + z1) / 2, 2 * r, 2 * r, z1 - z0, 0.0, (0.6, 0.6, 0.6, 1.0))
        return arr
    for i, (cx, cy, yaw, hx, hy, z0, z1) in enumerate(w.boxes[0, nbs:w.nb[0]]):
        marker("boxes", i, CUBE, cx, cy, (z0 + z1) / 2, 2 * hx, 2 * hy, z1 - z0, yaw, (0.8, 0.5, 0.2, 1.0))
    for i, (cx, cy, r, z0, z1) in enumerate(w.cyls[0, ncs:w.nc[0]]):
        marker("pedestrians", i, CYL, cx, cy, (z0 + z1) / 2, 2 * r, 2 * r, z1 - z0, 0.0, (0.2, 0.4, 0.9, 0.9))
    gx, gy = w.goal[0]
    marker("goal", 0, SPHERE, gx, gy, 0.1, 0.4, 0.4, 0.4, 0.0, (0.1, 0.8, 0.1, 0.8))
    return arr


def run_sim(args) -> int:
    """Run the simulator node until shutdown (``args``: see :mod:`bevnav.commands.ros_sim`)."""
    RosSim(args).spin()
    return 0


class RosSim:
    """The ROS side of :class:`SimCore`: publishers (cloud, odometry, tf, goal, collision,
    status, markers), the Twist and goal subscribers, the ``~reset`` service, and the clock
    (``--rate`` steps per second, or one step per Twist with ``--lockstep``)."""

    def __init__(self, args):
        self.args, self.messages = args, messages
        self.rospy = rospy = import_rospy()
        self.m = m = import_ros_messages()
        self.topics = {k: check_topic(getattr(args, k), "--" + k.replace("_", "-"))
                       for k in ("cloud_topic", "odom_topic", "cmd_topic", "goal_topic")}
        self.frames = {k: check_frame(getattr(args, k), "--" + k.replace("_", "-"))
                       for k in ("odom_frame", "base_frame", "camera_frame")}
        self.sim = SimCore(seed=args.seed, start=args.start, goal=args.goal, **given_spec_fields(args))
        cfg = self.sim.world.sensor.cfg
        self.organized = (cfg.rows, cfg.columns) if args.organized else None

        rospy.init_node(args.name, anonymous=False)
        topics = self.topics
        self.pub = {"cloud": rospy.Publisher(topics["cloud_topic"], m.sensor.PointCloud2, queue_size=1),
                    "odom": rospy.Publisher(topics["odom_topic"], m.nav.Odometry, queue_size=1),
                    "goal": rospy.Publisher(topics["goal_topic"], m.geometry.PoseStamped, queue_size=1, latch=True),
                    "collision": rospy.Publisher("~collision", m.std.Bool, queue_size=1),
                    "status": rospy.Publisher("~status", m.std.String, queue_size=1, latch=True),
                    "static": rospy.Publisher("~static_markers", m.viz.MarkerArray, queue_size=1, latch=True),
                    "markers": rospy.Publisher("~markers", m.viz.MarkerArray, queue_size=1),
                    "tf": rospy.Publisher("/tf", m.tf2.TFMessage, queue_size=10) if m.tf2 else None}
        if m.tf2:  # the camera mount, once (latched)
            self.pub_tf_static = rospy.Publisher("/tf_static", m.tf2.TFMessage, queue_size=1, latch=True)
            ts = m.geometry.TransformStamped()
            ts.header.frame_id, ts.child_frame_id = self.frames["base_frame"], self.frames["camera_frame"]
            ts.header.stamp = rospy.Time.now()
            messages.set_transform(ts.transform, sensor_to_base(cfg))
            self.pub_tf_static.publish(m.tf2.TFMessage(transforms=[ts]))
        self.cmd = {"v": 0.0, "w": 0.0, "t": -math.inf}
        self.ticks = 0

    def spin(self) -> None:
        """Subscribe, offer ``~reset``, publish the first state and run the clock until shutdown."""
        rospy, m, args, topics, sim = self.rospy, self.m, self.args, self.topics, self.sim
        keepers = [keep_subscribed(rospy, topics["cmd_topic"], m.geometry.Twist, self.on_cmd, queue_size=1),
                   keep_subscribed(rospy, topics["goal_topic"], m.geometry.PoseStamped, self.on_goal, queue_size=1)]
        watch_subscriptions(rospy, keepers)
        rospy.Service("~reset", m.srv.Empty, self.on_reset)
        rospy.loginfo(f"bevnav ros-sim: {sim.world.scenario.name}, {sim.world.num_pedestrians} pedestrians, "
                      f"{'lockstep' if args.lockstep else f'{args.rate:g} steps/s'}; cloud on {topics['cloud_topic']} "
                      f"({self.frames['camera_frame']}), odometry on {topics['odom_topic']}, Twist on "
                      f"{topics['cmd_topic']}")
        self.publish_state(with_goal=True)
        if args.lockstep:
            rospy.spin()
            return
        rate = rospy.Rate(args.rate)
        while not rospy.is_shutdown():
            fresh = rospy.get_time() - self.cmd["t"] <= args.cmd_timeout
            self.step_and_publish(self.cmd["v"] if fresh else 0.0, self.cmd["w"] if fresh else 0.0)
            try:
                rate.sleep()
            except rospy.ROSInterruptException:
                break

    def publish_state(self, with_goal: bool = False) -> None:
        """Odometry, tf, the cloud, collision and status (and the goal and static markers)."""
        m, sim, frames, pub, msgs = self.m, self.sim, self.frames, self.pub, self.messages
        now = self.rospy.Time.now()
        with sim.lock:
            x, y, yaw = sim.world.pose[0]
            v, w = sim.world.vel[0]
            pts = sim.cloud()
            status, collided = sim.status, sim.collided()
            gx, gy = sim.world.goal[0]
        odom = m.nav.Odometry()
        odom.header.frame_id, odom.header.stamp, odom.child_frame_id = frames["odom_frame"], now, frames["base_frame"]
        msgs.set_pose2d(odom.pose.pose, x, y, yaw)
        odom.twist.twist.linear.x, odom.twist.twist.angular.z = v, w
        if pub["tf"] is not None:
            ts = m.geometry.TransformStamped()
            ts.header.frame_id, ts.header.stamp, ts.child_frame_id = frames["odom_frame"], now, frames["base_frame"]
            ts.transform.translation.x, ts.transform.translation.y = x, y
            ts.transform.rotation.z, ts.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            pub["tf"].publish(m.tf2.TFMessage(transforms=[ts]))
        if with_goal:
            g = m.geometry.PoseStamped()
            g.header.frame_id, g.header.stamp = frames["odom_frame"], now
            msgs.set_pose2d(g.pose, gx, gy, 0.0)
            pub["goal"].publish(g)
            pub["static"].publish(_markers(m, sim, frames["odom_frame"], now, static=True))
        pub["odom"].publish(odom)
        if not self.organized:
            pts = pts[np.isfinite(pts).all(axis=1)]
        pub["cloud"].publish(msgs.fill_pointcloud2(m.sensor.PointCloud2(), m.sensor.PointField, pts,
                                                   frames["camera_frame"], now, self.organized))
        pub["collision"].publish(m.std.Bool(data=collided))
        pub["status"].publish(m.std.String(data=status))
        if self.ticks % 2 == 0 or with_goal:
            pub["markers"].publish(_markers(m, sim, frames["odom_frame"], now, static=False))
        self.ticks += 1

    def step_and_publish(self, v: float, w: float) -> None:
        before = self.sim.status
        self.sim.step(v, w)
        if self.sim.status != before:
            self.rospy.loginfo(f"episode {self.sim.episode}: {self.sim.status}")
        self.publish_state()

    def on_cmd(self, msg) -> None:
        if self.args.lockstep:
            self.step_and_publish(msg.linear.x, msg.angular.z)
        else:
            self.cmd.update(v=msg.linear.x, w=msg.angular.z, t=self.rospy.get_time())

    def on_goal(self, msg) -> None:
        if self.sim.set_goal((msg.pose.position.x, msg.pose.position.y)):
            self.rospy.loginfo(f"goal moved to ({msg.pose.position.x:.2f}, {msg.pose.position.y:.2f})")

    def on_reset(self, _req):
        """``~reset``: a new episode (``~reset_seed``, ``~reset_start``, ``~reset_goal`` params, each used once)."""
        rospy, sim = self.rospy, self.sim
        seed = rospy.get_param("~reset_seed", None)
        start = rospy.get_param("~reset_start", None)
        goal = rospy.get_param("~reset_goal", None)
        for name in ("~reset_seed", "~reset_start", "~reset_goal"):
            if rospy.has_param(name):
                rospy.delete_param(name)
        try:
            sim.reset(seed=None if seed is None else int(seed), start=start, goal=goal)
        except (ValueError, TypeError) as exc:  # a bad start / goal: keep the old episode
            rospy.logerr(f"reset failed: {exc}")
            return self.m.srv.EmptyResponse()
        self.cmd.update(v=0.0, w=0.0, t=-math.inf)
        x, y, _ = sim.world.pose[0]
        gx, gy = sim.world.goal[0]
        rospy.loginfo(f"episode {sim.episode}: start ({x:.2f}, {y:.2f}), goal ({gx:.2f}, {gy:.2f})")
        self.publish_state(with_goal=True)
        return self.m.srv.EmptyResponse()
