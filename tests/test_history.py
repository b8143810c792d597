"""Past clouds in the current frame (bevnav.robot.history): frames, padding, resets, training."""

from __future__ import annotations

import numpy as np
import pytest

from bevnav.envs import make_env, make_vec_env
from bevnav.robot.body import to_base, to_world
from bevnav.robot.history import CloudHistory, HistoryConfig
from bevnav.sim.geometry import box_sdf

N = 1024



def as_spec_fields(h: HistoryConfig) -> dict:
    """A HistoryConfig as the EnvSpec fields that give it."""
    return {"cloud_history": h.frames, "history_stride": h.stride, "history_points": h.points}

def test_to_world_and_to_base_are_inverse_rigid_motions():
    rng = np.random.default_rng(0)
    pts, pose = rng.normal(size=(3, 5, 3)), rng.normal(size=(3, 3))
    back = to_base(to_world(pts, pose), pose)
    assert np.allclose(back, pts)
    w = to_world(np.array([[[1.0, 0.0, 0.5]]]), np.array([[2.0, 3.0, np.pi / 2]]))  # 1 m ahead, facing +y
    assert np.allclose(w, [[[2.0, 4.0, 0.5]]])


def test_the_history_holds_the_last_frames_stride_apart_and_forgets_at_a_reset():
    h = CloudHistory(num_envs=2, num_points=2, cfg=HistoryConfig(frames=2, stride=2))
    pose = np.zeros((2, 3))
    outs = []
    for t in range(1, 6):  # cloud t: both points at x = t (a robot standing still)
        cloud = np.full((2, 2, 3), float(t), np.float32)
        outs.append(h(cloud, pose, np.arange(2)))
    assert outs[0].shape == (2, 6, 3)
    assert np.all(outs[0][:, 2:] == 0)  # no past yet: padding
    assert np.all(outs[2][0, 2:4, 0] == 1) and np.all(outs[2][0, 4:] == 0)  # t = 3: t - 2 = 1, t - 4 unknown
    assert np.all(outs[4][0, 2:4, 0] == 3) and np.all(outs[4][0, 4:, 0] == 1)  # t = 5: 3 and 1
    h.reset([1])
    out = h(np.full((2, 2, 3), 6.0, np.float32), pose, np.arange(2))
    assert np.all(out[0, 2:4, 0] == 4) and np.all(out[1, 2:] == 0)  # env 1 starts over
    with pytest.raises(ValueError, match="history frames: must be >= 1"):
        HistoryConfig(frames=0)


def test_past_clouds_keep_their_first_points_when_cut():
    cfg = HistoryConfig(frames=2, points=3)
    assert cfg.size(1024) == 1024 + 2 * 3 and HistoryConfig(frames=2).size(1024) == 3 * 1024
    h = CloudHistory(num_envs=1, num_points=5, cfg=cfg)
    first = np.arange(15, dtype=np.float32).reshape(1, 5, 3) + 1
    h(first, np.zeros((1, 3)), np.array([0]))
    out = h(first + 100, np.zeros((1, 3)), np.array([0]))
    assert out.shape == (1, 5 + 2 * 3, 3)
    assert np.array_equal(out[0, 5:8], first[0, :3]) and np.all(out[0, 8:] == 0)
    env = make_vec_env("square", num_envs=1, seed=0, **as_spec_fields(cfg))
    assert env.reset(seed=0)[0]["points"].shape == (1, 1030, 3)


def test_an_empty_cloud_stays_padding_when_the_robot_moves():
    h = CloudHistory(num_envs=1, num_points=3, cfg=HistoryConfig(frames=1))
    h(np.zeros((1, 3, 3), np.float32), np.zeros((1, 3)), np.array([0]))  # no return at all
    out = h(np.ones((1, 3, 3), np.float32), np.array([[5.0, -2.0, 1.0]]), np.array([0]))
    assert np.all(out[0, 3:] == 0)  # not the robot's old position seen from its new one


def test_past_points_of_static_obstacles_stay_on_them_while_the_robot_turns_and_drives():
    env = make_vec_env("square", num_envs=1, cloud_history=3, history_stride=2, seed=0)
    obs, _ = env.reset(seed=0)
    assert env.single_observation_space["points"].shape == (4 * N, 3)
    w = env.world
    for t in range(12):
        obs, *_ = env.step(np.array([[-0.6, 0.8]]))  # slow forward, turning left
    pts = to_world(obs["points"][0].astype(np.float64), w.pose[0])
    past = pts[N:][np.any(obs["points"][0, N:] != 0, axis=1)]
    assert len(past) > N  # the past frames are filled after 12 steps
    boxes, cyls = w.boxes[0, :w.nb[0]], w.cyls[0, :w.nc[0]]

    def off_prisms(x, y):  # how far (x, y) lies outside every prism (0 on a side or a top)
        d = [box_sdf(x, y, *b[:5]) for b in boxes] + [np.hypot(x - c[0], y - c[1]) - c[2] for c in cyls]
        return max(min(d), 0.0)

    # every past point is still on a prism it hit (no pedestrians in Square-World): sensor noise only
    dist = np.array([off_prisms(x, y) for x, y, _ in past[::16]])
    assert np.quantile(dist, 0.99) < 0.05


def test_a_policy_trained_with_past_clouds_evaluates_with_them(tmp_path):
    from bevnav.evaluate import evaluate_policy
    from bevnav.train import train
    from bevnav.runs import load_policy, make_config, open_policy

    cfg = make_config("sac-b", world="square", steps=160, num_envs=2, warmup=80, eval_every=10_000, eval_episodes=1,
                      checkpoint_every=10_000, log_every=80, out=str(tmp_path / "run"), device="cpu", threads=1,
                      buffer_size=400, cloud_history=2, history_stride=3, history_points=256)
    train(cfg, progress=False)
    agent, loaded = load_policy(tmp_path / "run" / "policy.pt")
    assert loaded.env.history() == HistoryConfig(frames=2, stride=3, points=256)
    assert agent.step == 160
    policy = open_policy(tmp_path / "run" / "policy.pt")
    report, eps = evaluate_policy(policy, policy.env.for_evaluation(max_steps=20), episodes=2, num_envs=2)
    assert len(eps) == 2 and 0.0 <= report["metrics"]["sr"] <= 1.0
    # the ROS node adds the same past clouds to the robot's: both runners tell it which
    from bevnav.cli import main
    from bevnav.deploy.policy import OnnxPolicy, TorchPolicy

    torch_policy = TorchPolicy(tmp_path / "run" / "policy.pt")
    assert torch_policy.history == HistoryConfig(frames=2, stride=3, points=256)
    assert main(["export", str(tmp_path / "run" / "policy.pt"), "--onnx", str(tmp_path / "p.onnx"), "--verify", "2"]) == 0
    onnx_policy = OnnxPolicy(tmp_path / "p.onnx")
    assert onnx_policy.history == torch_policy.history
    # the same actions on an observation with its past clouds (1024 + 2 x 256 points, some padding)
    env = make_env("square", seed=1, **as_spec_fields(onnx_policy.history))
    obs, _ = env.reset()
    for _ in range(7):
        assert obs["points"].shape == (N + 2 * 256, 3)
        np.testing.assert_allclose(onnx_policy(obs["points"], obs["goal"], obs["prev_action"]),
                                   torch_policy(obs["points"], obs["goal"], obs["prev_action"]), atol=1e-4, rtol=0)
        obs, *_ = env.step(np.array([0.5, 0.3]))


def test_the_ros_node_moves_the_past_clouds_with_the_odometry_and_forgets_them_at_a_stop():
    from bevnav.deploy.cloud import CloudConfig
    from bevnav.ros.node import NodeConfig, NodeCore

    seen = []

    def policy(points, goal, prev_action):
        seen.append(points.copy())
        return np.zeros(2)

    cfg = NodeConfig(cloud=CloudConfig(num_points=4), history=HistoryConfig(frames=1, stride=1))
    core = NodeCore(policy, cfg)
    to_base = np.eye(4)  # the cloud comes in base_link already
    for t, x in ((0.0, 0.0), (0.1, 1.0)):  # the robot drives 1 m forward between the ticks
        core.on_cloud(np.array([[3.0 - x, 0.0, 0.5]]), to_base, t)  # a pillar at x = 3 m in the odometry frame
        core.on_odom((x, 0.0, 0.0), t)
        if t == 0.0:
            core.on_goal((10.0, 0.0))
        assert core.tick(t).reason == "policy"
    assert seen[0].shape == (8, 3) and np.all(seen[0][4:] == 0)  # no past at the first tick
    np.testing.assert_allclose(seen[1][4:], [[2.0, 0.0, 0.5]] * 4, atol=1e-6)  # seen 1 m closer now
    assert core.tick(5.0).reason == "cloud timeout"  # a stop forgets the past
    core.on_cloud(np.array([[1.0, 0.0, 0.5]]), to_base, 5.0)
    core.on_odom((2.0, 0.0, 0.0), 5.0)
    core.tick(5.0)
    assert np.all(seen[-1][4:] == 0)


def test_past_clouds_are_refused_for_depth_methods_and_a_stride_below_one():
    from bevnav.errors import BevnavError
    from bevnav.runs import make_config

    with pytest.raises(BevnavError, match="cloud_history: dmcl sees depth images"):
        make_config("dmcl", cloud_history=2)
    with pytest.raises(BevnavError, match="history_stride: must be >= 1"):
        make_config("bevnav", cloud_history=2, history_stride=0)


def test_a_recipe_with_past_clouds_leaves_them_out_for_a_depth_method():
    from bevnav.runs import recipe_config

    memory = recipe_config("bevnav", "frozen-memory").env
    assert (memory.cloud_history, memory.history_stride, memory.history_points) == (3, 3, 256)
    depth = recipe_config("dmcl", "frozen-memory")
    assert depth.env.cloud_history == 0 and depth.sac.frame_stack == 3 and depth.freeze_encoder_at == 20_000
