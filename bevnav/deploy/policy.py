"""Policy runners: one observation -> one action in [-1, 1]^2, whatever runs the network.

Every runner is a callable ``runner(points (N, 3), goal (2,), prev_action (2,)) -> (2,)``
with the env's observation (:mod:`bevnav.envs.core`) and returns the deterministic action:

* :class:`TorchPolicy` - a ``policy.pt`` / ``checkpoint.pt`` of ``bevnav train`` (torch);
* :class:`OnnxPolicy` - a graph of ``bevnav export --onnx`` (onnxruntime only, no torch);
* :class:`GoalSeeker` - a scripted controller that turns to the goal and drives to it,
  ignoring obstacles: for testing a robot's wiring (topics, frames, safety stops), not
  for navigating.
"""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

from bevnav.errors import BevnavError
from bevnav.task import SPEC_FIELDS, EnvSpec

#: The exported graph's interface (``bevnav export``); here so that running it needs no torch.
FORMAT = "bevnav-onnx-policy-1"
INPUTS = ("points", "goal", "prev_action")
OUTPUT = "action"


class TorchPolicy:
    """A trained checkpoint's deterministic action with torch on the CPU, ``threads`` threads."""

    name = "torch"

    def __init__(self, path, threads: int = 1):
        import torch  # torch only for a .pt policy: an ONNX one runs without it

        from bevnav.runs import load_policy

        if threads > 0:
            torch.set_num_threads(threads)
        self._torch = torch
        self.agent, self.config = load_policy(path)
        if self.agent.encoder.modality != "points":
            raise BevnavError(f"{path}: a {self.config.sac.encoder!r} policy reads depth images; "
                              f"the ROS node feeds point clouds (bev or pointnet policies)")
        self.history = self.config.env.history()  # past clouds the node adds (bevnav.ros.node)

    def __call__(self, points, goal, prev_action) -> np.ndarray:
        torch = self._torch
        obs = {"points": torch.as_tensor(np.asarray(points, np.float32))[None],
               "goal": torch.as_tensor(np.asarray(goal, np.float32))[None],
               "prev_action": torch.as_tensor(np.asarray(prev_action, np.float32))[None]}
        with torch.inference_mode():
            return self.agent.act(obs, deterministic=True)[0].numpy().astype(np.float64)


class OnnxPolicy:
    """An exported policy (``bevnav export --onnx``) in onnxruntime on ``threads`` threads."""

    name = "onnx"

    def __init__(self, path, threads: int = 1):
        path = pathlib.Path(path)
        if not path.is_file():
            raise BevnavError(f"{path}: no such ONNX file")
        try:
            import onnxruntime as ort
        except ImportError:
            raise BevnavError("running an ONNX policy needs onnxruntime (pip install onnxruntime)") from None
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = max(1, threads)
        opts.log_severity_level = 3  # errors only
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own exception types
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
            raise BevnavError(f"{path}: not a loadable ONNX model ({first})") from None
        names = tuple(i.name for i in self.session.get_inputs())
        meta = self.session.get_modelmeta().custom_metadata_map
        if names != INPUTS or meta.get("format") != FORMAT:
            raise BevnavError(f"{path}: not a bevnav policy (inputs {list(names)}, expected {list(INPUTS)})")
        self.metadata = meta
        self.config = json.loads(meta["config"]) if "config" in meta else {}

        # past clouds the node adds (bevnav.ros.node), as TorchPolicy.history; the task's fields
        # are the config's [env] table (flat in exports from before it)
        env = self.config.get("env", self.config)
        self.history = EnvSpec(**{k: env[k] for k in SPEC_FIELDS if k in env}).history()

    def __call__(self, points, goal, prev_action) -> np.ndarray:
        feed = {"points": np.asarray(points, np.float32)[None],
                "goal": np.asarray(goal, np.float32)[None],
                "prev_action": np.asarray(prev_action, np.float32)[None]}
        return self.session.run(None, feed)[0][0].astype(np.float64)


class GoalSeeker:
    """Scripted: angular command proportional to the heading error, forward speed falling
    with it (and near the goal). Ignores the cloud, so it drives into obstacles."""

    name = "goal-seeker"

    def __init__(self, gain: float = 1.5, slow_radius: float = 1.0):
        self.gain, self.slow_radius = gain, slow_radius

    def __call__(self, points, goal, prev_action) -> np.ndarray:
        dist, head = float(goal[0]), float(goal[1])
        w = float(np.clip(self.gain * head, -1.0, 1.0))
        speed = max(0.0, math.cos(head)) ** 2 * min(1.0, dist / self.slow_radius)  # fraction of max_v
        return np.array([2.0 * speed - 1.0, w])


def planners() -> dict:
    """Planners that need no training, by name: the goal-seeker and the DWA local planner
    (:mod:`bevnav.deploy.dwa`). ``bevnav eval --planner``, ``bevnav ros-node --planner`` and
    evaluation's agent adapter all read this one registry."""
    from bevnav.deploy.dwa import DWAPlanner  # scipy, only when a planner is asked for

    return {GoalSeeker.name: GoalSeeker, DWAPlanner.name: DWAPlanner}


def load_runner(checkpoint=None, onnx=None, scripted: bool = False, threads: int = 1, planner: str | None = None):
    """The runner of exactly one of ``checkpoint`` (torch), ``onnx``, ``scripted`` (the
    goal-seeker) or ``planner`` (a name of :func:`planners`)."""
    chosen = [x for x in (checkpoint, onnx, scripted or None, planner) if x]
    if len(chosen) != 1:
        raise BevnavError("give exactly one of --checkpoint, --onnx, --scripted and --planner")
    if checkpoint:
        return TorchPolicy(checkpoint, threads)
    if onnx:
        return OnnxPolicy(onnx, threads)
    return planners()[planner or GoalSeeker.name]()
