"""bev_image: the picture reports and the README use."""

import numpy as np

from bevnav.perception import SparseDenseBEV
from bevnav.perception.synthetic import synthetic_cloud
from bevnav.viz import bev_image


def test_bev_image_draws_occupancy_and_features_and_writes_png(tmp_path):
    cloud = synthetic_cloud(0)
    plain = bev_image(cloud)
    assert plain.dtype == np.uint8 and plain.ndim == 3 and plain.shape[2] == 3
    path = tmp_path / "bev.png"
    with_features = bev_image(cloud, path=path, encoder=SparseDenseBEV("cpu"))
    assert with_features.shape[1] > plain.shape[1]  # 3 more panels
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    empty = bev_image(np.zeros((1024, 3), np.float32))
    assert not np.array_equal(empty, plain)  # the occupied pillars show
