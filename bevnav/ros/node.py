"""``bevnav ros-node``: a policy drives a ROS robot through standard topics.

In: ``sensor_msgs/PointCloud2`` (the depth camera), ``nav_msgs/Odometry`` (the robot's pose in
its odometry frame) and a ``geometry_msgs/PoseStamped`` goal (rviz's "2D Nav Goal" publishes
``/move_base_simple/goal``). Out: ``geometry_msgs/Twist`` at 10 Hz.

The observation is the env's (:mod:`bevnav.envs.core`; built here from :mod:`bevnav.robot` alone, without the simulator): the cloud goes through
:func:`bevnav.deploy.cloud.prepare_cloud` (NaN, range and floor filtering in the sensor's rules,
transform into base_link, sampling to 1024 points; for a policy trained with past clouds, the
latest cloud of each tick is kept and the past ones follow it, moved with the odometry), the goal through
:func:`bevnav.robot.body.goal_observation` from the odometry pose, and ``prev_action`` is the last
commanded (v, w); actions map to velocities with :func:`bevnav.robot.body.action_to_velocity`.

Safety (:class:`NodeCore`): a zero Twist when there is no goal, when the goal is reached
(then it waits for a new goal), when no cloud or no odometry arrived for ``watchdog`` s
(checked at 50 Hz, so the robot stops within watchdog + 0.02 s), when the policy returns a
non-finite action, and on shutdown. Malformed clouds are dropped with a warning.
"""

from __future__ import annotations

import math
import statistics
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from bevnav.deploy.cloud import CloudConfig, prepare_cloud
from bevnav.robot.body import RobotConfig, action_to_velocity, goal_observation
from bevnav.robot.history import CloudHistory, HistoryConfig

WATCHDOG_HZ = 50.0


@dataclass(frozen=True)
class NodeConfig:
    """Timing, safety limits and the robot's velocity scale (defaults: the env's)."""

    rate: float = 10.0  # Hz, one action per 1 / rate s (the env's control period is 0.1 s)
    watchdog: float = 0.5  # s without a cloud or odometry -> stop
    goal_radius: float = 0.2  # m, the env's success radius
    max_v: float = RobotConfig.max_v
    max_w: float = RobotConfig.max_w
    cloud: CloudConfig = field(default_factory=CloudConfig)
    # past clouds the policy was trained with (bevnav train --cloud-history): one per tick, moved
    # into the current base_link with the odometry; forgotten at every stop and new goal
    history: HistoryConfig | None = None


@dataclass
class Command:
    """One velocity command and why it was given (``"policy"`` or a stop reason)."""

    v: float
    w: float
    reason: str
    latency: float | None = None  # s the policy took, when it ran


class NodeCore:
    """The node's logic without ROS: feed it messages as arrays, ask it for a command.

    Thread-safe: the ROS callbacks call ``on_*`` from their threads, the timers ``tick`` and
    ``watchdog``. Times are seconds on one clock (the node uses ``rospy.get_time()``).
    """

    def __init__(self, policy, cfg: NodeConfig = NodeConfig(), seed: int = 0):
        self.policy, self.cfg = policy, cfg
        self.rng = np.random.default_rng(seed)
        self.lock = threading.Lock()
        self.points = None
        self.cloud_time = -math.inf
        self.pose = None
        self.odom_time = -math.inf
        self.goal = None
        self.prev = np.zeros(2)  # last commanded (v, w): the observation's prev_action
        self.moving = False
        self.latencies: list[float] = []
        self.history = CloudHistory(1, cfg.cloud.num_points, cfg.history) if cfg.history else None

    # --- inputs -------------------------------------------------------------------------
    def on_cloud(self, points: np.ndarray, to_base: np.ndarray | None, now: float) -> str | None:
        """A cloud ``(K, 3)`` in its sensor frame. Returns a warning (and keeps the previous
        cloud, so the watchdog still runs) when it carries no point or no finite point."""
        if len(points) == 0:
            return "empty cloud (0 points): dropped"
        if not np.isfinite(points).all(axis=1).any():
            return f"cloud without a finite point ({len(points)} NaN/inf points): dropped"
        prepared = prepare_cloud(points, to_base, self.rng, self.cfg.cloud)
        with self.lock:
            self.points, self.cloud_time = prepared, now
        return None

    def on_odom(self, pose, now: float) -> None:
        """Odometry pose (x, y, yaw) in the odometry frame."""
        with self.lock:
            self.pose, self.odom_time = np.asarray(pose, np.float64), now

    def on_goal(self, xy) -> None:
        """A new goal (x, y) in the odometry frame."""
        with self.lock:
            self.goal = np.asarray(xy, np.float64)
            if self.history is not None:  # a new episode
                self.history.reset([0])

    # --- outputs ------------------------------------------------------------------------
    def stale(self, now: float) -> str | None:
        """Why the inputs are too old to act on, or None."""
        if now - self.cloud_time > self.cfg.watchdog:
            return "no cloud" if self.points is None else "cloud timeout"
        if now - self.odom_time > self.cfg.watchdog:
            return "no odometry" if self.pose is None else "odometry timeout"
        return None

    def observation(self, goal: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The env-shaped observation from the latest inputs (needs cloud, odometry and goal);
        ``goal``: the goal observation when the caller has computed it already."""
        return {"points": self.points, "goal": goal_observation(self.pose, self.goal)[0] if goal is None else goal,
                "prev_action": self.prev.astype(np.float32)}

    def tick(self, now: float) -> Command:
        """The command for this control period."""
        with self.lock:
            reason = self.stale(now)
            if reason is None and self.goal is None:
                reason = "no goal"
            goal = goal_observation(self.pose, self.goal)[0] if reason is None else None
            if goal is not None and goal[0] < self.cfg.goal_radius:
                reason, self.goal = "goal reached", None
            if reason is not None:
                return self._stop(reason)
            obs = self.observation(goal)
            if self.history is not None:  # this tick's cloud, then the past ones in its frame
                obs["points"] = self.history(obs["points"][None], self.pose[None], np.zeros(1, np.int64))[0]
            t0 = time.perf_counter()
            action = np.asarray(self.policy(obs["points"], obs["goal"], obs["prev_action"]), np.float64)
            latency = time.perf_counter() - t0
            self.latencies.append(latency)
            if action.shape != (2,) or not np.isfinite(action).all():
                return self._stop("non-finite action")
            v, w = action_to_velocity(np.clip(action, -1.0, 1.0), self.cfg.max_v, self.cfg.max_w)
            self.prev = np.array([v, w])
            self.moving = True
            return Command(float(v), float(w), "policy", latency)

    def watchdog(self, now: float) -> Command | None:
        """A stop command when the robot moves on stale inputs (checked between ticks)."""
        with self.lock:
            reason = self.stale(now) if self.moving else None
            return self._stop(reason) if reason else None

    def _stop(self, reason: str) -> Command:
        self.prev = np.zeros(2)
        self.moving = False
        if self.history is not None:  # the past frames' spacing breaks with the ticks the policy skips
            self.history.reset([0])
        return Command(0.0, 0.0, reason)

    def latency_summary(self) -> str:
        """Median / 95th percentile / max policy latency so far, in ms."""
        lat = sorted(self.latencies)
        if not lat:
            return "no policy calls yet"
        p95 = lat[min(len(lat) - 1, int(0.95 * len(lat)))]
        return (f"policy latency over {len(lat)} calls: median {1e3 * statistics.median(lat):.2f} ms, "
                f"p95 {1e3 * p95:.2f} ms, max {1e3 * lat[-1]:.2f} ms")


# --- ROS wiring -----------------------------------------------------------------------------

def run_node(args) -> int:
    """Run the node until shutdown (``args``: see :mod:`bevnav.commands.ros_node`)."""
    from bevnav.deploy.cloud import camera_to_base, parse_pose
    from bevnav.deploy.policy import load_runner
    from bevnav.errors import BevnavError
    from bevnav.ros.keeper import keep_subscribed, watch_subscriptions
    from bevnav.ros.messages import CloudError, decode_pointcloud2, pose2d
    from bevnav.ros.rosimport import check_frame, check_topic, import_ros_messages, import_rospy
    from bevnav.ros.tf import TransformTree

    rospy = import_rospy()
    m = import_ros_messages()
    topics = {k: check_topic(getattr(args, k), "--" + k.replace("_", "-"))
              for k in ("cloud_topic", "odom_topic", "cmd_topic", "goal_topic")}
    base_frame = check_frame(args.base_frame, "--base-frame")
    try:
        static_to_base = parse_pose(args.camera_pose) if args.camera_pose else camera_to_base()
        cloud_cfg = CloudConfig(num_points=args.num_points, min_range=args.min_range, max_range=args.max_range,
                                floor_z=args.floor_z, range_axis=args.range_axis)
    except ValueError as exc:
        raise BevnavError(str(exc)) from None
    if args.tf and m.tf2 is None:
        raise BevnavError("--tf needs tf2_msgs (apt-get install python3-tf2-msgs)")
    policy = load_runner(args.checkpoint, args.onnx, args.scripted, args.threads, planner=args.planner)
    cfg = NodeConfig(rate=args.rate, watchdog=args.watchdog, goal_radius=args.goal_radius, max_v=args.max_v,
                     max_w=args.max_w, cloud=cloud_cfg, history=getattr(policy, "history", None))
    core = NodeCore(policy, cfg, seed=args.seed)

    rospy.init_node(args.name, anonymous=False, disable_signals=False)
    tree = TransformTree() if args.tf else None
    if tree is not None:
        rospy.Subscriber("/tf", m.tf2.TFMessage, tree.add_message, queue_size=50)
        rospy.Subscriber("/tf_static", m.tf2.TFMessage, tree.add_message, queue_size=50)
    pub = rospy.Publisher(topics["cmd_topic"], m.geometry.Twist, queue_size=1)
    odom_frame = {"id": ""}
    warned: dict[str, float] = {}

    def warn(kind: str, text: str, period: float = 2.0) -> None:
        """A warning at most every ``period`` s per kind (rospy's throttle keys by call site)."""
        now = time.monotonic()
        if now - warned.get(kind, -math.inf) >= period:
            warned[kind] = now
            rospy.logwarn(text)

    closing = threading.Event()  # set on shutdown: no command but zero leaves after that
    pub_lock = threading.Lock()

    def publish(cmd: Command, final: bool = False) -> None:
        t = m.geometry.Twist()
        t.linear.x, t.angular.z = cmd.v, cmd.w
        with pub_lock:
            if final:
                closing.set()
            elif closing.is_set():
                return
            pub.publish(t)

    def on_cloud(msg) -> None:
        to_base = static_to_base
        if tree is not None:
            to_base = tree.lookup(base_frame, msg.header.frame_id)
            if to_base is None:
                warn("tf", f"no tf from {msg.header.frame_id!r} to {base_frame!r} yet: cloud dropped", 5.0)
                return
        try:
            pts = decode_pointcloud2(msg)
        except CloudError as exc:
            warn(str(exc)[:20], f"malformed PointCloud2 on {topics['cloud_topic']}: {exc}: dropped")
            return
        warning = core.on_cloud(pts, to_base, rospy.get_time())
        if warning:
            warn(warning[:12], f"{topics['cloud_topic']}: {warning}")

    def on_odom(msg) -> None:
        odom_frame["id"] = msg.header.frame_id.lstrip("/")
        core.on_odom(pose2d(msg.pose.pose), rospy.get_time())

    def on_goal(msg) -> None:
        x, y = msg.pose.position.x, msg.pose.position.y
        frame = msg.header.frame_id.lstrip("/")
        if frame and odom_frame["id"] and frame != odom_frame["id"]:
            t = tree.lookup(odom_frame["id"], frame) if tree is not None else None
            if t is None:
                rospy.logwarn(f"goal in frame {frame!r}, odometry in {odom_frame['id']!r} and no tf between "
                              f"them: goal ignored (publish goals in the odometry frame, or run with --tf)")
                return
            x, y = (t @ np.array([x, y, msg.pose.position.z, 1.0]))[:2]
        if not (math.isfinite(x) and math.isfinite(y)):
            rospy.logwarn("goal with a non-finite position: ignored")
            return
        core.on_goal((x, y))
        rospy.loginfo(f"new goal ({x:.2f}, {y:.2f}) in {odom_frame['id'] or frame or 'the odometry frame'}")

    keepers = [keep_subscribed(rospy, topics["cloud_topic"], m.sensor.PointCloud2, on_cloud, queue_size=1,
                               buff_size=2**24),
               keep_subscribed(rospy, topics["odom_topic"], m.nav.Odometry, on_odom, queue_size=1),
               keep_subscribed(rospy, topics["goal_topic"], m.geometry.PoseStamped, on_goal, queue_size=1)]
    last = {"reason": None, "log": time.monotonic()}

    def tick(_event) -> None:
        if rospy.is_shutdown():
            return
        cmd = core.tick(rospy.get_time())
        publish(cmd)
        if cmd.reason != last["reason"]:
            rospy.loginfo(f"command: {cmd.reason}")
            last["reason"] = cmd.reason
        if time.monotonic() - last["log"] > args.log_every and core.latencies:
            rospy.loginfo(core.latency_summary())
            last["log"] = time.monotonic()

    def watchdog(_event) -> None:
        cmd = core.watchdog(rospy.get_time())
        if cmd is not None and not rospy.is_shutdown():
            publish(cmd)
            rospy.logwarn(f"watchdog: {cmd.reason}: stopped")
            last["reason"] = cmd.reason

    def on_shutdown() -> None:
        publish(Command(0.0, 0.0, "shutdown"), final=True)
        rospy.loginfo(f"shutdown: zero Twist published; {core.latency_summary()}")
        time.sleep(0.2)  # let the last message leave before the connections close

    rospy.on_shutdown(on_shutdown)
    rospy.loginfo(f"bevnav ros-node: {policy.name} policy; {topics['cloud_topic']} + {topics['odom_topic']} + "
                  f"{topics['goal_topic']} -> {topics['cmd_topic']} at {cfg.rate:g} Hz; watchdog {cfg.watchdog:g} s")
    rospy.Timer(rospy.Duration(1.0 / WATCHDOG_HZ), watchdog)
    watch_subscriptions(rospy, keepers)
    rospy.Timer(rospy.Duration(1.0 / cfg.rate), tick)
    rospy.spin()
    return 0
