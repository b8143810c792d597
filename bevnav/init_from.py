"""Fine-tuning (``bevnav train --init-from POLICY``): a new run starts from a policy file's
encoder and actor; its critic, temperature and optimisers start fresh. The policy must have
this run's network shapes (:data:`SHAPING`); settings it learned on that shape no network
(:data:`LEARNED_ON`) may differ, and the run is told which do."""

from __future__ import annotations

import pathlib

from bevnav.errors import BevnavError
from bevnav.pretrained import pretrained_path
from bevnav.rl.sac import SACAgent
from bevnav.runs import CheckpointError, TrainConfig, load_checkpoint, policy_weights

#: the settings that shape the encoder and the actor, named when a policy cannot start a run
SHAPING = {"sac": ("encoder", "preset", "feature_dim", "hidden_dim", "pool", "bev_blocks", "frame_stack"),
           "env": ("cloud_history",)}


def init_from_path(cfg: TrainConfig) -> pathlib.Path:
    """The policy file ``cfg.init_from`` names (``pretrained``: the shipped one)."""
    return pretrained_path() if cfg.init_from == "pretrained" else pathlib.Path(cfg.init_from)


def _trained_config(ckpt: dict) -> TrainConfig | None:
    """The config a checkpoint was trained with, None where it does not read."""
    try:
        return TrainConfig.from_dict(ckpt["config"])
    except (TypeError, ValueError, BevnavError):
        return None


def init_from_policy(agent: SACAgent, cfg: TrainConfig) -> pathlib.Path:
    """Load ``cfg.init_from``'s encoder and actor into a new run's ``agent`` (the target encoder
    too); critic, temperature and optimisers keep their fresh start. Returns the policy's path.
    A policy whose networks differ in shape is a one-line error naming the settings that differ."""
    path = init_from_path(cfg)
    ckpt = load_checkpoint(path)
    ours, theirs = policy_weights(agent.state_dict()), policy_weights(ckpt["model"])
    odd = sorted(k for k in ours.keys() | theirs.keys() if k not in ours or k not in theirs
                 or ours[k].shape != theirs[k].shape)
    if odd:
        old, diff = _trained_config(ckpt), []
        for part, names in SHAPING.items() if old is not None else ():
            was, now = getattr(old, part), getattr(cfg, part)
            diff += [f"{n} {getattr(was, n)!r} (this run {getattr(now, n)!r})" for n in names
                     if getattr(was, n) != getattr(now, n)]
        raise CheckpointError(f"--init-from {path}: its networks differ from this run's at {odd[0]}"
                              + (f"; it was trained with {', '.join(diff)}" if diff else ""))
    agent.load_state_dict(theirs, strict=False)
    agent.encoder_target.load_state_dict(agent.encoder.state_dict())
    return path


#: task settings the policy learned on that do not shape its networks: a run that changes them is told
LEARNED_ON = ("sensor", "cloud_history", "history_stride", "history_points", "collision")


def learned_on_differences(cfg: TrainConfig) -> list[str]:
    """The :data:`LEARNED_ON` settings in which ``cfg`` differs from its ``init_from`` policy's run,
    as ``"cloud_history 3 (the policy's 0)"`` (how past clouds are kept only where either has them)."""
    trained = _trained_config(load_checkpoint(init_from_path(cfg)))
    if trained is None:
        return []
    old = trained.env
    names = LEARNED_ON if cfg.env.cloud_history or old.cloud_history else ("sensor", "cloud_history", "collision")
    return [f"{n} {getattr(cfg.env, n)!r} (the policy's {getattr(old, n)!r})" for n in names
            if getattr(cfg.env, n) != getattr(old, n)]
