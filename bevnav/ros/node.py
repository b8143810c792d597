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

With ``--subgoals M`` and a global plan on ``--plan-topic`` (``nav_msgs/Path``, e.g.
move_base's ``/move_base/NavfnROS/plan``), the policy is handed the point M metres along the
latest plan instead of the goal, as the env does (:attr:`bevnav.task.EnvSpec.subgoals`); until
a plan for the current goal arrives, it is handed the goal.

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

from bevnav.deploy.cloud import CloudConfig, camera_to_base, parse_pose, prepare_cloud
from bevnav.deploy.policy import load_runner
from bevnav.errors import BevnavError
from bevnav.robot.body import RobotConfig, action_to_velocity, goal_observation
from bevnav.robot.history import CloudHistory, HistoryConfig
from bevnav.robot.paths import nearest_segment, point_along
from bevnav.ros import messages
from bevnav.ros.keeper import keep_subscribed, watch_subscriptions
from bevnav.ros.rosimport import check_frame, check_topic, import_ros_messages, import_rospy
from bevnav.ros.tf import TransformTree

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
    subgoals: float = 0.0  # m along the global plan (on_plan) the policy is sent to; 0: the goal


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
        self.plan, self.plan_segment = None, 0  # the global plan (K, 2), odometry frame, and where on it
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
        """A new goal (x, y) in the odometry frame (the last goal's plan is dropped)."""
        with self.lock:
            self.goal = np.asarray(xy, np.float64)
            self.plan, self.plan_segment = None, 0
            if self.history is not None:  # a new episode
                self.history.reset([0])

    def on_plan(self, points) -> None:
        """A global plan ``(K, 2)`` to the goal in the odometry frame (fewer than 2 points: none)."""
        points = np.asarray(points, np.float64).reshape(-1, 2)
        with self.lock:
            self.plan, self.plan_segment = (points, 0) if len(points) >= 2 else (None, 0)

    def target(self) -> np.ndarray:
        """Where the policy is sent: the point ``cfg.subgoals`` m along the plan, or the goal."""
        if not self.cfg.subgoals or self.plan is None:
            return self.goal
        xy = self.pose[:2]
        self.plan_segment, _ = nearest_segment(self.plan, xy, self.plan_segment)
        return point_along(self.plan, xy, self.plan_segment, self.cfg.subgoals)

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
            sub = self.target()
            obs = self.observation(goal if sub is self.goal else goal_observation(self.pose, sub)[0])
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
    RosNode(args).spin()
    return 0


class RosNode:
    """The ROS side of :class:`NodeCore`: subscribers (cloud, odometry, goal; re-subscribed when
    a publisher comes back), the command and watchdog timers, the Twist publisher (a zero Twist
    is its last word on shutdown) and throttled warnings."""

    def __init__(self, args):
        self.args, self.messages = args, messages  # (decoders imported before the first message)
        self.rospy = rospy = import_rospy()
        self.m = m = import_ros_messages()
        self.topics = {k: check_topic(getattr(args, k), "--" + k.replace("_", "-"))
                       for k in ("cloud_topic", "odom_topic", "cmd_topic", "goal_topic")}
        self.base_frame = check_frame(args.base_frame, "--base-frame")
        try:
            self.static_to_base = parse_pose(args.camera_pose) if args.camera_pose else camera_to_base()
            cloud_cfg = CloudConfig(num_points=args.num_points, min_range=args.min_range, max_range=args.max_range,
                                    floor_z=args.floor_z, range_axis=args.range_axis)
        except ValueError as exc:
            raise BevnavError(str(exc)) from None
        if args.tf and m.tf2 is None:
            raise BevnavError("--tf needs tf2_msgs (apt-get install python3-tf2-msgs)")
        self.policy = load_runner(args.checkpoint, args.onnx, args.scripted, args.threads, planner=args.planner)
        self.cfg = NodeConfig(rate=args.rate, watchdog=args.watchdog, goal_radius=args.goal_radius, max_v=args.max_v,
                              max_w=args.max_w, cloud=cloud_cfg, history=getattr(self.policy, "history", None),
                              subgoals=args.subgoals)
        if args.subgoals:
            self.topics["plan_topic"] = check_topic(args.plan_topic, "--plan-topic")
        self.core = NodeCore(self.policy, self.cfg, seed=args.seed)

        rospy.init_node(args.name, anonymous=False, disable_signals=False)
        self.tree = TransformTree() if args.tf else None
        if self.tree is not None:
            rospy.Subscriber("/tf", m.tf2.TFMessage, self.tree.add_message, queue_size=50)
            rospy.Subscriber("/tf_static", m.tf2.TFMessage, self.tree.add_message, queue_size=50)
        self.pub = rospy.Publisher(self.topics["cmd_topic"], m.geometry.Twist, queue_size=1)
        self.odom_frame = ""
        self.warned: dict[str, float] = {}
        self.closing = threading.Event()  # set on shutdown: no command but zero leaves after that
        self.pub_lock = threading.Lock()
        self.last_reason, self.last_log = None, time.monotonic()

    def spin(self) -> None:
        """Subscribe, start the timers and serve until shutdown."""
        rospy, m, topics, cfg = self.rospy, self.m, self.topics, self.cfg
        keepers = [keep_subscribed(rospy, topics["cloud_topic"], m.sensor.PointCloud2, self.on_cloud, queue_size=1,
                                   buff_size=2**24),
                   keep_subscribed(rospy, topics["odom_topic"], m.nav.Odometry, self.on_odom, queue_size=1),
                   keep_subscribed(rospy, topics["goal_topic"], m.geometry.PoseStamped, self.on_goal, queue_size=1)]
        if "plan_topic" in topics:  # the global plan, as move_base publishes it
            keepers.append(keep_subscribed(rospy, topics["plan_topic"], m.nav.Path, self.on_plan, queue_size=1))
        rospy.on_shutdown(self.on_shutdown)
        rospy.loginfo(f"bevnav ros-node: {self.policy.name} policy; {topics['cloud_topic']} + {topics['odom_topic']} "
                      f"+ {topics['goal_topic']} -> {topics['cmd_topic']} at {cfg.rate:g} Hz; watchdog "
                      f"{cfg.watchdog:g} s")
        rospy.Timer(rospy.Duration(1.0 / WATCHDOG_HZ), self.watchdog)
        watch_subscriptions(rospy, keepers)
        rospy.Timer(rospy.Duration(1.0 / cfg.rate), self.tick)
        rospy.spin()

    def warn(self, kind: str, text: str, period: float = 2.0) -> None:
        """A warning at most every ``period`` s per kind (rospy's throttle keys by call site)."""
        now = time.monotonic()
        if now - self.warned.get(kind, -math.inf) >= period:
            self.warned[kind] = now
            self.rospy.logwarn(text)

    def publish(self, cmd: Command, final: bool = False) -> None:
        t = self.m.geometry.Twist()
        t.linear.x, t.angular.z = cmd.v, cmd.w
        with self.pub_lock:
            if final:
                self.closing.set()
            elif self.closing.is_set():
                return
            self.pub.publish(t)

    def on_cloud(self, msg) -> None:
        to_base = self.static_to_base
        if self.tree is not None:
            to_base = self.tree.lookup(self.base_frame, msg.header.frame_id)
            if to_base is None:
                self.warn("tf", f"no tf from {msg.header.frame_id!r} to {self.base_frame!r} yet: cloud dropped", 5.0)
                return
        try:
            pts = self.messages.decode_pointcloud2(msg)
        except self.messages.CloudError as exc:
            self.warn(str(exc)[:20], f"malformed PointCloud2 on {self.topics['cloud_topic']}: {exc}: dropped")
            return
        warning = self.core.on_cloud(pts, to_base, self.rospy.get_time())
        if warning:
            self.warn(warning[:12], f"{self.topics['cloud_topic']}: {warning}")

    def on_odom(self, msg) -> None:
        self.odom_frame = msg.header.frame_id.lstrip("/")
        self.core.on_odom(self.messages.pose2d(msg.pose.pose), self.rospy.get_time())

    def to_odom(self, frame: str, points: np.ndarray, what: str) -> np.ndarray | None:
        """``points`` ``(K, 3)`` of a message in ``frame`` as ``(K, 2)`` in the odometry frame, or
        None (with a warning) when no tf joins the two."""
        frame = frame.lstrip("/")
        if frame and self.odom_frame and frame != self.odom_frame:
            t = self.tree.lookup(self.odom_frame, frame) if self.tree is not None else None
            if t is None:
                self.rospy.logwarn(f"{what} in frame {frame!r}, odometry in {self.odom_frame!r} and no tf between "
                                   f"them: {what} ignored (publish it in the odometry frame, or run with --tf)")
                return None
            points = points @ t[:3, :3].T + t[:3, 3]
        return points[:, :2]

    def on_goal(self, msg) -> None:
        p = msg.pose.position
        xy = self.to_odom(msg.header.frame_id, np.array([[p.x, p.y, p.z]]), "goal")
        if xy is None:
            return
        (x, y), = xy
        if not (math.isfinite(x) and math.isfinite(y)):
            self.rospy.logwarn("goal with a non-finite position: ignored")
            return
        self.core.on_goal((x, y))
        self.rospy.loginfo(f"new goal ({x:.2f}, {y:.2f}) in {self.odom_frame or msg.header.frame_id or 'the odometry frame'}")

    def on_plan(self, msg) -> None:
        pts = np.array([[q.pose.position.x, q.pose.position.y, q.pose.position.z] for q in msg.poses]).reshape(-1, 3)
        xy = self.to_odom(msg.header.frame_id, pts, "plan")
        if xy is not None and np.isfinite(xy).all():
            self.core.on_plan(xy)

    def tick(self, _event) -> None:
        rospy = self.rospy
        if rospy.is_shutdown():
            return
        cmd = self.core.tick(rospy.get_time())
        self.publish(cmd)
        if cmd.reason != self.last_reason:
            rospy.loginfo(f"command: {cmd.reason}")
            self.last_reason = cmd.reason
        if time.monotonic() - self.last_log > self.args.log_every and self.core.latencies:
            rospy.loginfo(self.core.latency_summary())
            self.last_log = time.monotonic()

    def watchdog(self, _event) -> None:
        cmd = self.core.watchdog(self.rospy.get_time())
        if cmd is not None and not self.rospy.is_shutdown():
            self.publish(cmd)
            self.rospy.logwarn(f"watchdog: {cmd.reason}: stopped")
            self.last_reason = cmd.reason

    def on_shutdown(self) -> None:
        self.publish(Command(0.0, 0.0, "shutdown"), final=True)
        self.rospy.loginfo(f"shutdown: zero Twist published; {self.core.latency_summary()}")
        time.sleep(0.2)  # let the last message leave before the connections close
