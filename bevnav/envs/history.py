"""Past clouds carried into the present frame: a memory of what left the camera's view.

The paper's policy sees one frame, and its crowd failures are pedestrians it "cannot detect";
here most pedestrian collisions come from the side, outside the camera's 85 deg, and half of
them were in a cloud the policy acted on within the last second before the contact
(docs/experiments.md, "Had the policy seen them?"). The paper proposes previous frames as the
remedy. This is the simplest form of it, multi-sweep accumulation as LiDAR detectors do it: the
observation's cloud is the current one followed by the clouds of ``frames`` earlier steps
(``stride`` steps apart), each moved into the current base_link with the robot's motion since
(the simulator's pose: perfect odometry; on a robot, ``/odom``). A past point keeps the place
where it was seen: static obstacles stay put, pedestrians leave a trail of where they were.

Points are a fixed ``(frames + 1) * N`` per observation; slots with no past yet (the first
steps of an episode) and empty clouds are the padding (0, 0, 0) that every point encoder
ignores.
"""

from __future__ import annotations

import numpy as np


def to_world(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """base_link ``points (..., N, 3)`` of robots at ``pose (..., 3)`` (the same leading shape,
    or one that broadcasts) into the world frame."""
    c, s = np.cos(pose[..., 2, None]), np.sin(pose[..., 2, None])
    x, y = points[..., 0], points[..., 1]
    return np.stack([pose[..., 0, None] + c * x - s * y, pose[..., 1, None] + s * x + c * y, points[..., 2]], axis=-1)


def to_base(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World ``points (..., N, 3)`` into the base_link of robots at ``pose (..., 3)``."""
    c, s = np.cos(pose[..., 2, None]), np.sin(pose[..., 2, None])
    dx, dy = points[..., 0] - pose[..., 0, None], points[..., 1] - pose[..., 1, None]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, points[..., 2]], axis=-1)


class CloudHistory:
    """The last ``frames * stride`` clouds of each of ``num_envs`` envs, in the world frame.

    :meth:`__call__` returns each env's current cloud followed by its clouds of ``stride``,
    ``2 stride``, ... ``frames * stride`` steps before, in the current base_link, and then
    remembers the current one; :meth:`reset` forgets an env's past (a new episode).
    """

    def __init__(self, num_envs: int, num_points: int, frames: int, stride: int = 1):
        if frames < 1:
            raise ValueError(f"cloud_history: must be >= 1 past frame, got {frames}")
        if stride < 1:
            raise ValueError(f"history_stride: must be >= 1 step, got {stride}")
        self.frames, self.stride = int(frames), int(stride)
        length = self.frames * self.stride
        # newest first; NaN marks padding, so it never turns into a point somewhere else
        self.past = np.full((num_envs, length, num_points, 3), np.nan, np.float32)
        self.count = np.zeros(num_envs, np.int64)  # clouds remembered per env
        self.picks = np.arange(1, self.frames + 1) * self.stride - 1  # rows of past: stride, 2 stride, ...

    def reset(self, ids) -> None:
        self.count[np.asarray(ids, np.int64)] = 0

    def __call__(self, points: np.ndarray, pose: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """``points (k, N, 3)`` base_link clouds of envs ``ids`` at ``pose (k, 3)`` ->
        ``(k, (frames + 1) N, 3)``."""
        ids = np.asarray(ids, np.int64)
        k, n = points.shape[:2]
        world = to_world(points.astype(np.float64), pose).astype(np.float32)
        world[~points.any(axis=2)] = np.nan  # an empty cloud's padding
        past = self.past[ids][:, self.picks]  # (k, frames, N, 3)
        known = self.picks[None, :] < self.count[ids][:, None]  # (k, frames)
        moved = to_base(past.astype(np.float64), pose[:, None]).astype(np.float32)
        moved[~known] = np.nan
        moved = np.nan_to_num(moved, nan=0.0)  # padding and the frames before the episode began
        self.past[ids] = np.concatenate([world[:, None], self.past[ids][:, :-1]], axis=1)
        self.count[ids] = np.minimum(self.count[ids] + 1, self.past.shape[1])
        return np.concatenate([points[:, None], moved], axis=1).reshape(k, (self.frames + 1) * n, 3)
