"""NavEnv / NavVecEnv: reward (paper eq. 1), terminations, determinism, Gymnasium API."""

import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import bevnav
from bevnav.envs import make_env, make_vec_env

FORWARD = np.array([1.0, 0.0])  # v = 1 m/s, w = 0


def test_collision_ends_episode_with_minus_100(open_world):
    env = make_env(open_world)
    env.reset(seed=0, options={"start": (0.0, 4.0, math.pi / 2), "goal": (-3.0, 0.0)})  # facing the wall 1 m away
    for _ in range(20):
        obs, r, term, trunc, info = env.step(FORWARD)
        if term:
            break
    assert term and not trunc
    assert r == -100.0 and info["collision"] and not info["is_success"]
    assert info["min_obstacle_distance"] < 0


def test_reaching_the_goal_gives_plus_80(open_world):
    env = make_env(open_world)
    env.reset(seed=0, options={"start": (0.0, 0.0, 0.0), "goal": (1.05, 0.0)})
    rewards = []
    for _ in range(20):
        obs, r, term, trunc, info = env.step(FORWARD)
        rewards.append(r)
        if term:
            break
    assert term and info["is_success"] and not info["collision"]
    assert rewards[-1] == 80.0 and len(rewards) == 9  # 0.1 m per step: within 0.2 m after 9 steps
    assert info["path_length"] == pytest.approx(0.9)
    assert info["optimal_path_length"] == pytest.approx(1.05)


@pytest.mark.parametrize("vw, pw, stall", [(1.0, 1.0, 0.0), (0.5, 10.0, 0.0), (0.5, 10.0, 0.7)])
def test_shaping_term_equals_v_minus_abs_w_plus_progress(open_world, vw, pw, stall):
    env = make_env(open_world, velocity_weight=vw, progress_weight=pw, stall_penalty=stall)
    obs, _ = env.reset(seed=1, options={"start": (0.0, 0.0, 0.3), "goal": (-3.0, -3.0)})
    rng = np.random.default_rng(0)
    d_prev = obs["goal"][0]
    for k in range(10):
        a = rng.uniform(-1, 1, 2)
        if k % 3 == 0:
            a[0] = -0.95  # v = 0.025 m/s: standing (almost) still
        obs, r, term, trunc, info = env.step(a)
        v, w = (a[0] + 1) / 2, a[1]
        expected = vw * (v - abs(w)) + pw * (d_prev - obs["goal"][0]) - stall * (v < 0.05)
        assert r == pytest.approx(expected, abs=1e-4)
        np.testing.assert_allclose(obs["prev_action"], [v, w], atol=1e-6)
        d_prev = obs["goal"][0]


def test_timeout_truncates_not_terminates(open_world):
    env = make_env(open_world, max_steps=5)
    env.reset(seed=0, options={"start": (0.0, 0.0, 0.0), "goal": (3.0, 0.0)})
    for i in range(5):
        _, _, term, trunc, info = env.step(np.array([-1.0, 0.5]))  # turn in place
    assert trunc and not term and info["timeout"] and info["time"] == pytest.approx(0.5)
    with pytest.raises(RuntimeError):
        env.step(FORWARD)


def test_goal_observation_is_distance_and_heading_error(open_world):
    env = make_env(open_world)
    obs, _ = env.reset(seed=0, options={"start": (1.0, 1.0, math.pi / 2), "goal": (1.0, 4.0)})
    np.testing.assert_allclose(obs["goal"], [3.0, 0.0], atol=1e-6)
    obs, _ = env.reset(seed=0, options={"start": (1.0, 1.0, 0.0), "goal": (1.0, 4.0)})
    np.testing.assert_allclose(obs["goal"], [3.0, math.pi / 2], atol=1e-6)


def test_nan_or_inf_action_raises_and_leaves_state_unchanged(open_world):
    env = make_env(open_world)
    env.reset(seed=0)
    env.step(np.array([0.3, 0.1]))
    pose = env.world.pose.copy()
    for bad in ([np.nan, 0.0], [0.0, np.inf]):
        with pytest.raises(ValueError):
            env.step(np.array(bad))
    np.testing.assert_array_equal(env.world.pose, pose)
    _, r, *_ = env.step(np.array([5.0, 0.0]))  # finite actions are clipped to [-1, 1]
    assert env.world.vel[0, 0] == pytest.approx(1.0)


def rollout(env, seed, n, actions_seed=0):
    rng = np.random.default_rng(actions_seed)
    obs, _ = env.reset(seed=seed)
    traj = [obs["points"].copy()]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2))
        traj.append((obs["points"].copy(), r, env.world.pose.copy()))
        if term or trunc:
            obs, _ = env.reset()
    return traj


def test_same_seed_gives_same_trajectory():
    a = rollout(make_env("square"), 3, 60)
    b = rollout(make_env("square"), 3, 60)
    c = rollout(make_env("square"), 4, 60)
    for x, y in zip(a[1:], b[1:]):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1] == y[1]
        np.testing.assert_array_equal(x[2], y[2])
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize("peds", [0, 5])
def test_episode_sequence_does_not_depend_on_the_policy(peds):
    """Env i's k-th episode (start, goal, boxes, pedestrians) is fixed by the seed alone, so
    two policies evaluated on one seed meet the same episodes (sensor noise has its own stream)."""
    def episodes(policy, n=4, envs=3):
        vec = make_vec_env("lobby" if peds else "square", pedestrians=peds, num_envs=envs, max_steps=30)
        vec.reset(seed=7)
        got = [[(vec.world.pose[e].copy(), vec.world.goal[e].copy(), vec.world.boxes[e].copy())] for e in range(envs)]
        if peds:
            for e in range(envs):
                got[e][0] += (vec.world.crowd.pos[e].copy(),)
        done = np.zeros(envs, bool)
        while min(map(len, got)) < n:
            _, _, term, trunc, _ = vec.step(policy(envs))
            for e in np.flatnonzero(done):  # next_step autoreset: env e started a new episode
                ep = (vec.world.pose[e].copy(), vec.world.goal[e].copy(), vec.world.boxes[e].copy())
                got[e].append(ep + ((vec.world.crowd.pos[e].copy(),) if peds else ()))
            done = term | trunc
        return [g[:n] for g in got]

    rng = np.random.default_rng(1)
    a = episodes(lambda E: np.tile(FORWARD, (E, 1)))  # straight on: short episodes
    b = episodes(lambda E: rng.uniform(-1, 1, (E, 2)))  # wandering: other lengths
    for ea, eb in zip(a, b):
        for x, y in zip(ea, eb):
            for u, v in zip(x, y):
                np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize("mode, world, peds, N", [("next_step", "square", 0, 3), ("same_step", "square", 0, 3),
                                                  ("next_step", "lobby", 10, 5)])  # N >= 4: threaded kernels
def test_vector_env_equals_n_single_envs_under_the_same_seeds(mode, world, peds, N):
    T = 80
    vec = make_vec_env(world, pedestrians=peds, num_envs=N, max_steps=25, autoreset_mode=mode)
    singles = [make_env(world, pedestrians=peds, max_steps=25) for _ in range(N)]
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (T, N, 2))
    vobs, _ = vec.reset(seed=10)
    sobs = [s.reset(seed=10 + i)[0] for i, s in enumerate(singles)]
    for i in range(N):
        np.testing.assert_array_equal(vobs["points"][i], sobs[i]["points"])
    pending = [False] * N
    for t in range(T):
        vobs, vr, vterm, vtrunc, vinfo = vec.step(acts[t])
        for i, s in enumerate(singles):
            if pending[i]:  # next_step: this step resets env i
                o, _ = s.reset()
                pending[i] = False
                np.testing.assert_array_equal(vobs["points"][i], o["points"])
                assert vr[i] == 0.0
                continue
            o, r, term, trunc, info = s.step(acts[t, i])
            assert vr[i] == pytest.approx(r) and vterm[i] == term and vtrunc[i] == trunc
            if term or trunc:
                if mode == "same_step":
                    np.testing.assert_array_equal(vinfo["final_obs"][i]["points"], o["points"])
                    o, _ = s.reset()
                else:
                    pending[i] = True
            np.testing.assert_array_equal(vobs["points"][i], o["points"])
            np.testing.assert_array_equal(vobs["goal"][i], o["goal"])


@pytest.mark.parametrize("world", ["square", "lobby"])
def test_check_env_passes(world):
    env = make_env(world, pedestrians=0)
    check_env(env, skip_render_check=True)


def test_registered_ids_make_envs():
    import gymnasium as gym

    env = gym.make("bevnav/Square-v0")
    obs, _ = env.reset(seed=0)
    assert obs["points"].shape == (1024, 3)
    env = gym.make("bevnav/Lobby-v0", max_episode_steps=None)
    assert env.unwrapped.world.scenario.name == "lobby"


def test_depth_image_option_adds_depth_observation(open_world):
    env = make_env(open_world, depth_image=True)
    obs, _ = env.reset(seed=0)
    assert obs["depth"].shape == (60, 80) and env.observation_space.contains(obs)


def test_vlp16_sensor_option():
    env = make_env("square", sensor="vlp16")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert np.all(obs["points"][:, 0] >= -1e-3)


def test_top_level_names():
    assert callable(bevnav.make_env) and callable(bevnav.make_vec_env)


def test_nearest_obstacle_kind_tells_walls_random_boxes_and_pedestrians_apart():
    from bevnav.sim.world import BatchedWorld

    w = BatchedWorld("lobby", num_envs=1, pedestrians=5)
    w.reset_env(0, np.random.default_rng(0))
    ncs = w.num_static_cyls
    w.pose[0, :2] = w.boxes[0, 0, :2]  # inside the scenario's first static box
    assert w.nearest_obstacle_kind(0) == "static"
    w.pose[0, :2] = w.cyls[0, ncs, :2]  # on the first pedestrian
    assert w.nearest_obstacle_kind(0) == "pedestrian"
    sq = BatchedWorld("square", num_envs=1)
    sq.reset_env(0, np.random.default_rng(0))
    assert sq.nb[0] > sq.num_static_boxes  # Square-World has random boxes
    sq.pose[0, :2] = sq.boxes[0, sq.num_static_boxes, :2]
    assert sq.nearest_obstacle_kind(0) == "box"
    sq.pose[0, :2] = sq.boxes[0, 0, :2]
    assert sq.nearest_obstacle_kind(0) == "static"


def test_contact_bearing_is_the_direction_of_the_nearest_obstacle_point_from_the_heading():
    from bevnav.sim.world import BatchedWorld

    w = BatchedWorld("square", num_envs=1)
    w.boxes[0, 0] = (0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0)  # one 2 x 2 m box at the origin, nothing else
    w.nb[0], w.nc[0] = 1, 0
    w.pose[0] = (3.0, 0.0, 0.0)  # 2 m east of the box's east face
    for heading, bearing in ((np.pi, 0.0), (np.pi / 2, 90.0), (-np.pi / 2, -90.0), (0.0, 180.0)):
        w.pose[0, 2] = heading  # facing it, box on the left, box on the right, box behind
        assert abs(w.contact_bearing(0)) == pytest.approx(abs(bearing), abs=1e-6)
        assert np.sign(w.contact_bearing(0)) == np.sign(bearing) or bearing in (0.0, 180.0)


@pytest.mark.parametrize("footprint, collides", [(None, True), ("p3dx", False)])
def test_driving_along_a_wall_collides_with_the_disc_but_not_with_the_p3dx_footprint(open_world, footprint, collides):
    env = make_env(open_world, collision="footprint" if footprint else "disc")
    # heading east, base_link 0.25 m below the wall's face (y = 4.9): inside the 0.3 m disc, but
    # 0.06 m clear of the 0.19 m half-width of the real robot
    env.reset(seed=0, options={"start": (0.0, 3.0, 0.0), "goal": (3.0, 0.0)})
    env.unwrapped.world.pose[0] = (0.0, 4.65, 0.0)  # (a start there has no planner path: spawns use the disc)
    obs, r, term, trunc, info = env.step(np.array([-1.0, 0.0]))  # v = 0: stand still
    assert bool(info["collision"]) == collides
    if not collides:
        assert info["min_obstacle_distance"] == pytest.approx(4.9 - 4.65 - 0.1906, abs=1e-6)


@pytest.mark.parametrize("footprint, kind, bearing", [(None, "box", 90.0), ("p3dx", "static", 180.0)])
def test_nearest_obstacle_is_measured_from_the_collision_model(footprint, kind, bearing):
    from bevnav.sim.world import P3DX_FOOTPRINT, BatchedWorld, RobotConfig

    w = BatchedWorld("square", num_envs=1, robot=RobotConfig(footprint=P3DX_FOOTPRINT if footprint else None))
    nsb = w.num_static_boxes
    w.boxes[0, :nsb] = (100.0, 100.0, 0.0, 0.5, 0.5, 0.0, 1.0)  # every static box far away, but:
    # a static box 0.26 m behind base_link, overlapping the P3-DX's rear (x = -0.266) by 6 mm
    w.boxes[0, 0] = (-0.76, 0.0, 0.0, 0.5, 0.5, 0.0, 1.0)
    # a random box 0.22 m to the left: nearer to base_link, 3 cm clear of the body's side (0.19 m)
    w.boxes[0, nsb] = (0.0, 0.72, 0.0, 0.5, 0.5, 0.0, 1.0)
    w.nb[0], w.nc[0] = nsb + 1, 0
    w.pose[0] = (0.0, 0.0, 0.0)
    got_kind, got_bearing = w.nearest_obstacle(0)
    assert got_kind == kind and abs(got_bearing) == pytest.approx(bearing, abs=1e-6)  # +-180: behind
    assert w.clearances()[0][0] < 0  # both models collide here, each with a different obstacle


def test_the_pedestrian_nearest_the_robot_is_the_one_hit_with_either_collision_model():
    from bevnav.sim.world import BatchedWorld, robot_config

    for model in ("disc", "footprint"):
        w = BatchedWorld("lobby", num_envs=1, pedestrians=5, robot=robot_config(model))
        w.reset_env(0, np.random.default_rng(0))
        ncs = w.num_static_cyls
        for p in (0, 3):
            w.pose[0, :2] = w.cyls[0, ncs + p, :2] + (0.2, 0.0)  # overlapping pedestrian p
            assert w.nearest_pedestrian(0) == p
    assert BatchedWorld("square", num_envs=1).nearest_pedestrian(0) == -1


def test_a_pedestrian_is_in_the_cloud_in_front_of_the_camera_and_not_behind_it():
    from bevnav.sim.world import BatchedWorld

    w = BatchedWorld("lobby", num_envs=2, pedestrians=1)
    for e in range(2):
        w.reset_env(e, np.random.default_rng(e))
    w.nb[:], w.nc[:] = 0, w.num_static_cyls + 1  # no walls or boxes: only the scenario's pillars and the pedestrian
    w.cyls[:, :w.num_static_cyls, 0] = 1e3  # pillars far away
    ped = w.cyls[:, w.num_static_cyls]
    ped[:, :2] = (0.0, 0.0)
    w.pose[0] = (-3.0, 0.0, 0.0)  # 3 m west, facing it
    w.pose[1] = (-3.0, 0.0, np.pi)  # 3 m west, facing away
    points, _ = w.observe(np.array([0, 1]))
    assert w.pedestrians_in_cloud(points).tolist() == [[True], [False]]
    w.pose[:, :2] = (0.1, 0.0)  # on the pedestrian: an empty cloud (all zeros, base_link's origin) shows nothing
    assert not w.pedestrians_in_cloud(np.zeros_like(points)).any()
    assert BatchedWorld("square", num_envs=2).pedestrians_in_cloud(points).shape == (2, 0)
