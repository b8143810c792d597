"""``bevnav export``: a trained policy's deterministic action as one ONNX graph.

The graph maps ``points (1, N, 3)`` float32 base_link (the env's observation, N = 1024 from
the env, any N accepted), ``goal (1, 2)`` and ``prev_action (1, 2)`` to ``action (1, 2)``
in [-1, 1] = tanh(mean) of the actor: everything from the cloud on, pillar scatter and
masked sparse convolutions included, runs in onnxruntime. Only what happens before the
observation stays in numpy (:mod:`bevnav.deploy.cloud`: NaN/range/floor filtering and
the sampling to N points, which draws random numbers and has data-dependent sizes).

The encoder runs its traceable path (``forward_traceable``): the pillar scatter writes every
point into a full canvas (points outside the grid into a trash slot) instead of selecting
the active pillars with ``scatter_reduce(include_self=False)``, which ONNX cannot express;
the sparse layers then run as a rulebook (gather-GEMM over the active sites, found with
NonZero; the default, fastest) or as masked dense convolutions (``backend="dense"``). Same
numbers as the training backends (tested to 1e-4 on the actions); the batch size is fixed at 1.
"""

from __future__ import annotations

import json
import pathlib
import warnings

import torch
from torch import nn

from bevnav.deploy.policy import FORMAT, INPUTS, OUTPUT
from bevnav.errors import BevnavError
from bevnav.perception.synthetic import synthetic_cloud
from bevnav.rl.networks import state_vector

OPSET = 18  # ScatterElements with reduction "max" (the pillar max pool) needs opset >= 18


class DeterministicPolicy(nn.Module):
    """``(points, goal, prev_action) -> tanh(mean)``: an agent's encoder (static-shape path),
    latent head and actor as one module. Only point-cloud encoders (``bev``, ``pointnet``)."""

    def __init__(self, agent, backend: str = "rulebook"):
        super().__init__()
        self.backend = backend
        enc = agent.encoder
        if enc.modality != "points" or not hasattr(enc.trunk, "forward_traceable"):
            raise BevnavError(f"only point-cloud policies (bev, pointnet encoders) can be deployed, "
                              f"this one uses the {agent.cfg.encoder!r} encoder")
        self.encoder, self.actor = enc, agent.actor

    def forward(self, points: torch.Tensor, goal: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
        feat = self.encoder.latent(self.encoder.trunk.forward_traceable(points, self.backend))
        state = state_vector({"goal": goal, "prev_action": prev_action})
        return self.actor(feat, state, deterministic=True)[0]


def export_onnx(agent, cfg, path, num_points: int = 1024, metadata: dict | None = None,
                backend: str = "rulebook") -> pathlib.Path:
    """Write ``agent``'s deterministic policy to ``path`` as ONNX (opset :data:`OPSET`).

    ``backend``: ``"rulebook"`` or ``"dense"`` sparse layers. The model's metadata holds
    ``format`` (:data:`FORMAT`), ``config`` (the TrainConfig as JSON, so the robot knows what
    it runs), ``num_points`` and ``backend``; ``metadata`` adds entries.

    A policy trained with past clouds (``cloud_history``) exports the same way: its points input
    is the current cloud followed by the past ones, which the caller appends
    (:class:`~bevnav.deploy.policy.OnnxPolicy` reads their shape back from ``config`` as
    ``history``, and ``bevnav ros-node --onnx`` keeps them as with a checkpoint).
    """
    import onnx

    path = pathlib.Path(path)
    module = DeterministicPolicy(agent, backend).eval()

    # trace with a real-looking cloud: with an empty one every size would be 1, and the tracer
    # could fold a size-1 dimension into a constant shape
    points = torch.as_tensor(synthetic_cloud(0, n=num_points))[None]
    example = (points, torch.tensor([[3.0, 0.5]]), torch.tensor([[0.5, 0.1]]))
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings(), torch.no_grad():
        # the TorchScript exporter (dynamo=False) traces our static graph as is and needs no
        # onnxscript; it warns that it is deprecated
        warnings.simplefilter("ignore")
        torch.onnx.export(module, example, str(path), dynamo=False, input_names=list(INPUTS),
                          output_names=[OUTPUT], opset_version=OPSET,
                          dynamic_axes={"points": {1: "num_points"}})
    model = onnx.load(str(path))
    meta = {"format": FORMAT, "config": json.dumps(cfg.to_dict()), "num_points": str(num_points), "backend": backend,
            **{k: str(v) for k, v in (metadata or {}).items()}}
    for k, v in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path
