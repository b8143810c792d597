"""ROS messages <-> numpy, without importing ROS.

Functions read and fill message objects by their fields (duck typing), so they run and are
tested without rospy; :mod:`bevnav.ros.node` and :mod:`bevnav.ros.sim` pass them real
``sensor_msgs`` / ``nav_msgs`` / ``geometry_msgs`` messages.
"""

from __future__ import annotations

import math

import numpy as np

from bevnav.deploy.cloud import quaternion_matrix, transform_matrix, yaw_of_quaternion

# sensor_msgs/PointField datatypes -> numpy
_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
FLOAT32 = 7


class CloudError(ValueError):
    """A PointCloud2 that cannot be read as points (the node drops it with a warning)."""


def decode_pointcloud2(msg) -> np.ndarray:
    """The ``(K, 3)`` float64 x, y, z of a ``sensor_msgs/PointCloud2`` (organized or not,
    any point layout, NaN rows kept). Raises :class:`CloudError` when x, y or z is missing
    or not a float, or the data is shorter than the header says."""
    fields = {f.name: f for f in msg.fields}
    missing = [n for n in "xyz" if n not in fields]
    if missing:
        raise CloudError(f"missing field(s) {', '.join(missing)} (fields: {', '.join(fields) or 'none'})")
    order = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for n in "xyz":
        f = fields[n]
        if f.datatype not in (7, 8):
            raise CloudError(f"field {n} has datatype {f.datatype}, expected FLOAT32 (7) or FLOAT64 (8)")
        names.append(n)
        formats.append(order + _FIELD_TYPES[f.datatype])
        offsets.append(f.offset)
    h, w, step, row = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    if h * w == 0:
        return np.zeros((0, 3))
    size = max(o + np.dtype(t).itemsize for o, t in zip(offsets, formats))
    if step < size or row < w * step:
        raise CloudError(f"point_step {step} / row_step {row} too small for {w} points of {size} bytes")
    data = bytes(msg.data) if not isinstance(msg.data, (bytes, bytearray)) else msg.data
    if len(data) < h * row:
        raise CloudError(f"data has {len(data)} bytes, header says {h} rows of {row}")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    raw = np.frombuffer(data, np.uint8, count=h * row).reshape(h, row)[:, : w * step]
    pts = np.ascontiguousarray(raw).view(dtype).reshape(-1)
    return np.stack([pts["x"], pts["y"], pts["z"]], axis=1).astype(np.float64)


def fill_pointcloud2(msg, field_cls, points: np.ndarray, frame_id: str, stamp, organized: tuple | None = None):
    """Fill ``msg`` (a PointCloud2) with float32 x, y, z (12-byte points); ``organized=(h, w)``
    lays them out as an image (``points`` then has h * w rows, NaN for no return)."""
    pts = np.ascontiguousarray(points, dtype="<f4").reshape(-1, 3)
    h, w = organized or (1, len(pts))
    msg.header.frame_id, msg.header.stamp = frame_id, stamp
    msg.height, msg.width = h, w
    msg.fields = [field_cls(name=n, offset=4 * i, datatype=FLOAT32, count=1) for i, n in enumerate("xyz")]
    msg.is_bigendian = False
    msg.point_step, msg.row_step = 12, 12 * w
    msg.is_dense = bool(np.isfinite(pts).all())
    msg.data = pts.tobytes()
    return msg


def pose2d(pose) -> tuple[float, float, float]:
    """(x, y, yaw) of a ``geometry_msgs/Pose``."""
    q = pose.orientation
    return float(pose.position.x), float(pose.position.y), yaw_of_quaternion(q.x, q.y, q.z, q.w)


def set_pose2d(pose, x: float, y: float, yaw: float) -> None:
    """Write (x, y, yaw) into a ``geometry_msgs/Pose`` (z = 0)."""
    pose.position.x, pose.position.y, pose.position.z = float(x), float(y), 0.0
    pose.orientation.x = pose.orientation.y = 0.0
    pose.orientation.z, pose.orientation.w = math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def transform_to_matrix(t) -> np.ndarray:
    """4 x 4 matrix of a ``geometry_msgs/Transform``."""
    q = t.rotation
    return transform_matrix([t.translation.x, t.translation.y, t.translation.z],
                            quaternion_matrix(q.x, q.y, q.z, q.w))


def set_transform(t, matrix: np.ndarray) -> None:
    """Write a 4 x 4 rigid transform into a ``geometry_msgs/Transform``."""
    m = np.asarray(matrix, np.float64)
    t.translation.x, t.translation.y, t.translation.z = (float(v) for v in m[:3, 3])
    # rotation matrix -> quaternion (Shepperd's method, the numerically safe branch)
    r = m[:3, :3]
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0, 0.0, 0.0]
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
        w = (r[k, j] - r[j, k]) / s
        x, y, z = q
    t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w = x, y, z, w
