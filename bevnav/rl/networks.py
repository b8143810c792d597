"""Networks of the agent: observation encoder (trunk + head), tanh-Gaussian actor, twin critic.

Observation -> features, CURL/SAC-AE style: the perception trunk (BEV, PointNet or depth CNN)
gives ``(B, C)``; a head ``Linear(C, feature_dim) -> LayerNorm -> tanh`` gives the latent
``s_t`` (official code: Linear(128, 50) -> tanh). Actor and critic see ``[s_t, state]`` with
``state = [goal distance / 10, heading error (rad), previous v, previous w]`` (the official
code's state; the heading is not divided by pi: small heading errors must steer the policy,
and with /pi a tiny agent learned a goal 2 m ahead in only some seeds).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from bevnav.perception import make_encoder, random_shift
from bevnav.perception.depth import center_crop, normalize_depth, random_crop

STATE_DIM = 4
LOG_STD_MIN, LOG_STD_MAX = -10.0, 2.0


def state_vector(obs: dict[str, torch.Tensor]) -> torch.Tensor:
    """Goal and previous action as the (B, 4) state the heads see (the same on the robot):
    [distance / 10, heading error in radians, previous v, previous w]."""
    g = obs["goal"]
    return torch.cat([g[:, :1] / 10.0, g[:, 1:2], obs["prev_action"]], dim=1)


def mlp(inp: int, hidden: int, out: int, layers: int = 2) -> nn.Sequential:
    mods, d = [], inp
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    mods.append(nn.Linear(d, out))
    return nn.Sequential(*mods)


class Encoder(nn.Module):
    """Observation dict -> latent ``(B, feature_dim)``.

    ``modality="points"`` reads ``obs["points"]`` (B, N, 3); ``"depth"`` reads ``obs["depth"]``
    (B, frames, H, W) metres, normalised and cropped to the trunk's square input (randomly
    when ``augment=True``, centred otherwise).
    """

    def __init__(self, trunk: str, preset: str, feature_dim: int = 50, **trunk_kwargs):
        super().__init__()
        self.trunk = make_encoder(trunk, preset=preset, **trunk_kwargs)
        self.modality = "depth" if trunk == "depth" else "points"
        self.head = nn.Sequential(nn.Linear(self.trunk.out_dim, feature_dim), nn.LayerNorm(feature_dim))
        self.feature_dim = feature_dim

    def prepare(self, obs: dict[str, torch.Tensor], shift: float = 0.0) -> torch.Tensor:
        """The trunk's input, with a random shift (points) or a random crop (depth) when shift > 0."""
        if self.modality == "points":
            pts = obs["points"]
            return random_shift(pts, shift) if shift > 0 else pts
        cfg = self.trunk.config  # crop first: the normalisation is per pixel, so only the crop needs it
        img = random_crop(obs["depth"], cfg.image_size) if shift > 0 else center_crop(obs["depth"], cfg.image_size)
        return normalize_depth(img, cfg.max_depth)

    def forward(self, obs: dict[str, torch.Tensor] | torch.Tensor, shift: float = 0.0) -> torch.Tensor:
        x = obs if isinstance(obs, torch.Tensor) else self.prepare(obs, shift)
        return self.latent(self.trunk(x))

    def latent(self, trunk_features: torch.Tensor) -> torch.Tensor:
        """The head: trunk features ``(B, C)`` -> ``s_t`` ``(B, feature_dim)`` in (-1, 1)."""
        return torch.tanh(self.head(trunk_features))


class Actor(nn.Module):
    """tanh-squashed Gaussian policy on ``[s_t, state]``."""

    def __init__(self, feature_dim: int, hidden: int, action_dim: int = 2):
        super().__init__()
        self.net = mlp(feature_dim + STATE_DIM, hidden, 2 * action_dim)

    def forward(self, feat: torch.Tensor, state: torch.Tensor, deterministic: bool = False):
        """Returns (action in [-1, 1], log pi(action), deterministic action)."""
        mu, log_std = self.net(torch.cat([feat, state], 1)).chunk(2, dim=-1)
        # bounded log-std, as in SAC-AE / CURL
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1)
        mean_action = torch.tanh(mu)
        if deterministic:
            return mean_action, None, mean_action
        std = log_std.exp()
        u = mu + std * torch.randn_like(mu)
        a = torch.tanh(u)
        # log N(u; mu, std) - sum log(1 - tanh(u)^2), the tanh change of variables
        log_prob = (-0.5 * ((u - mu) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        log_prob = log_prob - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return a, log_prob, mean_action


class Critic(nn.Module):
    """Twin Q-functions on ``[s_t, state, action]``."""

    def __init__(self, feature_dim: int, hidden: int, action_dim: int = 2):
        super().__init__()
        self.q1 = mlp(feature_dim + STATE_DIM + action_dim, hidden, 1)
        self.q2 = mlp(feature_dim + STATE_DIM + action_dim, hidden, 1)

    def forward(self, feat, state, action):
        x = torch.cat([feat, state, action], 1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)
