"""Stable-Baselines3's SAC with our BEV encoder, for the learner benchmark's comparison
(:mod:`bevnav.bench.learner`): the same ``SparseDenseBEV`` and 50-d head as a features
extractor, the same 256-256 MLPs, SB3's defaults otherwise."""

from __future__ import annotations

import inspect
import statistics
import time

import torch
from torch import nn


def sb3_extractor_class():
    """A ``BaseFeaturesExtractor``: points -> SparseDenseBEV -> Linear -> LayerNorm -> tanh (the
    same encoder and head as ours), concatenated with our 4-d state (goal, previous action)."""
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    from bevnav.perception import SparseDenseBEV
    from bevnav.rl.networks import STATE_DIM, state_vector

    class BEVExtractor(BaseFeaturesExtractor):
        def __init__(self, observation_space, preset: str = "cpu", feature_dim: int = 50, pool: str = "max"):
            super().__init__(observation_space, features_dim=feature_dim + STATE_DIM)
            self.bev = SparseDenseBEV(preset=preset, pool=pool)
            self.head = nn.Sequential(nn.Linear(self.bev.out_dim, feature_dim), nn.LayerNorm(feature_dim))

        def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
            return torch.cat([torch.tanh(self.head(self.bev(obs["points"]))), state_vector(obs)], 1)

    return BEVExtractor


class SB3Case:
    """SB3's SAC (MultiInputPolicy) on one Square-World env, buffer filled by ``learn``."""

    def __init__(self, fill_steps: int, batch: int, seed: int, device, share: bool | None = None,
                 pool: str = "max"):
        from stable_baselines3 import SAC
        from stable_baselines3.sac.policies import SACPolicy

        from bevnav.envs import make_env

        default_share = inspect.signature(SACPolicy.__init__).parameters["share_features_extractor"].default
        self.share = default_share if share is None else share
        self.default_share = default_share
        policy_kwargs = {"features_extractor_class": sb3_extractor_class(),
                         "features_extractor_kwargs": {"preset": "cpu", "pool": pool},
                         "net_arch": [256, 256], "share_features_extractor": self.share}
        self.model = SAC("MultiInputPolicy", make_env("square", seed=seed), batch_size=batch,
                         buffer_size=fill_steps + 10, learning_starts=fill_steps + 10, policy_kwargs=policy_kwargs,
                         device=device, seed=seed, verbose=0)
        threads = torch.get_num_threads()
        self.model.learn(total_timesteps=fill_steps)  # random actions into the buffer, no training yet
        torch.set_num_threads(threads)
        self.batch = batch
        self.times: list[float] = []  # per gradient step, ms (calls of 2 steps)
        self.fill_steps = fill_steps

    def run_pairs(self, pairs: int, timed: bool = True) -> None:
        for _ in range(pairs):
            t = time.perf_counter()
            self.model.train(gradient_steps=2, batch_size=self.batch)
            if timed:
                self.times.append(1e3 * (time.perf_counter() - t) / 2)

    def row(self) -> dict:
        import stable_baselines3

        pol = self.model.policy
        critic_ext = pol.critic.features_extractor
        return {"version": stable_baselines3.__version__, "share_features_extractor": self.share,
                "sb3_default_share_features_extractor": self.default_share,
                "encoders": "one (actor and critic share it)" if self.share else
                            "actor, critic and target critic each have their own",
                "net_arch": [256, 256], "features_dim": critic_ext.features_dim, "batch": self.batch,
                "buffer_fill_steps": self.fill_steps, "train_ms_per_step": round(statistics.median(self.times), 2),
                "calls": len(self.times),
                "params": sum(p.numel() for p in {id(p): p for m in (pol.actor, pol.critic)
                                                  for p in m.parameters()}.values())}
