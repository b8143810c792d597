"""Pictures of the simulator: env rgb_array frames and the ``bevnav render`` command."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest

from bevnav.cli import main
from bevnav.deploy.policy import GoalSeeker
from bevnav.envs import make_env, make_vec_env
from bevnav.sim.geometry import clearance
from bevnav.sim.render import ROBOT_COLOUR, Renderer
from bevnav.sim.world import to_world


def _rgb(hex_colour: str) -> np.ndarray:
    return np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])


def _robot_pixels(frame: np.ndarray, renderer: Renderer, xy) -> int:
    """How many pixels within half the robot's drawn radius of its centre have the robot's colour."""
    ax = renderer.ax_world
    cx, cy = ax.transData.transform(xy)
    ex, _ = ax.transData.transform((xy[0] + renderer.world.robot.radius, xy[1]))
    r = max(1.0, 0.5 * (ex - cx))
    H = frame.shape[0]
    rows, cols = np.mgrid[0:H, 0:frame.shape[1]]
    near = (cols + 0.5 - cx) ** 2 + (H - rows - 0.5 - cy) ** 2 <= r**2
    match = np.abs(frame.astype(int) - _rgb(ROBOT_COLOUR)).max(axis=2) <= 12
    return int((near & match).sum())


@pytest.mark.parametrize("world, pedestrians", [("square", 0), ("lobby", 10)])
def test_rgb_array_frame_is_an_image_with_the_robot_where_it_is(world, pedestrians):
    env = make_env(world, pedestrians=pedestrians, seed=3, render_mode="rgb_array")
    env.reset()
    for _ in range(3):
        env.step(np.array([0.0, 0.2], np.float32))
    frame = env.render()
    assert frame.shape == (640, 1280, 3) and frame.dtype == np.uint8
    assert frame.reshape(-1, 3).std(axis=0).min() > 5.0  # not blank
    assert _robot_pixels(frame, env._renderer, env.world.pose[0, :2]) >= 4
    # the next frame moves with the robot and stays the same size
    env.step(np.array([1.0, 0.0], np.float32))
    frame2 = env.render()
    assert frame2.shape == frame.shape and not np.array_equal(frame, frame2)
    env.close()


def test_vector_env_renders_one_frame_per_env():
    env = make_vec_env("square", num_envs=2, seed=0, render_mode="rgb_array")
    env.reset()
    frames = env.render()
    assert len(frames) == 2 and all(f.shape == (640, 1280, 3) for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # different episodes, different pictures
    env.close()


def test_renderer_draws_without_points_or_trajectory():
    env = make_env("square", seed=0)
    env.reset()
    r = Renderer(env.world, size=(640, 320))
    frame = r.draw(0, None, [])
    assert frame.shape == (320, 640, 3) and frame.dtype == np.uint8
    r.close()


def test_sensor_points_drawn_in_the_world_lie_on_obstacle_surfaces():
    env = make_env("square", seed=5)
    obs, _ = env.reset()
    for _ in range(5):
        obs, *_ = env.step(np.array([0.0, 0.3], np.float32))
    w = env.world
    p = obs["points"].astype(np.float64)
    p = p[np.any(p != 0.0, axis=1)]
    xy = to_world(p, w.pose[0])[:, :2]
    d = clearance(np.ascontiguousarray(xy[None]), w.boxes, w.nb, w.cyls, w.nc, 3.0)[0]
    assert np.median(np.abs(d)) < 0.02 and np.abs(d).max() < 0.1  # 1 cm sensor noise


def test_the_goal_seeker_render_drives_with_turns_toward_the_goal_and_slows_near_it():
    goal_driver = lambda goal: GoalSeeker()(None, goal, None)  # render --driver goal, eval --scripted, ros-node --scripted
    far = goal_driver(np.array([5.0, 0.0]))
    near = goal_driver(np.array([0.3, 0.0]))
    left = goal_driver(np.array([5.0, 1.0]))
    behind = goal_driver(np.array([5.0, -3.0]))
    assert far[0] == pytest.approx(1.0) and far[1] == pytest.approx(0.0)
    assert near[0] < far[0]
    assert left[1] > 0 and behind[1] < 0
    assert behind[0] == pytest.approx(-1.0)  # v = 0 when the goal is behind
    assert all(np.all(np.abs(a) <= 1.0) for a in (far, near, left, behind))


def test_cli_writes_a_png(tmp_path):
    out = tmp_path / "pics" / "lobby.png"
    assert main(["render", "--world", "lobby", "--pedestrians", "5", "--steps", "2", "--out", str(out)]) == 0
    img = iio.imread(out)
    assert img.shape == (640, 1280, 3) and img.dtype == np.uint8
    assert img.reshape(-1, 3).std(axis=0).min() > 5.0


def test_cli_draws_the_past_clouds_too(tmp_path):
    import argparse

    from bevnav.commands import render

    parser = argparse.ArgumentParser()
    render.add_arguments(parser)
    drive = render._Drive(parser.parse_args(["--cloud-history", "2", "--history-stride", "3", "--out", "h.png"]))
    assert drive.obs["points"].shape == (3 * 1024, 3)  # the current cloud and two past ones, as the renderer gets
    assert main(["render", "--world", "square", "--steps", "12", "--cloud-history", "2", "--history-stride", "3",
                 "--out", str(tmp_path / "h.png")]) == 0
    assert (tmp_path / "h.png").stat().st_size > 0


@pytest.mark.parametrize("name, driver", [("run.gif", "random"), ("run.mp4", "goal")])
def test_cli_records_a_short_video(tmp_path, name, driver):
    out = tmp_path / name
    assert main(["render", "--world", "square", "--video", str(out), "--steps", "4", "--driver", driver,
                 "--size", "640", "320"]) == 0
    frames = iio.imread(out, index=None) if name.endswith(".gif") else np.stack(list(iio.imiter(out, plugin="FFMPEG")))
    assert frames.shape[0] == 5 and frames.shape[1:3] == (320, 640)


@pytest.mark.parametrize("argv, says", [
    (["--world", "no_such_world", "--out", "x.png"], "no such scenario file"),
    (["--world", "lobby", "--pedestrians", "999", "--out", "x.png"], "pedestrians"),
    (["--out", "x.bmp"], "unsupported picture format"),
    (["--video", "x.avi"], "unsupported video format"),
    ([], "nothing to write"),
    (["--steps", "-1", "--out", "x.png"], "--steps"),
    (["--cloud-history", "-1", "--out", "x.png"], "--cloud-history: must be >= 0"),
    (["--cloud-history", "2", "--history-stride", "0", "--out", "x.png"], "--history-stride: must be >= 1"),
])
def test_cli_bad_input_is_one_line_and_exit_code_2(tmp_path, capsys, argv, says):
    argv = [a if not a.startswith("x.") else str(tmp_path / a) for a in argv]
    assert main(["render", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and says in err and "Traceback" not in err
    assert not any(tmp_path.iterdir())  # nothing written
