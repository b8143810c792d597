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

Points are a fixed ``N + frames * points`` per observation (:class:`HistoryConfig`); slots with
no past yet (the first steps of an episode) and empty clouds are the padding (0, 0, 0) that
every point encoder ignores.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevnav.robot.body import to_base, to_world


@dataclass(frozen=True)
class HistoryConfig:
    """Past clouds in each observation: ``frames`` of them, ``stride`` steps apart, each cut to
    its first ``points`` points (0: all N; the cloud is a uniform random sample of the sensor's
    returns, so its first points are one too, and the cost of the past frames shrinks with it)."""

    frames: int
    stride: int = 1
    points: int = 0

    def __post_init__(self):
        for name, low in (("frames", 1), ("stride", 1), ("points", 0)):
            if getattr(self, name) < low:
                raise ValueError(f"history {name}: must be >= {low}, got {getattr(self, name)}")

    def kept(self, num_points: int) -> int:
        """Points kept of each past cloud of a ``num_points`` sensor."""
        return min(self.points, num_points) if self.points else num_points

    def size(self, num_points: int) -> int:
        """Points per observation with a ``num_points`` sensor: the current cloud and the past ones."""
        return num_points + self.frames * self.kept(num_points)


class CloudHistory:
    """The last ``frames * stride`` clouds of each of ``num_envs`` envs, in the world frame.

    :meth:`__call__` returns each env's current cloud followed by its clouds of ``stride``,
    ``2 stride``, ... ``frames * stride`` steps before (their first ``points`` each), in the
    current base_link, and then remembers the current one; :meth:`reset` forgets an env's past
    (a new episode).
    """

    def __init__(self, num_envs: int, num_points: int, cfg: HistoryConfig):
        self.cfg = cfg
        self.keep = cfg.kept(num_points)
        # newest first; NaN marks padding, so it never turns into a point somewhere else
        self.past = np.full((num_envs, cfg.frames * cfg.stride, self.keep, 3), np.nan, np.float32)
        self.count = np.zeros(num_envs, np.int64)  # clouds remembered per env
        self.picks = np.arange(1, cfg.frames + 1) * cfg.stride - 1  # rows of past: stride, 2 stride, ...

    def reset(self, ids) -> None:
        self.count[np.asarray(ids, np.int64)] = 0

    def __call__(self, points: np.ndarray, pose: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """``points (k, N, 3)`` base_link clouds of envs ``ids`` at ``pose (k, 3)`` ->
        ``(k, HistoryConfig.size(N), 3)``."""
        ids = np.asarray(ids, np.int64)
        k = points.shape[0]
        now = points[:, :self.keep]
        world = to_world(now.astype(np.float64), pose).astype(np.float32)
        world[~now.any(axis=2)] = np.nan  # an empty cloud's padding
        mine = self.past[ids]  # (k, frames * stride, keep, 3), a copy
        known = self.picks[None, :] < self.count[ids][:, None]  # (k, frames)
        moved = to_base(mine[:, self.picks].astype(np.float64), pose[:, None]).astype(np.float32)
        moved[~known] = np.nan
        moved = np.nan_to_num(moved, nan=0.0)  # padding and the frames before the episode began
        self.past[ids] = np.concatenate([world[:, None], mine[:, :-1]], axis=1)
        self.count[ids] = np.minimum(self.count[ids] + 1, self.past.shape[1])
        return np.concatenate([points, moved.reshape(k, -1, 3)], axis=1)


def history_config(frames: int, stride: int = 1, points: int = 0) -> HistoryConfig | None:
    """A :class:`HistoryConfig`, or None for ``frames == 0`` (no past clouds)."""
    return HistoryConfig(frames, stride, points) if frames else None
