"""The ROS bridge end to end, over a ROS master: ros-sim + ros-node, the watchdog, malformed
clouds, shutdown, RosNavEnv.

Needs ROS 1 (Debian: ``apt-get install python3-rospy ... ros-core``, see .ci/run); skipped
without it. The master is ``$ROS_MASTER_URI`` when one answers there (.ci/run starts one),
else a ``roscore`` this module starts on a free port and stops. ``ros-sim`` and ``ros-node``
run as subprocesses (rospy allows one node per process); this process is a node of its own.
Each test uses its own topic namespace, so tests never hear each other.
"""

import contextlib
import math
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid

import numpy as np
import pytest

from bevnav.cli import main
from bevnav.ros.rosimport import RosUnavailable, import_ros_messages, import_rospy
from tests.net import start_server, stop_server

try:
    rospy = import_rospy()
    M = import_ros_messages()
except RosUnavailable as exc:
    pytest.skip(f"ROS 1 not installed: {exc}", allow_module_level=True)

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")  # rospy's threading calls


def _master_online(uri: str) -> bool:
    import rosgraph.masterapi

    old = socket.getdefaulttimeout()
    socket.setdefaulttimeout(1.0)
    try:
        return rosgraph.masterapi.is_online(uri)
    except Exception:  # noqa: BLE001 - refused, timed out, bad URI: not online
        return False
    finally:
        socket.setdefaulttimeout(old)


@pytest.fixture(scope="module")
def master(tmp_path_factory):
    """A reachable ROS master URI; this process joins it as a node."""
    uri = os.environ.get("ROS_MASTER_URI")
    proc = None
    if not (uri and _master_online(uri)):
        if shutil.which("roscore") is None:
            pytest.skip("no ROS master at $ROS_MASTER_URI and no roscore to start one")
        home = tmp_path_factory.mktemp("roscore")
        env = dict(os.environ, ROS_HOME=str(home), ROS_LOG_DIR=str(home))
        proc, (port,) = start_server(
            lambda port: ["env", f"ROS_MASTER_URI=http://127.0.0.1:{port}", "roscore", "-p", str(port)],
            lambda port: _master_online(f"http://127.0.0.1:{port}"), log_path=home / "roscore.log", env=env,
            timeout=30)
        uri = f"http://127.0.0.1:{port}"
    os.environ["ROS_MASTER_URI"] = uri
    if not rospy.core.is_initialized():
        rospy.init_node("bevnav_tests", anonymous=True, disable_signals=True)
    yield uri
    if proc is not None:
        stop_server(proc, signal.SIGINT, wait=10)  # roslaunch stops its master and rosout


@contextlib.contextmanager
def bevnav(tmp_path, name, *args):
    """``bevnav ARGS`` as a subprocess on the master; SIGINT (rospy's shutdown) at the end."""
    log_path = tmp_path / f"{name}.log"
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", ROS_LOG_DIR=str(tmp_path / "roslog"),
               ROS_HOME=str(tmp_path / "roshome"), PYTHONUNBUFFERED="1")
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "bevnav.cli", *args], env=env, stdout=log,
                                stderr=subprocess.STDOUT)
        proc.log_path = log_path
        try:
            yield proc
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(15)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def _log(proc) -> str:
    return proc.log_path.read_text()


RECORDERS = []  # open recorders: _wait_for keeps their subscriptions connected


class Recorder:
    """Keeps (receive time, message) of a topic. Its subscription goes through ros-node's
    SubscriptionKeeper (rospy drops a subscriber's connection for good when the handshake is
    reset, which loaded CI cores make happen now and then)."""

    def __init__(self, topic, cls):
        from bevnav.ros.keeper import keep_subscribed

        self.items, self.lock = [], threading.Lock()
        self.keeper = keep_subscribed(rospy, topic, cls, self._cb, grace=2.0, queue_size=50)
        RECORDERS.append(self)

    def _cb(self, msg):
        with self.lock:
            self.items.append((time.monotonic(), msg))

    def last(self):
        with self.lock:
            return self.items[-1][1] if self.items else None

    def since(self, t):
        with self.lock:
            return [(tt, m) for tt, m in self.items if tt >= t]

    def close(self):
        self.keeper.close()
        RECORDERS.remove(self)


def _wait_for(cond, timeout, what, proc=None):
    checked = time.monotonic()
    end = checked + timeout
    while time.monotonic() < end:
        if cond():
            return
        if time.monotonic() - checked >= 0.5:
            for r in RECORDERS:
                r.keeper.check()
            checked = time.monotonic()
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"{what}: process exited ({proc.returncode}):\n{_log(proc)[-3000:]}")
        time.sleep(0.02)
    pytest.fail(f"timed out after {timeout} s waiting for {what}" + (f"\n{_log(proc)[-3000:]}" if proc else ""))


def _ns():
    return f"/t{uuid.uuid4().hex[:8]}"


def _topics(ns):
    return ["--cloud-topic", f"{ns}/points", "--odom-topic", f"{ns}/odom", "--cmd-topic", f"{ns}/cmd_vel",
            "--goal-topic", f"{ns}/goal"]


DATA = pathlib.Path(__file__).parent / "data"


@pytest.mark.parametrize("policy, world, start, goal", [
    # the scripted goal seeker: a bridge test (topics, frames through tf, stopping) with a turn
    (["--scripted"], [], "0 0 0.3", (2.0, -0.5)),
    # a trained network (tests/data/tiny_goal_ahead.pt, tools/make_tiny_policy.py: the tiny
    # sac-b agent of test_learning.py) in the world it learned, goal 2 m ahead
    (["--checkpoint", str(DATA / "tiny_goal_ahead.pt")], ["--world", str(DATA / "goal_ahead.toml")], "0 0 0",
     (2.0, 0.0)),
], ids=["scripted", "tiny-policy"])
def test_ros_node_drives_ros_sim_robot_to_the_goal_and_stops_there(master, tmp_path, policy, world, start, goal):
    ns = _ns()
    status = Recorder(f"{ns}_sim/status", M.std.String)
    odom = Recorder(f"{ns}/odom", M.nav.Odometry)
    cmd = Recorder(f"{ns}/cmd_vel", M.geometry.Twist)
    try:
        with bevnav(tmp_path, "sim", "ros-sim", "--name", f"{ns[1:]}_sim", *world, "--start", start, "--goal",
                    f"{goal[0]} {goal[1]}", "--rate", "20", *_topics(ns)) as sim, \
                bevnav(tmp_path, "node", "ros-node", *policy, "--tf", *_topics(ns)) as node:
            _wait_for(lambda: status.last() is not None and status.last().data == "success", 40,
                      "the sim to report success", node)
            p = odom.last().pose.pose.position
            assert math.hypot(p.x - goal[0], p.y - goal[1]) < 0.25
            t = time.monotonic()
            time.sleep(0.5)
            after = cmd.since(t)
            assert after and all(m.linear.x == 0.0 and m.angular.z == 0.0 for _, m in after)
            assert "goal reached" in _log(node)
            assert sim.poll() is None
    finally:
        for r in (status, odom, cmd):
            r.close()


def _path_msg(points, frame="odom"):
    from bevnav.ros.messages import set_pose2d

    msg = M.nav.Path()
    msg.header.frame_id, msg.header.stamp = frame, rospy.Time.now()
    for x, y in points:
        q = M.geometry.PoseStamped()
        q.header.frame_id = frame
        set_pose2d(q.pose, float(x), float(y), 0.0)
        msg.poses.append(q)
    return msg


def test_ros_node_with_subgoals_follows_the_global_plan_on_its_topic(master, tmp_path):
    """--subgoals: the policy is handed the point 0.5 m along the latest nav_msgs/Path, so the
    robot follows a plan that bends 1.2 m off the straight line to the goal (the goal-seeker
    alone drives that line: the drive test above)."""
    ns = _ns()
    bend = np.concatenate([np.linspace((0.0, 0.0), (1.0, 1.2), 12), np.linspace((1.0, 1.2), (2.0, 0.0), 12)[1:]])
    plan = rospy.Publisher(f"{ns}/plan", M.nav.Path, queue_size=1)
    status = Recorder(f"{ns}_sim/status", M.std.String)
    odom = Recorder(f"{ns}/odom", M.nav.Odometry)
    stop = threading.Event()

    def replan():  # as move_base does: the plan comes after the goal (a new goal drops the old plan), again and again
        while not stop.wait(0.1):
            plan.publish(_path_msg(bend))

    publisher = threading.Thread(target=replan, daemon=True)
    publisher.start()
    try:
        with bevnav(tmp_path, "sim", "ros-sim", "--name", f"{ns[1:]}_sim", "--world", str(DATA / "goal_ahead.toml"),
                    "--start", "0 0 0", "--goal", "2 0", "--rate", "20", *_topics(ns)), \
                bevnav(tmp_path, "node", "ros-node", "--scripted", "--subgoals", "0.5", "--plan-topic", f"{ns}/plan",
                       *_topics(ns)) as node:
            _wait_for(lambda: status.last() is not None and status.last().data == "success", 40,
                      "the sim to report success", node)
            ys = [m.pose.pose.position.y for _, m in odom.since(0.0)]
            assert max(ys) > 0.8, f"the robot kept to y <= {max(ys):.2f}: it did not follow the plan"
    finally:
        stop.set()
        publisher.join()
        plan.unregister()
        for r in (status, odom):
            r.close()


@pytest.fixture(scope="module")
def onnx_policy(tmp_path_factory):
    pytest.importorskip("onnxruntime", reason="the ONNX node test needs onnxruntime")
    import torch

    from bevnav.deploy.export import export_onnx
    from bevnav.rl.sac import SACAgent
    from bevnav.runs import make_config

    torch.manual_seed(0)
    cfg = make_config("sac-b", "cpu", sac_overrides={"hidden_dim": 32})
    path = tmp_path_factory.mktemp("onnx") / "policy.onnx"
    return export_onnx(SACAgent(cfg.sac), cfg, path)


class Feeder:
    """Publishes a simulated camera cloud and odometry at 10 Hz from this process; the cloud
    can be stopped or replaced by a malformed one."""

    def __init__(self, ns):
        from bevnav.ros.messages import fill_pointcloud2, set_pose2d
        from bevnav.ros.sim import SimCore

        self.sim = SimCore("square", seed=0)
        self.cloud = self.sim.cloud()
        self.cloud = self.cloud[np.isfinite(self.cloud).all(1)]
        self.fill, self.set_pose = fill_pointcloud2, set_pose2d
        self.pub_cloud = rospy.Publisher(f"{ns}/points", M.sensor.PointCloud2, queue_size=1)
        self.pub_odom = rospy.Publisher(f"{ns}/odom", M.nav.Odometry, queue_size=1)
        self.pub_goal = rospy.Publisher(f"{ns}/goal", M.geometry.PoseStamped, queue_size=1, latch=True)
        self.mode = "good"
        self.last_cloud = None
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def goal(self, x, y):
        g = M.geometry.PoseStamped()
        g.header.frame_id = "odom"
        self.set_pose(g.pose, x, y, 0.0)
        self.pub_goal.publish(g)

    def _cloud_msg(self):
        msg = self.fill(M.sensor.PointCloud2(), M.sensor.PointField, self.cloud, "camera_depth_optical_frame",
                        rospy.Time.now())
        if self.mode == "no_z":
            msg.fields = msg.fields[:2]
        elif self.mode == "nan":
            msg = self.fill(M.sensor.PointCloud2(), M.sensor.PointField, np.full((500, 3), np.nan),
                            "camera_depth_optical_frame", rospy.Time.now())
        elif self.mode == "empty":
            msg = self.fill(M.sensor.PointCloud2(), M.sensor.PointField, np.zeros((0, 3)),
                            "camera_depth_optical_frame", rospy.Time.now())
        return msg

    def _run(self):
        while not self.stop.is_set():
            odom = M.nav.Odometry()
            odom.header.frame_id, odom.header.stamp, odom.child_frame_id = "odom", rospy.Time.now(), "base_link"
            self.set_pose(odom.pose.pose, 0.0, 0.0, 0.0)
            self.pub_odom.publish(odom)
            if self.mode != "silent":
                self.pub_cloud.publish(self._cloud_msg())
                if self.mode == "good":
                    self.last_cloud = time.monotonic()
            time.sleep(0.1)

    def close(self):
        self.stop.set()
        self.thread.join()
        for p in (self.pub_cloud, self.pub_odom, self.pub_goal):
            p.unregister()


def _moving(cmd, since):
    return any(m.linear.x != 0.0 or m.angular.z != 0.0 for _, m in cmd.since(since))


def test_ros_node_runs_an_onnx_policy_stops_on_watchdog_survives_malformed_clouds_and_stops_on_shutdown(
        master, tmp_path, onnx_policy):
    ns = _ns()
    feeder = Feeder(ns)
    cmd = Recorder(f"{ns}/cmd_vel", M.geometry.Twist)
    try:
        with bevnav(tmp_path, "node", "ros-node", "--onnx", str(onnx_policy), *_topics(ns)) as node:
            feeder.goal(3.0, 0.0)
            t = time.monotonic()
            _wait_for(lambda: _moving(cmd, t), 30, "the policy to move the robot", node)
            for _, m in cmd.since(t):
                assert 0.0 <= m.linear.x <= 1.0 and -1.0 <= m.angular.z <= 1.0

            # watchdog: the cloud stops, and the node stops. How soon (watchdog 0.5 s + 0.02 s of the
            # last cloud it received) is tested exactly in test_ros_cloud with a fake clock; here the
            # time runs from the feeder's publish to the recorder's receipt across three processes on
            # two loaded cores, which load stretches (this test failed 2 runs in 6 beside training
            # with a 0.4 s allowance), so the bound here is one only a broken watchdog would miss
            feeder.mode = "silent"
            time.sleep(0.15)
            last = feeder.last_cloud
            _wait_for(lambda: any(m.linear.x == 0.0 and m.angular.z == 0.0 for _, m in cmd.since(last)), 5,
                      "a zero Twist after the cloud stopped", node)
            stop_t = next(tt for tt, m in cmd.since(last) if m.linear.x == 0.0 and m.angular.z == 0.0)
            assert stop_t - last <= 0.5 + 0.02 + 2.0, f"stopped {stop_t - last:.3f} s after the last cloud"
            time.sleep(0.3)
            assert not _moving(cmd, stop_t + 0.05)

            # malformed clouds are dropped with a warning: the node stays up and stopped
            for mode in ("no_z", "nan", "empty"):
                feeder.mode = mode
                time.sleep(0.7)
                assert node.poll() is None
            assert not _moving(cmd, stop_t + 0.05)
            feeder.mode = "good"
            t = time.monotonic()
            _wait_for(lambda: _moving(cmd, t), 15, "the robot to move again on a good cloud", node)

            # shutdown while moving: the last Twist is zero
            node.send_signal(signal.SIGINT)
            assert node.wait(15) == 0
            time.sleep(0.2)
            last_msg = cmd.last()
            assert (last_msg.linear.x, last_msg.angular.z) == (0.0, 0.0)
        log = _log(node)
        assert "missing field(s) z" in log and "without a finite point" in log and "empty cloud" in log
        assert "watchdog: cloud timeout" in log
        assert "policy latency over" in log and "Traceback" not in log
    finally:
        feeder.close()
        cmd.close()


def test_ros_nav_env_passes_check_env_and_matches_nav_env_rewards_against_ros_sim(master, tmp_path):
    from gymnasium.utils.env_checker import check_env

    from bevnav.envs import RosNavEnv, make_env
    from bevnav.robot.history import HistoryConfig
    from bevnav.sim.world import to_base, to_world

    ns = _ns()
    name = f"{ns[1:]}_sim"
    with bevnav(tmp_path, "sim", "ros-sim", "--name", name, "--lockstep", *_topics(ns)) as sim:
        _wait_for(lambda: f"/{name}/reset" in _services(), 30, "the sim's reset service", sim)
        env = RosNavEnv(cloud_topic=f"{ns}/points", odom_topic=f"{ns}/odom", cmd_topic=f"{ns}/cmd_vel",
                        goal_topic=f"{ns}/goal", reset_service=f"/{name}/reset", reset_params=f"/{name}",
                        collision_topic=f"/{name}/collision", lockstep=True, max_steps=30,
                        history=HistoryConfig(frames=1))  # each observation carries the step before's cloud
        try:
            check_env(env.unwrapped, skip_render_check=True)
            # same start, goal and actions as a NavEnv: same rewards and goal observations
            opts = {"start": (-1.0, -1.0, 0.3), "goal": (0.4, -0.6)}
            ref = make_env("square", seed=0)
            obs, _ = env.reset(seed=7, options=opts)
            ref_obs, _ = ref.reset(seed=7, options=opts)
            np.testing.assert_allclose(obs["goal"], ref_obs["goal"], atol=1e-6)
            assert obs["points"].shape == (2048, 3) and not obs["points"][1024:].any()  # no past yet
            rng = np.random.default_rng(0)
            for _ in range(12):
                a = rng.uniform(-1, 1, 2)
                before, pose_before = obs["points"][:1024], env.pose.copy()
                obs, r, term, trunc, _ = env.step(a)
                # the past cloud is the last step's, moved into this step's base_link by the odometry
                seen = before.any(axis=1)
                moved = to_base(to_world(before[seen].astype(np.float64), pose_before), env.pose)
                np.testing.assert_allclose(obs["points"][1024:][seen], moved, atol=1e-4)
                ref_obs, ref_r, ref_term, ref_trunc, _ = ref.step(a)
                assert r == pytest.approx(ref_r, abs=1e-6)
                assert (term, trunc) == (ref_term, ref_trunc)
                np.testing.assert_allclose(obs["goal"], ref_obs["goal"], atol=1e-5)
                np.testing.assert_allclose(obs["prev_action"], ref_obs["prev_action"], atol=1e-6)
                if term:
                    break
        finally:
            env.close()


def _services():
    import rosservice

    try:
        return set(rosservice.get_service_list())
    except Exception:  # noqa: BLE001 - master busy: try again
        return set()


@pytest.mark.parametrize("args, message", [
    (["--scripted", "--cloud-topic", "bad topic"], "--cloud-topic: 'bad topic' is not a legal ROS name"),
    (["--onnx", "missing.onnx"], "no such ONNX file"),
    (["--checkpoint", "missing.pt"], "no such checkpoint"),
    (["--scripted", "--camera-pose", "0 0 1"], "expected 6 numbers"),
])
def test_ros_node_bad_parameters_are_one_line_errors(args, message, capsys):
    assert main(["ros-node", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_subscription_keeper_reconnects_a_subscriber_that_rospy_dropped(master):
    """rospy gives up on a publisher when its connection fails in ways it does not retry; the
    keeper re-subscribes. Closing the subscriber's side of the connection leaves rospy in the
    same state (registered, publisher up, no connection, no retry)."""
    from bevnav.ros.keeper import keep_subscribed

    topic = f"{_ns()}/chatter"
    pub = rospy.Publisher(topic, M.std.String, queue_size=10)
    got = []
    keeper = keep_subscribed(rospy, topic, M.std.String, got.append, grace=0.3)
    try:
        _wait_for(lambda: keeper.sub.get_num_connections() > 0, 10, "the first connection")
        for conn in list(keeper.sub.impl.connections):
            conn.close()
        _wait_for(lambda: keeper.sub.get_num_connections() == 0, 5, "the connection to drop")
        time.sleep(1.0)
        assert keeper.sub.get_num_connections() == 0  # rospy does not reconnect by itself
        end = time.monotonic() + 10
        while keeper.sub.get_num_connections() == 0 and time.monotonic() < end:
            keeper.check()
            time.sleep(0.1)
        assert keeper.resubscribed == 1 and keeper.sub.get_num_connections() == 1
        n = len(got)
        _wait_for(lambda: (pub.publish(M.std.String("hello")), len(got) > n)[1], 5, "a message after reconnecting")
    finally:
        keeper.close()
        pub.unregister()
