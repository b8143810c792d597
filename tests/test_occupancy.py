"""A ROS map_server map as a world: occupied cells become boxes, starts and goals fall in free
space, and a malformed map is a one-line error naming the file and the key."""

import numpy as np
import pytest

from bevnav.errors import ScenarioError
from bevnav.sim.occupancy import rectangles
from bevnav.sim.scenario import load_scenario


def write_map(tmp_path, yaml_text: str | None = None, image: np.ndarray | None = None, name: str = "room.png"):
    """A 6 x 4 m room at 0.1 m a pixel: a wall all round and a 1 x 1 m block in the middle."""
    import imageio.v3 as iio

    if image is None:
        image = np.full((40, 60), 254, np.uint8)  # free (map_server's light grey-white)
        image[[0, -1], :] = 0
        image[:, [0, -1]] = 0  # occupied: black
        image[15:25, 25:35] = 0  # the block: rows 15-24 (y 1.5..2.5 m from the bottom), columns 25-34
        image[1:4, 50:59] = 205  # unknown (grey), top right corner: an obstacle too
    iio.imwrite(tmp_path / name, image)
    path = tmp_path / "room.yaml"
    path.write_text(yaml_text or f"image: {name}\nresolution: 0.1\norigin: [-1.0, -2.0, 0.0]\nnegate: 0\n"
                                  "occupied_thresh: 0.65\nfree_thresh: 0.196\nbevnav:\n  height: 0.8\n")
    return path


def test_rectangles_cover_exactly_the_cells():
    rng = np.random.default_rng(0)
    cells = rng.random((17, 23)) < 0.3
    cover = np.zeros_like(cells)
    for r0, r1, c0, c1 in rectangles(cells):
        assert not cover[r0:r1, c0:c1].any()  # no overlap
        cover[r0:r1, c0:c1] = True
    assert (cover == cells).all()
    block = np.zeros((5, 5), bool)
    block[1:4, 1:3] = True
    assert rectangles(block) == [(1, 4, 1, 3)]  # one box for a block


def test_a_map_becomes_boxes_in_the_map_frame_and_episodes_start_in_free_space(tmp_path):
    import bevnav

    sc = load_scenario(write_map(tmp_path))
    assert sc.extent == (-1.0, 5.0, -2.0, 2.0)
    assert np.allclose(sc.boxes[:, 6], 0.8)  # the bevnav: height
    # the block: x = -1 + 2.5 .. -1 + 3.5, y = -2 + (40 - 25) * 0.1 .. -2 + (40 - 15) * 0.1
    block = [b for b in sc.boxes if abs(b[3] - 0.5) < 1e-9 and abs(b[4] - 0.5) < 1e-9]
    assert len(block) == 1 and np.allclose(block[0][:2], [2.0, 0.0])
    env = bevnav.make_env(str(tmp_path / "room.yaml"), seed=0)
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        x, y = env.unwrapped.core.world.pose[0, :2]
        assert -0.6 < x < 4.6 and -1.6 < y < 1.6  # inside the walls, clear of them
        assert not (1.2 < x < 2.8 and -0.8 < y < 0.8)  # not in or next to the block
        assert info["optimal_path_length"] < np.inf
    env.close()


@pytest.mark.parametrize("yaml_text, key", [
    ("image: room.png\norigin: [0, 0, 0]\n", "resolution: missing required key"),
    ("image: room.png\nresolution: -0.1\norigin: [0, 0, 0]\n", "resolution: must be positive"),
    ("image: room.png\nresolution: 0.1\norigin: [0, 0]\n", "origin: expected [x, y, yaw]"),
    ("image: room.png\nresolution: 0.1\norigin: [0, 0, 0.5]\n", "origin: a rotated map"),
    ("image: nope.png\nresolution: 0.1\norigin: [0, 0, 0]\n", "image: cannot read 'nope.png'"),
    ("image: room.png\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 2\n", "negate: expected 0 or 1"),
    ("image: room.png\nresolution: 0.1\norigin: [0, 0, 0]\nbevnav:\n  hieght: 1\n", "bevnav.hieght: unknown key"),
    ("image: [room.png\n", "<yaml>: not valid YAML"),
])
def test_a_malformed_map_is_a_one_line_error_naming_the_key(tmp_path, yaml_text, key):
    path = write_map(tmp_path, yaml_text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    msg = str(err.value)
    assert "room.yaml" in msg and key in msg and "\n" not in msg, msg


def test_a_world_written_as_a_map_reads_back_with_its_obstacles_episodes_and_crowd(tmp_path):
    from bevnav.sim.occupancy import write_map as world_to_map
    from bevnav.sim.planner import GridMap

    world = load_scenario("square")
    world_to_map(world, tmp_path / "square.yaml", resolution=0.05)
    back = load_scenario(tmp_path / "square.yaml")
    assert back.extent[:3:2] == world.extent[:3:2] and np.allclose(back.extent[1::2], world.extent[1::2], atol=0.051)
    # the same cells are blocked for the robot, up to the pixels a prism's edge crosses
    grid = lambda s: GridMap.from_prisms(world.extent, 0.05, s.boxes, s.cylinders, 0.3, 0.4).blocked
    a, b = grid(world), grid(back)
    assert (a & ~b).sum() == 0  # nothing the world blocks is free in the map
    assert (b & ~a).mean() < 0.03  # and the map blocks little more (half a pixel around each prism)
    assert back.spawn.region == world.spawn.region and np.array_equal(back.spawn.forbidden, world.spawn.forbidden)
    assert (back.spawn.clearance, back.spawn.goal_distance) == (world.spawn.clearance, world.spawn.goal_distance)
    assert back.random_boxes == world.random_boxes
    assert back.waypoints == world.waypoints and back.pedestrian_groups == world.pedestrian_groups
    assert back.boxes[:, 6].max() == pytest.approx(world.boxes[:, 6].max())  # the obstacles' height kept


def test_a_bad_table_in_a_maps_bevnav_key_is_a_one_line_error_naming_it(tmp_path):
    path = write_map(tmp_path, "image: room.png\nresolution: 0.1\norigin: [0, 0, 0]\n"
                               "bevnav:\n  random_boxes: {count: 2, size: [1, 1], region: [0, 5, 0, 3]}\n")
    with pytest.raises(ScenarioError, match=r"room.yaml.*random_boxes.size"):
        load_scenario(path)
    path.write_text("image: room.png\nresolution: 0.1\norigin: [0, 0, 0]\nbevnav:\n  crowd: 3\n")
    with pytest.raises(ScenarioError, match=r"bevnav.crowd.*unknown key \(expected height, .*pedestrian_group"):
        load_scenario(path)


def test_the_map_command_writes_a_map_and_refuses_a_bad_name_in_one_line(tmp_path, capsys):
    from bevnav.cli import main

    assert main(["map", "--world", "proc:pillars:2", "--out", str(tmp_path / "hall.yaml"), "--resolution", "0.1"]) == 0
    assert (tmp_path / "hall.pgm").is_file() and "wrote" in capsys.readouterr().out
    assert load_scenario(tmp_path / "hall.yaml").spawn.goal_distance == (3.0, 10.0)
    assert main(["map", "--world", "square", "--out", str(tmp_path / "hall.png")]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and len(err.strip().splitlines()) == 1
