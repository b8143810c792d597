"""A small tf tree (latest transforms only), fed from ``/tf`` and ``/tf_static``.

Enough to find the sensor -> base_link transform from what a robot publishes, without tf2_ros
(whose Debian package pulls a C++ toolchain in). Latest transforms, no time interpolation:
right for a camera bolted to the robot (static, or republished unchanged), which is what the
node needs; use the static ``--camera-pose`` when even that is missing.
"""

from __future__ import annotations

import threading

import numpy as np

from bevnav.ros.messages import transform_to_matrix


class TransformTree:
    """Frames joined by parent -> child transforms; :meth:`lookup` chains them."""

    def __init__(self):
        self._parent: dict[str, tuple[str, np.ndarray]] = {}  # child -> (parent, child-to-parent)
        self._lock = threading.Lock()

    def set(self, parent: str, child: str, child_to_parent: np.ndarray) -> None:
        """Record the pose of ``child`` in ``parent`` (a 4 x 4 matrix mapping child points to parent)."""
        with self._lock:
            self._parent[child.lstrip("/")] = (parent.lstrip("/"), np.asarray(child_to_parent, np.float64))

    def add_message(self, msg) -> None:
        """Record every transform of a ``tf2_msgs/TFMessage``."""
        for t in msg.transforms:
            self.set(t.header.frame_id, t.child_frame_id, transform_to_matrix(t.transform))

    def _to_root(self, frame: str) -> list[tuple[str, np.ndarray]]:
        """[(frame, frame-to-frame), (parent, frame-to-parent), ..., (root, frame-to-root)]."""
        chain, m, seen = [(frame, np.eye(4))], np.eye(4), {frame}
        while frame in self._parent:
            frame, t = self._parent[frame]
            if frame in seen:  # a loop: stop
                break
            seen.add(frame)
            m = t @ m
            chain.append((frame, m))
        return chain

    def lookup(self, target: str, source: str) -> np.ndarray | None:
        """The 4 x 4 transform mapping points in ``source`` to ``target``, or None when the two
        frames are not connected."""
        target, source = target.lstrip("/"), source.lstrip("/")
        if target == source:
            return np.eye(4)
        with self._lock:
            up_s = self._to_root(source)
            up_t = dict(self._to_root(target))
        for frame, s_to_frame in up_s:  # the first common ancestor
            if frame in up_t:
                return np.linalg.inv(up_t[frame]) @ s_to_frame
        return None
