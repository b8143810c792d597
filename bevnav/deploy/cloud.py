"""A real sensor's point cloud -> the env's ``points`` observation, in numpy.

The simulator's sensor (:func:`bevnav.sim.sensors._finish`) turns its rays into the
observation with fixed rules; :func:`prepare_cloud` applies the same rules to any cloud, so a
policy sees on a robot what it saw in training:

1. drop points that are not finite (organized depth clouds mark missing returns with NaN);
2. drop returns outside ``[min_range, max_range]``, measured in the cloud's own frame as the
   camera does: ``range_axis="z"`` is the depth along the optical axis (a camera's optical
   frame, z forward), ``"norm"`` the distance from the sensor (a lidar);
3. transform into base_link (REP-103) with a 4 x 4 matrix;
4. drop floor returns, ``z < floor_z`` in base_link;
5. sample exactly ``num_points``: with more returns a uniform sample without replacement;
   with fewer, every return once and random repeats for the rest; with none, all rows
   ``(0, 0, 0)`` (padding that the BEV crop drops).

The simulator draws its sensor noise after sampling; a real cloud brings its own noise, so
none is added here. Randomness comes from the caller's ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from bevnav.robot.sensors import D435, SensorConfig


@dataclass(frozen=True)
class CloudConfig:
    """The rules of :func:`prepare_cloud` (defaults: the simulated D435, :data:`bevnav.robot.D435`)."""

    num_points: int = D435.num_points
    min_range: float = D435.min_range
    max_range: float = D435.max_range
    floor_z: float = D435.floor_z
    range_axis: str = "z"  # "z": depth along the optical axis; "norm": distance from the sensor

    def __post_init__(self):
        if self.num_points < 1:
            raise ValueError(f"num_points: must be >= 1, got {self.num_points}")
        if not 0 <= self.min_range < self.max_range:
            raise ValueError(f"range: need 0 <= min_range < max_range, got {self.min_range}, {self.max_range}")
        if self.range_axis not in ("z", "norm"):
            raise ValueError(f"range_axis: expected 'z' or 'norm', got {self.range_axis!r}")

    @classmethod
    def from_sensor(cls, sensor: SensorConfig) -> "CloudConfig":
        """The rules of a simulated sensor (a camera's range is depth, a lidar's the beam range)."""
        return cls(num_points=sensor.num_points, min_range=sensor.min_range, max_range=sensor.max_range,
                   floor_z=sensor.floor_z, range_axis="z" if sensor.kind == "camera" else "norm")


def sample_indices(n: int, num_points: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``num_points`` of ``n`` returns: a uniform sample without replacement when
    ``n >= num_points``; otherwise ``0 .. n-1`` once each, then random repeats (the sensor
    kernel's rule). ``n`` must be >= 1."""
    if n >= num_points:
        return rng.choice(n, size=num_points, replace=False)
    return np.concatenate([np.arange(n), rng.integers(0, n, size=num_points - n)])


def prepare_cloud(points: np.ndarray, to_base: np.ndarray | None, rng: np.random.Generator,
                  cfg: CloudConfig = CloudConfig()) -> np.ndarray:
    """A cloud ``(K, 3)`` in the sensor's frame -> ``(num_points, 3)`` float32 in base_link.

    ``to_base`` is the 4 x 4 transform from the sensor frame to base_link (``None``: the cloud
    is already in base_link and ``range_axis="norm"`` then measures from base_link's origin).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    rng_m = p[:, 2] if cfg.range_axis == "z" else np.linalg.norm(p, axis=1)
    p = p[(rng_m >= cfg.min_range) & (rng_m <= cfg.max_range)]
    if to_base is not None:
        p = p @ to_base[:3, :3].T + to_base[:3, 3]
    p = p[p[:, 2] >= cfg.floor_z]
    out = np.zeros((cfg.num_points, 3), np.float32)
    if len(p):
        out[:] = p[sample_indices(len(p), cfg.num_points, rng)]
    return out


# --- rigid transforms -------------------------------------------------------------------------

def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (ROS's fixed-axis roll-pitch-yaw)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation matrix of a (normalised here) quaternion ``(x, y, z, w)``."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not n > 0:
        raise ValueError("quaternion: zero length")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def transform_matrix(translation, rotation: np.ndarray) -> np.ndarray:
    """4 x 4 homogeneous transform from a translation (3,) and a rotation (3, 3)."""
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return m


def yaw_of_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading (rotation about z) of a quaternion, radians."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


#: A camera's optical frame (z forward, x right, y down) in the camera's body frame
#: (x forward, y left, z up): roll -pi/2, yaw -pi/2, as ``static_transform_publisher`` takes it.
OPTICAL_RPY = (-math.pi / 2, 0.0, -math.pi / 2)


def camera_to_base(mount=D435.mount, rpy=OPTICAL_RPY) -> np.ndarray:
    """Transform from a camera's optical frame to base_link; default: the simulated D435
    (mounted at (0, 0, 0.35), looking along base_link's x)."""
    return transform_matrix(mount, rpy_matrix(*rpy))


def parse_pose(text: str) -> np.ndarray:
    """``"x y z roll pitch yaw"`` (spaces or commas; angles in radians, ``pi`` allowed, e.g.
    ``-pi/2``) -> the 4 x 4 transform of that pose. Raises ValueError naming the problem."""
    parts = text.replace(",", " ").split()
    if len(parts) != 6:
        raise ValueError(f"expected 6 numbers 'x y z roll pitch yaw', got {text!r}")
    vals = [_number(s, text) for s in parts]
    return transform_matrix(vals[:3], rpy_matrix(*vals[3:]))


_PI = re.compile(r"^([+-]?)(?:(\d*\.?\d+)\*)?pi(?:/(\d*\.?\d+))?$")


def _number(s: str, text: str) -> float:
    """A float, or a multiple of pi written ``pi``, ``-pi/2``, ``0.5*pi``."""
    try:
        return float(s)
    except ValueError:
        pass
    m = _PI.match(s)
    if not m:
        raise ValueError(f"not a number: {s!r} in {text!r}")
    sign, mul, div = m.groups()
    v = math.pi * float(mul or 1.0) / float(div or 1.0)
    return -v if sign == "-" else v
