import pathlib

import pytest

OPEN_WORLD = """
[meta]
name = "open"
[bounds]
extent = [-6.0, 6.0, -6.0, 6.0]
[[wall]]
x1 = -5.0
y1 = 5.0
x2 = 5.0
y2 = 5.0
thickness = 0.2
height = 1.0
[spawn]
region = [-4.0, 4.0, -4.0, 4.0]
goal_distance = [1.0, 6.0]
clearance = 0.1
"""


@pytest.fixture
def open_world(tmp_path) -> pathlib.Path:
    """A 12 x 12 m world with one wall at y = 5."""
    p = tmp_path / "open.toml"
    p.write_text(OPEN_WORLD)
    return p
