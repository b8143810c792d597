"""The robot's range sensors as data: a RealSense D435i-like depth camera and a Velodyne
VLP-16-like lidar (fields of view, range limits, mount, noise, points per cloud). The simulator
casts their rays (:mod:`bevnav.sim.sensors`); the robot side filters real clouds by the same
rules (:mod:`bevnav.deploy.cloud`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class SensorConfig:
    """A range sensor. ``kind="camera"``: pinhole, ``columns x rows`` pixels over ``hfov x vfov``,
    range limits on depth. ``kind="lidar"``: ``columns`` azimuths over ``hfov`` and ``rows``
    beams over ``vfov``, range limits on the beam range."""

    name: str
    kind: str  # "camera" | "lidar"
    columns: int
    rows: int
    hfov: float  # radians
    vfov: float
    min_range: float
    max_range: float
    mount: tuple[float, float, float]  # sensor origin in base_link
    noise_std: float  # Gaussian noise on the measured depth / range, metres
    num_points: int = 1024
    floor_z: float = 0.05  # points below this height (base_link z) are floor returns, dropped

    def with_(self, **kw) -> "SensorConfig":
        return replace(self, **kw)


# RealSense D435i depth stream: 85.2 x 58 deg, 0.3-10 m (the paper); mount (0, 0, 0.35) as in
# BEVNav's pioneer3dx.xacro. 80 x 60 rays by default (the real stream is 848 x 480 and is
# downsampled to 1024 points anyway); noise ~1 cm.
D435 = SensorConfig(name="d435", kind="camera", columns=80, rows=60, hfov=math.radians(85.2),
                    vfov=math.radians(58.0), min_range=0.3, max_range=10.0, mount=(0.0, 0.0, 0.35),
                    noise_std=0.01)
# The official code's Velodyne VLP-16 model: 16 beams over +-15 deg, 360 samples over the front
# 180 deg, mounted 0.25 m high, noise std 0.008, min range 0.3. Max range capped at 30 m (the
# model says 130, our worlds are smaller; the cap only shortens the cast).
VLP16 = SensorConfig(name="vlp16", kind="lidar", columns=360, rows=16, hfov=math.radians(180.0),
                     vfov=math.radians(30.0), min_range=0.3, max_range=30.0, mount=(0.0, 0.0, 0.25),
                     noise_std=0.008)
SENSORS = {"d435": D435, "vlp16": VLP16}


def get_sensor(sensor: str | SensorConfig) -> SensorConfig:
    if isinstance(sensor, SensorConfig):
        return sensor
    if sensor not in SENSORS:
        raise ValueError(f"sensor: unknown sensor {sensor!r} (choose from {', '.join(SENSORS)})")
    return SENSORS[sensor]
