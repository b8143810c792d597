"""The methods of the paper's tables, as SAC configurations (one SAC; only the encoder, the
augmentation and the auxiliary losses differ).

======== ========= =================================================================
method   encoder   what it adds to SAC
======== ========= =================================================================
sac-p    pointnet  nothing (SAC-P: PointNet features, Lobos-Marin et al.)
sac-b    bev       nothing (SAC-B: the Sparse-Dense BEV encoder alone)
drq-b    bev       random shift of critic inputs and targets (DrQ/RAD with K = M = 1)
curl-b   bev       CURL: bilinear InfoNCE against the momentum encoder; random shifts of
                   critic inputs and targets, as CURL's code (the anchor is the critic's view)
bevnav   bev       spatial (SCL, eq. 3) + temporal (TCL, eqs. 4-7, K = 3) contrast
dmcl     depth     masked latent reconstruction over depth sequences (3 stacked frames);
                   random crops of critic inputs and targets, as MLR's and CURL's code
======== ========= =================================================================
"""

from __future__ import annotations

import dataclasses

from bevnav.rl.sac import SACConfig

METHODS: dict[str, dict] = {
    "sac-p": {"encoder": "pointnet"},
    "sac-b": {"encoder": "bev"},
    "drq-b": {"encoder": "bev", "augment_critic": True},
    "curl-b": {"encoder": "bev", "aux": ("curl",), "augment_critic": True},
    "bevnav": {"encoder": "bev", "aux": ("scl", "tcl")},
    "dmcl": {"encoder": "depth", "aux": ("mlr",), "frame_stack": 3, "encoder_tau": 0.05, "augment_critic": True},
}

#: scale presets: ``cpu`` fits this 2-core machine; ``paper`` uses the paper/official sizes.
SCALES: dict[str, dict] = {
    "cpu": {"preset": "cpu", "hidden_dim": 256},
    "paper": {"preset": "paper", "hidden_dim": 1024},
}


def method_config(method: str, preset: str = "cpu", **overrides) -> SACConfig:
    """The :class:`SACConfig` of ``method`` at ``preset`` scale, with ``overrides`` applied."""
    if method not in METHODS:
        raise ValueError(f"method: unknown method {method!r} (choose from {', '.join(METHODS)})")
    if preset not in SCALES:
        raise ValueError(f"preset: unknown preset {preset!r} (choose from {', '.join(SCALES)})")
    cfg = SACConfig(method=method, **METHODS[method], **SCALES[preset])
    return dataclasses.replace(cfg, **overrides) if overrides else cfg
