"""Acting with an agent: depth frames stacked as the replay stacks them, observations as
tensors, and an agent as a ``policy(obs) -> actions`` callable (what the training loop, the
episode loop and the tools act through)."""

from __future__ import annotations

import numpy as np
import torch


class FrameStack:
    """Keeps the last ``n`` depth frames of each env for acting (the replay buffer rebuilds the
    same stacks from its rows); the first frame of an episode is repeated."""

    def __init__(self, n: int):
        self.n = n
        self.frames = None

    def __call__(self, depth: np.ndarray, new_episode: np.ndarray) -> np.ndarray:
        if self.frames is None:
            self.frames = np.repeat(depth[:, None], self.n, axis=1)
        else:
            self.frames = np.concatenate([self.frames[:, 1:], depth[:, None]], axis=1)
            self.frames[new_episode] = np.repeat(depth[new_episode][:, None], self.n, axis=1)
        return self.frames


def obs_to_torch(obs: dict, device, stack: FrameStack | None = None, new_episode=None) -> dict:
    """A batch of observations (numpy) as float32 tensors on ``device``; with ``stack``, the
    depth image becomes the stack of the last frames (``new_episode``: envs whose episode began)."""
    out = {k: torch.as_tensor(np.asarray(v, np.float32), device=device) for k, v in obs.items()}
    if stack is not None and "depth" in obs:
        out["depth"] = torch.as_tensor(stack(obs["depth"], new_episode).astype(np.float32), device=device)
    return out


def agent_policy(agent, deterministic: bool = True):
    """``policy(obs_tensors) -> actions (E, 2)``: the agent's mean action (or a sample)."""
    def policy(obs):
        return agent.act(obs, deterministic=deterministic)
    return policy
