"""A training run as data: its configuration (:class:`TrainConfig`, the named recipes), the
files of its directory (``config.toml``, ``checkpoint.pt``, ``policy.pt``, ``policies/``) and
loading a trained policy back.

The training loop (:mod:`bevnav.train`), evaluation (:mod:`bevnav.evaluate`), ``bevnav
reproduce`` and the robot side (:mod:`bevnav.deploy`) all read runs through this module; it
imports neither the simulator nor the loop, so a robot loads a policy without them.
Checkpoints hold plain tensors, dicts and numbers only, so ``torch.load(weights_only=True)``
reads them.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import tempfile
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from bevnav.errors import BevnavError
from bevnav.rl.methods import METHODS, SCALES, method_config
from bevnav.rl.sac import SACAgent, SACConfig
from bevnav.task import HISTORY_FIELDS, SPEC_FIELDS, EnvSpec


class CheckpointError(BevnavError):
    """A checkpoint that cannot be loaded (missing, corrupt or from another configuration)."""


#: named recipes for ``bevnav train --recipe`` and ``bevnav bench learning``: the TrainConfig
#: fields (``train``) and SACConfig fields (``sac``) a recipe sets; the dataclasses' defaults
#: stand for the rest, and a flag given on the command line wins over its recipe.
#: ``paper``: eq. 1's reward and eq. 2's max pool as printed (the dataclasses' defaults).
#: ``tuned``: what learns at the ``cpu`` preset here (docs/experiments.md, "Does it learn?": with
#: the paper's weighting the agent does not learn to turn to the goal, with the max pool not to
#: drive around obstacles); the long runs and ``bevnav reproduce`` use it (4 envs, 0.5 updates
#: per env step, 1-step returns). ``fast``: ``tuned``'s reward and pooling with what learns
#: fastest per wall-clock second here (docs/learning_speed.md): 3-step returns, more envs and
#: fewer updates per env step.
_TUNED = {"train": {"velocity_weight": 0.5, "progress_weight": 10.0}, "sac": {"pool": "flatten"}}
_FAST = {"train": {**_TUNED["train"], "num_envs": 8, "updates_per_step": 0.25}, "sac": {**_TUNED["sac"], "n_step": 3}}
#: ``frozen``: ``fast`` until env step 20,000 (about 10 minutes here), then SEER's frozen encoder
#: (:meth:`~bevnav.rl.sac.SACAgent.freeze_encoder`): actor and critic on stored latents, one
#: update per env step at batch 128. ``frozen-memory``: ``frozen`` with 3 past clouds (0.3 s
#: apart, 256 points each) in every observation (:mod:`bevnav.robot.history`): most of
#: ``frozen``'s collisions hit a box beside the robot, outside the camera's view
#: (docs/learning_speed.md, "Memory of what left the view")
_FROZEN = {"train": {**_FAST["train"], "freeze_encoder_at": 20_000, "frozen_updates_per_step": 1.0,
                     "frozen_batch_size": 128}, "sac": _FAST["sac"]}
RECIPES: dict[str, dict[str, dict]] = {
    "paper": {"train": {"velocity_weight": 1.0, "progress_weight": 1.0}, "sac": {"pool": "max"}},
    "tuned": _TUNED,
    "fast": _FAST,
    "frozen": _FROZEN,
    "frozen-memory": {"train": {**_FROZEN["train"], "cloud_history": 3, "history_stride": 3, "history_points": 256},
                      "sac": _FROZEN["sac"]},
}
#: ``long``: ``frozen-memory`` for runs of hours: at the freeze the replay keeps latents only, 1M
#: rows of them (about 0.25 GiB), so that past 100k env steps (about 20 minutes here) the ring no
#: longer drops the oldest rows; the same run as ``frozen-memory`` until then
RECIPES["long"] = {"train": {**RECIPES["frozen-memory"]["train"], "frozen_buffer_size": 1_000_000},
                   "sac": RECIPES["frozen-memory"]["sac"]}
#: the fields some recipe sets (TrainConfig's, EnvSpec's or SACConfig's)
RECIPE_FIELDS = sorted({name for recipe in RECIPES.values() for part in recipe.values() for name in part})


def config_field(cfg: "TrainConfig", name: str):
    """The value of field ``name`` of a run's config, wherever it lives: the run's own fields, its
    task (``cfg.env``) or its learner (``cfg.sac``)."""
    return next(getattr(part, name) for part in (cfg, cfg.env, cfg.sac) if hasattr(part, name))


#: each recipe in a phrase, for ``--help`` (the comments above say why each is what it is)
RECIPE_SUMMARY = {
    "long": "frozen-memory keeping 1M rows of latents once frozen: the same run until its replay would drop a "
            "row, and no decline over 2 hours",
    "frozen-memory": "frozen with 3 past clouds 0.3 s apart in every observation",
    "frozen": "fast, then the encoder frozen at step 20000 and actor and critic trained on stored latents",
    "fast": "tuned's reward and pooling, 8 envs, 0.25 updates per env step, 3-step returns",
    "tuned": "the reward weights (0.5, 10) and flatten pooling that learn here; what bevnav reproduce uses",
    "paper": "eq. 1's reward and eq. 2's max pool as printed",
}


def _flag(default, text: str, **more):
    """A field whose ``bevnav train`` flag is generated (:func:`bevnav.cli.add_dataclass_arguments`):
    its default and help text (``choices``: a callable reading a registry)."""
    return field(default=default, metadata={"help": text, **more})


#: the recipe of ``bevnav train`` when none is named: ``long``, the run of ``frozen-memory`` (the
#: fastest to validation SR 0.8 here, docs/learning_speed.md) until its replay would drop a row,
#: and the only recipe measured past that, for 2 hours without a decline ("Two hours: recipe
#: long"). ``bevnav reproduce`` keeps ``tuned``, the recipe its 27 runs were trained with.
DEFAULT_RECIPE = "long"


@dataclass
class TrainConfig:
    """A training run: the method and its recipe's loop settings, the task (:attr:`env`) and the
    learner (:attr:`sac`). Fields with a help text are ``bevnav train``'s flags."""

    method: str = _flag("bevnav", "method to train", choices=lambda: sorted(METHODS))
    steps: int = _flag(200_000, "env steps in total, all envs together (with --resume: a new total to extend the run)")
    seed: int = _flag(0, "seed of the run (torch, numpy, the envs' episodes)")
    out: str = _flag("runs/bevnav", "run directory")
    preset: str = _flag("cpu", "network sizes", choices=lambda: list(SCALES))
    device: str = _flag("auto", "auto, cpu or cuda[:N]")
    num_envs: int = _flag(4, "parallel envs (one batched vector env)")
    warmup: int = _flag(1000, "random-action env steps before learning")
    updates_per_step: float = _flag(0.5, "gradient updates per env step, all envs together")
    buffer_size: int = _flag(100_000, "replay capacity in rows")
    eval_every: int = _flag(10_000, "env steps between evaluations")
    eval_episodes: int = _flag(20, "episodes per evaluation")
    eval_seed: int = 10_000  # episode set of the evaluations during training (unseen in training)
    eval_every_s: float = 0.0  # also evaluate every this many seconds of training (evaluations excluded); 0: off
    time_budget_s: float = 0.0  # stop (finished) after this many seconds of training, evaluations excluded; 0: off
    checkpoint_every: int = _flag(5_000, "env steps between checkpoints")
    save_buffer: bool = _flag(True, "do not save the replay buffer with checkpoints")
    keep_policies: bool = _flag(True, "do not keep a policy per evaluation under RUN/policies/ (~2 MB each, cpu preset)")
    log_every: int = _flag(1_000, "env steps between loss/throughput log rows")
    threads: int = _flag(0, "torch and numba threads (0: all cores)")
    # SEER (SACAgent.freeze_encoder): from this env step on, the encoder is frozen, the replay
    # keeps each observation's latent, and actor and critic train on those at their own ratio
    # and batch size (MLP passes only); 0: never
    freeze_encoder_at: int = _flag(0, "freeze the encoder at this env step and train actor and critic on stored "
                                      "latents (SEER; 0: never)", metavar="STEP")
    frozen_updates_per_step: float = _flag(1.0, "gradient updates per env step once frozen")
    frozen_batch_size: int = _flag(256, "batch size once frozen")
    frozen_buffer_size: int = _flag(0, "once frozen, keep latents only (no clouds or images) in a replay of this "
                                       "many rows, the newest rows carried over (0: the replay as it is)")
    # fine-tuning (init_from_policy): a policy file's encoder and actor start the run; a fresh
    # critic trains alone for the first init_hold env steps (warm-up included), so that its random
    # gradients do not unlearn the actor, and the warm-up acts with the policy, not at random
    init_from: str = _flag("", "start from this policy file's encoder and actor (fine-tuning; 'pretrained': the "
                               "shipped policy); the critic starts fresh", metavar="POLICY")
    init_hold: int = _flag(5000, "with --init-from: env steps in which only the critic trains", metavar="STEPS")
    env: EnvSpec = field(default_factory=EnvSpec)  # the task (world, pedestrians, sensor, reward weights, ...)
    sac: SACConfig = field(default_factory=SACConfig)

    def __post_init__(self):
        # the observation carries a depth image exactly when the method's encoder reads one
        if self.env.depth_image != (self.sac.encoder == "depth"):
            self.env = self.env.replace(depth_image=self.sac.encoder == "depth")
        # counts that must be positive (or not negative): a clear error before any run directory is made
        for name in ("steps", "num_envs", "buffer_size", "eval_every", "eval_episodes",
                     "checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                raise BevnavError(f"{name}: must be >= 1, got {getattr(self, name)}")
        for name in ("warmup", "updates_per_step", "threads", "eval_every_s", "time_budget_s", "freeze_encoder_at",
                     "frozen_updates_per_step", "frozen_buffer_size"):
            if getattr(self, name) < 0:
                raise BevnavError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if 0 < self.freeze_encoder_at < self.warmup:
            raise BevnavError(f"freeze_encoder_at: must be 0 (never) or >= warmup ({self.warmup}), "
                              f"got {self.freeze_encoder_at}")
        if self.frozen_batch_size < 2:
            raise BevnavError(f"frozen_batch_size: must be >= 2, got {self.frozen_batch_size}")
        if self.env.cloud_history and self.sac.encoder == "depth":
            raise BevnavError(f"cloud_history: {self.method} sees depth images, not clouds (it has frame_stack)")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["env"] = self.env.to_dict()
        d["sac"] = self.sac.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        """From :meth:`to_dict`'s form; EnvSpec's fields may also stand at the top level (configs
        written before the ``[env]`` table, and :func:`make_config`'s keywords)."""
        d = dict(d)
        env = {**{k: d.pop(k) for k in SPEC_FIELDS if k in d}, **d.pop("env", {})}
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise BevnavError(f"config: unknown keys {sorted(unknown)}")
        sac = SACConfig.from_dict(d.pop("sac", {}))
        return cls(sac=sac, env=EnvSpec(**env), **d)


def resolve_device(device: str | torch.device) -> torch.device:
    """``auto`` -> CUDA when there is one, else CPU; a CUDA device on a machine without CUDA is a
    one-line error."""
    device = str(device)
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise BevnavError(f"--device {device}: CUDA is not available on this machine")
    return torch.device(device)


def _atomic_torch_save(obj, path: pathlib.Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    os.close(fd)
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _np_rng_state(rng: np.random.Generator) -> dict:
    st = rng.bit_generator.state
    return {"bit_generator": st["bit_generator"], "state": {k: int(v) for k, v in st["state"].items()},
            "has_uint32": int(st["has_uint32"]), "uinteger": int(st["uinteger"])}


def set_np_rng_state(rng: np.random.Generator, st: dict) -> None:
    rng.bit_generator.state = st


def save_checkpoint(path, agent: SACAgent, cfg: TrainConfig, step: int, updates: int, rng: np.random.Generator,
                    extra: dict | None = None) -> None:
    ckpt = {
        "format": "bevnav-checkpoint-1",
        "config": cfg.to_dict(),
        "step": step,
        "updates": updates,
        "model": agent.state_dict(),
        "optimizers": {k: o.state_dict() for k, o in agent.optimizers.items()},
        "rng": {"numpy": _np_rng_state(rng), "torch": torch.get_rng_state()},
        "extra": extra or {},
    }
    _atomic_torch_save(ckpt, pathlib.Path(path))


def load_checkpoint(path) -> dict:
    """Load a checkpoint with ``weights_only=True``; a missing, corrupt or foreign file raises
    :class:`CheckpointError` with one line."""
    path = pathlib.Path(path)
    if not path.exists():
        hint = " (the archived policies are on the `policies` branch: `make policies`)" if "artifacts" in path.parts else ""
        raise CheckpointError(f"{path}: no such checkpoint{hint}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a bad file
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") not in ("bevnav-checkpoint-1", "bevnav-policy-1"):
        raise CheckpointError(f"{path}: not a bevnav checkpoint")
    return ckpt


def load_agent_state(agent: SACAgent, state: dict, path) -> None:
    try:
        agent.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0]
        raise CheckpointError(f"{path}: checkpoint does not match this configuration ({first})") from None


#: the parts of an agent a policy file holds (:func:`export_policy`)
POLICY_PARTS = ("encoder.", "actor.")


def policy_weights(state: dict) -> dict:
    """The encoder's and the actor's entries of an agent's ``state_dict``: what a policy file keeps."""
    return {k: v for k, v in state.items() if k.startswith(POLICY_PARTS)}


def export_policy(path, agent: SACAgent, cfg: TrainConfig, step: int, metrics: dict | None = None) -> None:
    """Encoder + actor only (what evaluation and deployment need)."""
    model = policy_weights(agent.state_dict())
    _atomic_torch_save({"format": "bevnav-policy-1", "config": cfg.to_dict(), "step": step, "model": model,
                        "metrics": metrics or {}}, pathlib.Path(path))


def policy_snapshot_path(out, step: int) -> pathlib.Path:
    """Where the policy evaluated at env step ``step`` is kept: ``OUT/policies/step_NNNNNNN.pt``."""
    return pathlib.Path(out) / "policies" / f"step_{step:07d}.pt"


def kept_policies(out) -> list[tuple[int, pathlib.Path]]:
    """(step, path) of every policy kept under ``OUT/policies/``, by step."""
    found = pathlib.Path(out).glob("policies/step_*.pt")
    return sorted((int(p.stem.split("_")[1]), p) for p in found)


def resolve_policy(spec: str) -> tuple[pathlib.Path, int | None, pathlib.Path]:
    """``RUN`` or ``RUN@STEP`` -> (run directory, step or None, policy file): ``RUN/policy.pt``
    or the policy kept at STEP. A malformed STEP or a missing file is a one-line error naming
    the kept steps."""
    run_s, _, step_s = spec.partition("@")
    run = pathlib.Path(run_s)
    if step_s and not step_s.isdigit():
        raise BevnavError(f"{spec}: STEP must be an env step, e.g. {run_s}@150000")
    step = int(step_s) if step_s else None
    path = run / "policy.pt" if step is None else policy_snapshot_path(run, step)
    if not path.exists():
        kept = [s for s, _ in kept_policies(run)]
        raise BevnavError(f"{path} does not exist"
                          + (f" (kept steps: {', '.join(map(str, kept))})" if step is not None and kept else ""))
    return run, step, path


def load_policy(path, device="cpu") -> tuple[SACAgent, TrainConfig]:
    """An agent ready to ``act`` from a policy or training checkpoint; ``agent.step`` is the
    env step the checkpoint was written at."""
    ckpt = load_checkpoint(path)
    try:
        cfg = TrainConfig.from_dict(ckpt["config"])
    except (TypeError, ValueError, BevnavError) as exc:
        raise CheckpointError(f"{path}: bad config in checkpoint ({exc})") from None
    agent = SACAgent(cfg.sac, device=resolve_device(device))
    model = ckpt["model"]
    if ckpt["format"] == "bevnav-policy-1":
        missing = agent.load_state_dict(model, strict=False).missing_keys
        bad = [k for k in missing if k.startswith(POLICY_PARTS)]
        if bad:
            raise CheckpointError(f"{path}: checkpoint lacks {bad[0]}")
    else:
        load_agent_state(agent, model, path)
    agent.eval()
    agent.step = int(ckpt.get("step", -1))
    return agent, cfg


@dataclass
class Policy:
    """A policy ready to act and what an evaluation reports of it: ``agent`` (``act(obs,
    deterministic) -> (E, 2)`` actions and ``step``, the env step it was saved at), its
    ``method``, the task it was trained on (``env``: its sensor, collision model and past clouds
    are the policy's own), the depth frames it stacks and where it came from (``source``)."""

    agent: Any
    method: str
    env: EnvSpec
    frame_stack: int = 1
    source: str = ""


def open_policy(path, device="cpu") -> Policy:
    """:func:`load_policy` as a :class:`Policy`."""
    agent, cfg = load_policy(path, device=device)
    return Policy(agent, cfg.method, cfg.env, cfg.sac.frame_stack, str(path))


def write_config(cfg: TrainConfig, out: pathlib.Path) -> None:
    import tomli_w

    (out / "config.toml").write_text(tomli_w.dumps(cfg.to_dict()))


def read_config(out: pathlib.Path) -> TrainConfig:
    path = out / "config.toml"
    if not path.exists():
        raise BevnavError(f"{out}: no config.toml (is this a bevnav run directory?)")
    try:
        return TrainConfig.from_dict(tomllib.loads(path.read_text()))
    except tomllib.TOMLDecodeError as exc:
        raise BevnavError(f"{path}: not valid TOML ({exc})") from None


def recipe_config(method="bevnav", recipe=DEFAULT_RECIPE, preset="cpu", **kw) -> TrainConfig:
    """:func:`make_config` with :data:`RECIPES` ``[recipe]``'s fields where ``kw`` (and its
    ``sac_overrides``) does not give them. A recipe's past clouds are left out for a method that
    sees depth images (``dmcl``: it stacks frames instead)."""
    if recipe not in RECIPES:
        raise BevnavError(f"recipe: unknown recipe {recipe!r} (choose from {', '.join(RECIPES)})")
    r = RECIPES[recipe]
    train = dict(r["train"])
    if METHODS.get(method, {}).get("encoder") == "depth":
        for name in HISTORY_FIELDS:
            train.pop(name, None)
    sac = {**r["sac"], **(kw.pop("sac_overrides", None) or {})}
    return make_config(method, preset, sac_overrides=sac, **{**train, **kw})


def make_config(method="bevnav", preset="cpu", **kw) -> TrainConfig:
    """A TrainConfig for ``method`` at ``preset``; ``sac_overrides`` (dict) tunes the SAC part."""
    sac_over = kw.pop("sac_overrides", {}) or {}
    try:
        sac = method_config(method, preset, **sac_over)
    except (ValueError, TypeError) as exc:
        raise BevnavError(str(exc)) from None
    env = {k: kw.pop(k) for k in SPEC_FIELDS if k in kw}  # the task's fields, given flat
    base = kw.pop("env", None) or EnvSpec()
    return TrainConfig(method=method, preset=preset, sac=sac, env=base.replace(**env), **kw)
