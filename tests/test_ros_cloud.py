"""The ROS bridge's pieces that need no ROS: cloud preparation (the sensor's rules), PointCloud2
decoding, frames, tf chains and the node's safety logic."""

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from bevnav.deploy.cloud import CloudConfig, camera_to_base, parse_pose, prepare_cloud, sample_indices
from bevnav.deploy.policy import GoalSeeker
from bevnav.envs import make_env
from bevnav.ros.messages import CloudError, decode_pointcloud2, fill_pointcloud2, set_transform, transform_to_matrix
from bevnav.ros.node import NodeConfig, NodeCore
from bevnav.ros.sim import SimCore, raw_cloud, sensor_to_base
from bevnav.ros.tf import TransformTree
from bevnav.sim import D435


def _rows(a, decimals=4):
    return {tuple(r) for r in np.round(np.asarray(a, np.float64), decimals)}


def test_prepared_raw_camera_cloud_keeps_exactly_the_returns_the_sensor_kernel_keeps():
    # no noise, and room for every ray: the kernel then returns each valid return (once or
    # repeated), so the sets of points must match
    sensor = D435.with_(noise_std=0.0, num_points=D435.columns * D435.rows)
    env = make_env("square", sensor=sensor, seed=4)
    obs, _ = env.reset()
    kernel = _rows(obs["points"])
    raw = raw_cloud(env.world, 0, None, noise=False)
    mine = prepare_cloud(raw, sensor_to_base(sensor), np.random.default_rng(0), CloudConfig.from_sensor(sensor))
    assert len(kernel) > 1000
    assert _rows(mine) == kernel


def test_sampling_rule_keeps_every_return_once_when_few_and_samples_without_repeats_when_many():
    rng = np.random.default_rng(0)
    few = sample_indices(10, 1024, rng)
    assert len(few) == 1024 and set(few[:10]) == set(range(10)) and few.max() < 10
    many = sample_indices(5000, 1024, rng)
    assert len(set(many)) == 1024 and many.max() < 5000


def test_prepare_cloud_drops_nan_out_of_range_and_floor_points_and_pads_with_zeros():
    cfg = CloudConfig(num_points=8)
    optical = np.array([[0.0, 0.0, 2.0],  # 2 m ahead, at camera height: kept
                        [np.nan, 0.0, 2.0],  # NaN: dropped
                        [0.0, 0.0, 0.1],  # closer than 0.3 m: dropped
                        [0.0, 0.0, 12.0],  # beyond 10 m: dropped
                        [0.0, 0.34, 2.0]])  # 0.34 m below the camera = 0.01 m above the floor: dropped
    out = prepare_cloud(optical, camera_to_base(), np.random.default_rng(0), cfg)
    np.testing.assert_allclose(out, np.tile([2.0, 0.0, 0.35], (8, 1)), atol=1e-6)
    empty = prepare_cloud(optical[1:], camera_to_base(), np.random.default_rng(0), cfg)
    assert empty.shape == (8, 3) and not empty.any()  # padding rows, as the env's empty cloud
    lidar = CloudConfig(num_points=4, range_axis="norm")
    kept = prepare_cloud(np.array([[0.1, 0.0, 0.2], [3.0, 4.0, 0.5]]), None, np.random.default_rng(0), lidar)
    np.testing.assert_allclose(kept, np.tile([3.0, 4.0, 0.5], (4, 1)))


def test_optical_frame_axes_map_to_base_link():
    t = camera_to_base()
    R = t[:3, :3]
    np.testing.assert_allclose(R @ [0, 0, 1], [1, 0, 0], atol=1e-12)  # optical z (forward) -> x
    np.testing.assert_allclose(R @ [1, 0, 0], [0, -1, 0], atol=1e-12)  # optical x (right) -> -y
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, -1], atol=1e-12)  # optical y (down) -> -z
    np.testing.assert_allclose(t[:3, 3], D435.mount)
    np.testing.assert_allclose(parse_pose("0 0 0.35 -pi/2 0 -pi/2"), t, atol=1e-12)
    np.testing.assert_allclose(parse_pose("1,2,3,0,0,0.5*pi")[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    with pytest.raises(ValueError, match="6 numbers"):
        parse_pose("0 0 0.35")
    with pytest.raises(ValueError, match="not a number"):
        parse_pose("0 0 0.35 -pi/2 0 tau")


def _fields(*names, datatype=7, step=4):
    return [SimpleNamespace(name=n, offset=step * i, datatype=datatype, count=1) for i, n in enumerate(names)]


def _cloud_msg(points, organized=None):
    msg = SimpleNamespace(header=SimpleNamespace(frame_id="", stamp=None))
    return fill_pointcloud2(msg, lambda **kw: SimpleNamespace(**kw), points, "cam", 0, organized)


def test_pointcloud2_round_trip_organized_and_unorganized():
    pts = np.random.default_rng(0).normal(size=(12, 3)).astype(np.float32)
    pts[3] = np.nan
    np.testing.assert_array_equal(decode_pointcloud2(_cloud_msg(pts)), pts.astype(np.float64))
    msg = _cloud_msg(pts, organized=(3, 4))
    assert (msg.height, msg.width, msg.is_dense) == (3, 4, False)
    np.testing.assert_array_equal(decode_pointcloud2(msg), pts.astype(np.float64))


def test_pointcloud2_with_padding_big_endian_float64_and_extra_fields_decodes():
    pts = np.arange(12.0).reshape(4, 3)
    rec = np.zeros(4, dtype=[("rgb", ">f4"), ("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("pad", "V4")])
    rec["x"], rec["y"], rec["z"] = pts.T
    row = rec.tobytes()
    msg = SimpleNamespace(fields=[SimpleNamespace(name="rgb", offset=0, datatype=7, count=1)]
                          + [SimpleNamespace(name=n, offset=4 + 8 * i, datatype=8, count=1) for i, n in enumerate("xyz")],
                          is_bigendian=True, height=2, width=2, point_step=32, row_step=64 + 8,
                          data=row[:64] + b"\0" * 8 + row[64:] + b"\0" * 8)
    np.testing.assert_array_equal(decode_pointcloud2(msg), pts)


def test_malformed_pointcloud2_raises_cloud_error():
    good = _cloud_msg(np.zeros((4, 3), np.float32))
    no_z = SimpleNamespace(**{**vars(good), "fields": _fields("x", "y")})
    with pytest.raises(CloudError, match="missing field"):
        decode_pointcloud2(no_z)
    ints = SimpleNamespace(**{**vars(good), "fields": _fields("x", "y", "z", datatype=5)})
    with pytest.raises(CloudError, match="datatype"):
        decode_pointcloud2(ints)
    short = SimpleNamespace(**{**vars(good), "data": good.data[:20]})
    with pytest.raises(CloudError, match="bytes"):
        decode_pointcloud2(short)
    empty = _cloud_msg(np.zeros((0, 3), np.float32))
    assert decode_pointcloud2(empty).shape == (0, 3)


def _xform(t=(0.0, 0.0, 0.0), rot=None):
    return SimpleNamespace(translation=SimpleNamespace(x=t[0], y=t[1], z=t[2]),
                           rotation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0))


def test_transform_message_round_trip_and_tf_chains():
    for mat in (camera_to_base(), parse_pose("1 -2 0.5 0.3 -1.2 2.9"), parse_pose("0 0 0 pi 0 0")):
        msg = _xform()
        set_transform(msg, mat)
        np.testing.assert_allclose(transform_to_matrix(msg), mat, atol=1e-9)
    tree = TransformTree()
    odom_base = parse_pose("2 1 0 0 0 pi/2")
    tree.set("odom", "base_link", odom_base)
    tree.set("/base_link", "camera_link", parse_pose("0.1 0 0.3 0 0 0"))
    tree.set("camera_link", "camera_optical", parse_pose("0 0 0 -pi/2 0 -pi/2"))
    got = tree.lookup("base_link", "camera_optical")
    np.testing.assert_allclose(got, parse_pose("0.1 0 0.3 -pi/2 0 -pi/2"), atol=1e-12)
    np.testing.assert_allclose(tree.lookup("camera_optical", "base_link"), np.linalg.inv(got), atol=1e-12)
    np.testing.assert_allclose(tree.lookup("odom", "camera_link")[:3, 3], [2.0, 1.1, 0.3], atol=1e-12)
    assert tree.lookup("base_link", "map") is None


class _Clock:
    def __init__(self):
        self.t = 100.0


def _node(policy=None, **kw):
    return NodeCore(policy or GoalSeeker(), NodeConfig(**kw))


def _feed(core, now, pose=(0.0, 0.0, 0.0)):
    core.on_cloud(np.array([[0.0, 0.0, 3.0]]), camera_to_base(), now)
    core.on_odom(pose, now)


def test_node_drives_only_with_fresh_cloud_odometry_and_a_goal():
    core = _node()
    assert core.tick(0.0).reason == "no cloud"
    _feed(core, 0.0)
    assert core.tick(0.05).reason == "no goal"
    core.on_goal((2.0, 0.0))
    cmd = core.tick(0.1)
    assert cmd.reason == "policy" and cmd.v > 0.5 and abs(cmd.w) < 1e-9 and cmd.latency is not None
    np.testing.assert_allclose(core.observation()["prev_action"], [cmd.v, cmd.w])
    assert core.tick(0.6).reason == "cloud timeout"  # 0.6 s after the last cloud
    np.testing.assert_array_equal(core.prev, [0.0, 0.0])  # a stop is the new previous action


def test_node_watchdog_stops_a_moving_robot_as_soon_as_the_cloud_is_half_a_second_old():
    core = _node()
    _feed(core, 0.0)
    core.on_goal((5.0, 0.0))
    core.on_odom((0.0, 0.0, 0.0), 0.45)
    assert core.tick(0.1).reason == "policy"
    assert core.watchdog(0.49) is None
    cmd = core.watchdog(0.51)
    assert (cmd.v, cmd.w, cmd.reason) == (0.0, 0.0, "cloud timeout")
    assert core.watchdog(0.6) is None  # already stopped: no repeated stops


def test_node_stops_at_the_goal_and_waits_for_a_new_one():
    core = _node()
    _feed(core, 0.0, pose=(1.9, 0.0, 0.0))
    core.on_goal((2.0, 0.05))
    assert core.tick(0.1).reason == "goal reached"
    _feed(core, 0.2, pose=(1.5, 0.0, 0.0))
    assert core.tick(0.2).reason == "no goal"
    core.on_goal((3.0, 0.0))
    assert core.tick(0.25).reason == "policy"


def test_with_subgoals_the_node_sends_the_policy_along_the_plan_and_stops_at_the_goal():
    seen = []
    policy = lambda p, g, a: (seen.append(np.array(g)), np.array([0.0, 0.0]))[1]
    core = _node(policy=policy, subgoals=1.0)
    _feed(core, 0.0)
    core.on_goal((2.0, 2.0))
    core.tick(0.05)  # no plan yet: the goal itself
    np.testing.assert_allclose(seen[-1], [np.hypot(2, 2), np.pi / 4], rtol=1e-6)
    core.on_plan([[0.0, 0.0], [0.0, 2.0], [2.0, 2.0]])  # round the corner, left first
    core.tick(0.1)
    np.testing.assert_allclose(seen[-1], [1.0, np.pi / 2], rtol=1e-6)  # 1 m along: straight to the left
    _feed(core, 0.15, pose=(0.0, 1.5, 0.0))
    core.tick(0.15)
    np.testing.assert_allclose(seen[-1], [np.hypot(0.5, 0.5), np.pi / 4], rtol=1e-6)  # past the corner
    core.on_goal((5.0, 0.0))  # a new goal drops the old plan
    core.tick(0.2)
    np.testing.assert_allclose(seen[-1][0], np.hypot(5.0, 1.5), rtol=1e-6)
    _feed(core, 0.25, pose=(4.9, 0.0, 0.0))
    core.on_plan([[0.0, 1.5], [5.0, 0.0]])
    assert core.tick(0.3).reason == "goal reached"  # the goal's radius, not the subgoal's


def test_node_stops_on_a_nan_action():
    core = _node(policy=lambda p, g, a: np.array([np.nan, 0.0]))
    _feed(core, 0.0)
    core.on_goal((3.0, 0.0))
    cmd = core.tick(0.1)
    assert (cmd.v, cmd.w, cmd.reason) == (0.0, 0.0, "non-finite action")


def test_node_drops_empty_and_all_nan_clouds_and_keeps_the_watchdog_running():
    core = _node()
    _feed(core, 0.0)
    core.on_goal((3.0, 0.0))
    assert "empty" in core.on_cloud(np.zeros((0, 3)), camera_to_base(), 0.3)
    assert "NaN" in core.on_cloud(np.full((50, 3), np.nan), camera_to_base(), 0.4)
    core.on_odom((0.0, 0.0, 0.0), 0.55)
    assert core.tick(0.55).reason == "cloud timeout"  # the dropped clouds did not count as fresh


def test_node_observation_equals_the_env_observation_of_the_same_state():
    sim = SimCore("square", seed=2)
    sim.step(0.6, 0.3)
    obs = sim.env._last_obs
    core = _node()
    core.on_cloud(sim.cloud(), sensor_to_base(D435), 0.0)
    core.on_odom(sim.world.pose[0], 0.0)
    core.on_goal(sim.world.goal[0])
    core.prev = np.array([0.6, 0.3])
    mine = core.observation()
    np.testing.assert_array_equal(mine["goal"], obs["goal"])
    np.testing.assert_allclose(mine["prev_action"], obs["prev_action"])
    assert mine["points"].shape == obs["points"].shape == (1024, 3)
    # same sensor rules, different noise draws: the clouds cover the same region
    for k in range(3):
        assert abs(np.median(mine["points"][:, k]) - np.median(obs["points"][:, k])) < 0.15


def test_sim_core_steps_velocities_and_ends_episodes_on_collision():
    sim = SimCore("square", seed=0, start=(0.0, 0.0, 0.0))
    sim.step(1.0, 0.0)
    np.testing.assert_allclose(sim.world.pose[0], [0.1, 0.0, 0.0], atol=1e-9)
    for _ in range(400):
        sim.step(1.0, 0.0)
        if sim.status != "running":
            break
    assert sim.status == "collision"
    x = sim.world.pose[0, 0]
    sim.step(1.0, 0.0)
    assert sim.world.pose[0, 0] == x  # the finished episode holds until a reset
    sim.reset(seed=1)
    assert sim.status == "running"


def test_importing_bevnav_and_its_ros_package_does_not_import_rospy():
    code = ("import sys, bevnav, bevnav.envs, bevnav.ros, bevnav.ros.node, bevnav.ros.sim, bevnav.ros.env; from bevnav.envs import NavEnv; "
            "assert 'rospy' not in sys.modules, 'rospy imported'")
    subprocess.run([sys.executable, "-c", code], check=True, env={"NUMBA_NUM_THREADS": "1", "PATH": ""})
