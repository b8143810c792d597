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
