"""Soft Actor-Critic with an encoder trained by the critic and auxiliary losses (paper III-E).

One agent class for every method; a method only picks the encoder trunk, the augmentation
and the auxiliary losses (:mod:`bevnav.rl.methods`). Gradient flow (CURL/DrQ convention):
the critic loss and the auxiliary losses train the encoder; the actor sees detached latents;
the target critic bootstraps with its own EMA encoder.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from bevnav.perception.bev import bev_sparse_channels
from bevnav.rl.aux_losses import AUX_LOSSES
from bevnav.rl.networks import Actor, Critic, Encoder, state_vector


#: the depth crop of the runs made before ``SACConfig.depth_crop`` (their configs lack the key):
#: 56 x 56, which kept 70 % of the image's width (about 66 of the camera's 85 deg)
LEGACY_DEPTH_CROP = (56, 56)


@dataclass
class SACConfig:
    """Hyper-parameters (defaults: the paper and the official code, official_code.md)."""

    method: str = "bevnav"
    preset: str = "cpu"
    encoder: str = "bev"  # bev | pointnet | depth
    feature_dim: int = 50
    hidden_dim: int = 256  # actor/critic MLP width (official: 1024)
    gamma: float = 0.99
    tau: float = 0.01  # target critic EMA
    encoder_tau: float = 0.01  # target encoder EMA
    batch_size: int = 64
    lr: float = 1e-3
    lr_decay_every: int = field(default=0, metadata={"help": "updates between lr decays (by lr_decay_gamma; 0: constant)"})
    lr_decay_gamma: float = 0.5
    init_alpha: float = 0.1
    alpha_lr: float = 1e-4
    alpha_betas: tuple[float, float] = (0.5, 0.999)
    actor_update_every: int = 2
    target_update_every: int = 2
    shift: float = field(default=0.01, metadata={"help": "random-shift magnitude of the views, m (paper 0.01, official "
                                                          "code 0.1)"})
    augment_critic: bool = False  # DrQ: shift critic inputs and targets
    aux: tuple[str, ...] = ()  # any of "scl", "tcl", "curl", "mlr"
    aux_weight: dict = field(default_factory=lambda: {"scl": 1.0, "tcl": 1.0, "curl": 1.0, "mlr": 1.0})
    k: int = field(default=3, metadata={"help": "TCL prediction window K (bevnav; 0 disables TCL)"})
    aux_rows: int = field(default=0, metadata={"help": "batch rows the SCL/TCL/CURL losses use, sequences for MLR "
                                                       "(0: all; 32 at batch 64 halves their cost)"})
    seq_len: int = 8  # MLR sequence length
    frame_stack: int = 1  # depth frames stacked (DMCL: 3)
    # depth crop (rows, columns) of the 60 x 80 image: 84 % of each side, as the official DMCL's
    # 84 of 100, so the crop keeps the camera's aspect and most of its 85 deg field of view
    depth_crop: tuple[int, int] = (50, 67)
    backend: str = "auto"
    n_step: int = field(default=1, metadata={"help": "n-step returns for the critic target (1: the paper's one-step "
                                                     "SAC)"})
    pool: str = field(default="max", metadata={"help": "BEV latent pooling: max (the paper's eq. 2) or flatten (keeps "
                                                       "where obstacles are; BEVConfig.pool)",
                                               "choices": lambda: ["max", "flatten"]})
    bev_blocks: int = field(default=0, metadata={"help": "sparse blocks of the BEV encoder, each after the first "
                                                         "halving the grid: 4 (both presets) ends at 8 x 16 cells of "
                                                         "1.2 m, 3 at 16 x 32 of 0.6 m, 2 at 32 x 64 of 0.3 m; 0: the "
                                                         "preset's"})

    def __post_init__(self):
        if self.n_step < 1:
            raise ValueError(f"n_step: must be >= 1, got {self.n_step}")
        if self.bev_blocks < 0:
            raise ValueError(f"bev_blocks: must be >= 0 (0: the preset's), got {self.bev_blocks}")
        if self.bev_blocks and self.encoder == "bev":
            bev_sparse_channels(self.preset, self.bev_blocks)  # within the preset's blocks, or a one-line error
        unknown = [a for a in self.aux if a not in AUX_LOSSES]
        if unknown:
            raise ValueError(f"aux: unknown auxiliary loss {unknown[0]!r} (choose from {', '.join(AUX_LOSSES)})")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["alpha_betas"] = list(self.alpha_betas)
        d["aux"] = list(self.aux)
        d["depth_crop"] = list(self.depth_crop)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "SACConfig":
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"config: unknown keys {sorted(unknown)}")
        d = dict(d)
        if d.get("encoder") == "depth" and "depth_crop" not in d:
            d["depth_crop"] = LEGACY_DEPTH_CROP  # a run made before the field: its networks' shapes
        for key in ("alpha_betas", "aux", "depth_crop"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)

    @property
    def horizon(self) -> int:
        """How many steps ahead the auxiliary losses look (the replay batch's sequence length;
        0: none needs sequences; the SAC transitions themselves are sampled from every step)."""
        h = 0
        if "tcl" in self.aux and self.k > 0:
            h = max(h, self.k)
        if "mlr" in self.aux:
            h = max(h, self.seq_len)
        return h


class SACAgent(nn.Module):
    """Encoder + actor + twin critic (+ targets) + auxiliary heads, and their optimisers."""

    def __init__(self, cfg: SACConfig, action_dim: int = 2, device: str | torch.device = "cpu"):
        super().__init__()
        self.cfg = cfg
        trunk_kw = {"backend": cfg.backend, "pool": cfg.pool} if cfg.encoder == "bev" else {}
        if cfg.encoder == "bev" and cfg.bev_blocks:
            trunk_kw["sparse_channels"] = bev_sparse_channels(cfg.preset, cfg.bev_blocks)
        if cfg.encoder == "depth":
            trunk_kw["frames"] = cfg.frame_stack
            trunk_kw["image_size"] = tuple(cfg.depth_crop)
        self.encoder = Encoder(cfg.encoder, cfg.preset, cfg.feature_dim, **trunk_kw)
        self.actor = Actor(cfg.feature_dim, cfg.hidden_dim, action_dim)
        self.critic = Critic(cfg.feature_dim, cfg.hidden_dim, action_dim)
        self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(cfg.init_alpha)))
        self.target_entropy = -float(action_dim)
        aux = {name: build(cfg, action_dim) for name, build in AUX_LOSSES.items() if name in cfg.aux}
        self.aux = nn.ModuleDict({name: m for name, m in aux.items() if m is not None})
        #: after :meth:`freeze_encoder`: the encoders no longer train, and the update reads the
        #: latents of ``obs["latent"]`` where the batch has them (stored in the replay)
        self.frozen = False
        self.to(device)
        self.device = torch.device(device)

        # fused Adam: one kernel over all parameters (3.5x faster a step on CPU than the default
        # per-tensor loop, measured on the critic + encoder's 34 tensors); the same update rule
        adam = lambda params, **kw: torch.optim.Adam(params, fused=True, **kw)
        self.critic_opt = adam(list(self.critic.parameters()) + list(self.encoder.parameters()), lr=cfg.lr)
        self.actor_opt = adam(self.actor.parameters(), lr=cfg.lr)
        self.alpha_opt = adam([self.log_alpha], lr=cfg.alpha_lr, betas=cfg.alpha_betas)
        self.aux_opt = adam(self.aux.parameters(), lr=cfg.lr) if len(self.aux) else None
        self.optimizers = {"critic": self.critic_opt, "actor": self.actor_opt, "alpha": self.alpha_opt}
        if self.aux_opt is not None:
            self.optimizers["aux"] = self.aux_opt

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp()

    # ----------------------------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: dict[str, torch.Tensor], deterministic: bool = False, return_latent: bool = False):
        """Actions (B, 2) in [-1, 1] for a batch of observations (torch tensors on the agent's
        device); with ``return_latent`` also the encoder's latents (B, feature_dim)."""
        feat = self.encoder(obs)
        action, _, mean = self.actor(feat, state_vector(obs), deterministic)
        action = mean if deterministic else action
        return (action, feat) if return_latent else action

    # ----------------------------------------------------------------------------------
    def freeze_encoder(self) -> None:
        """Stop training the encoder; from now on the update may read stored latents.

        SEER (Chen et al. 2021, "Improving Computational Efficiency in Visual Reinforcement
        Learning via Stored Embeddings"): once the encoder has learned what control needs, freeze
        it, keep each observation's latent in the replay and train actor and critic on those.
        An update then costs MLP passes only (no encoder forward or backward, no auxiliary loss:
        they train only the encoder), so many more fit in a second. The target encoder becomes
        the encoder, so a stored latent serves the TD target too.
        """
        self.encoder.requires_grad_(False)
        self.encoder_target.load_state_dict(self.encoder.state_dict())
        self.frozen = True

    def features(self, obs: dict[str, torch.Tensor], target: bool = False, shift: float = 0.0) -> torch.Tensor:
        """The latent of a batch of observations: the stored ``obs["latent"]`` once frozen (where
        given), else the online or (``target``) target encoder's, with a random shift."""
        if self.frozen and "latent" in obs:
            return obs["latent"]
        encoder = self.encoder_target if target else self.encoder
        if self.frozen:
            with torch.no_grad():
                return encoder(obs)
        return encoder(obs, shift=shift)

    # ----------------------------------------------------------------------------------
    def update(self, batch: dict, step: int, train_actor: bool = True) -> dict[str, float]:
        """One gradient step of SAC (+ auxiliary losses) on a replay batch; returns the losses.
        ``train_actor=False`` updates the critic only (a fine-tuned run's fresh critic)."""
        cfg = self.cfg
        info, feat, state = self.update_critic(batch)
        if train_actor and step % cfg.actor_update_every == 0:
            info.update(self.update_actor(feat.detach(), state))  # the actor never trains the encoder
        info["alpha"] = self.alpha.item()
        if step % cfg.target_update_every == 0:
            soft_update(self.critic_target, self.critic, cfg.tau)
            if not self.frozen:
                soft_update(self.encoder_target, self.encoder, cfg.encoder_tau)
        self.set_lr(step + 1)
        return info

    def set_lr(self, updates: int) -> float:
        """Step decay: lr * gamma ** (updates // lr_decay_every) for actor, critic/encoder and aux."""
        cfg = self.cfg
        lr = cfg.lr * (cfg.lr_decay_gamma ** (updates // cfg.lr_decay_every) if cfg.lr_decay_every else 1.0)
        for name, opt in self.optimizers.items():
            if name != "alpha":
                for g in opt.param_groups:
                    g["lr"] = lr
        return lr

    @torch.no_grad()
    def td_target(self, batch: dict, ctx: dict | None = None) -> torch.Tensor:
        """y = r + gamma (1 - terminated) (min_i Q'_i(s', a') - alpha log pi(a'|s')), a' ~ pi(s').

        Truncation (timeout) bootstraps; only termination (goal, collision) cuts the return.
        With n-step batches ``r`` is the discounted sum and ``gamma`` becomes ``discount = gamma^m``
        (the usual uncorrected n-step SAC target, as DrQ-v2 uses). When ``ctx`` is given, the
        target encoder's latent of ``next_obs`` is left in ``ctx["next_feat_target"]`` (TCL
        reuses it when ``n_step == k``: see :class:`~bevnav.rl.aux_losses.TemporalContrast`).
        """
        cfg = self.cfg
        nxt = batch["next_obs"]
        shift = cfg.shift if cfg.augment_critic else 0.0
        next_state = state_vector(nxt)
        # one encoder pass: the target encoder's latent feeds both a' ~ pi and Q' (the official
        # code also uses one trunk pass here; the online encoder would cost another forward)
        next_feat = self.features(nxt, target=True, shift=shift)
        if ctx is not None and shift == 0.0:
            ctx["next_feat_target"] = next_feat
        next_action, next_logp, _ = self.actor(next_feat, next_state)
        q1_t, q2_t = self.critic_target(next_feat, next_state, next_action)
        target_v = torch.min(q1_t, q2_t) - self.alpha * next_logp
        discount = batch.get("discount", cfg.gamma)
        return batch["reward"] + discount * (1.0 - batch["terminated"]) * target_v

    def update_critic(self, batch: dict):
        """Critic loss + auxiliary losses, one optimiser step for critic, encoder and aux heads."""
        cfg = self.cfg
        obs = batch["obs"]
        state = state_vector(obs)
        ctx: dict = {}  # what the auxiliary losses may reuse of this update
        y = self.td_target(batch, ctx)
        view_shift = cfg.shift if (cfg.augment_critic or "scl" in cfg.aux) else 0.0
        feat = self.features(obs, shift=view_shift)  # trains the encoder through the critic (until frozen)
        q1, q2 = self.critic(feat, state, batch["action"])
        critic_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        # auxiliary losses on the encoder: SCL (eq. 3), TCL (eq. 7), CURL, MLR
        ctx["feat"] = feat
        aux = {} if self.frozen else self.aux  # they train only the encoder
        aux_losses = {name: module.loss(self, batch, ctx) for name, module in aux.items()}
        total = critic_loss + sum(cfg.aux_weight.get(n, 1.0) * l for n, l in aux_losses.items())
        self.critic_opt.zero_grad(set_to_none=True)
        train_aux = self.aux_opt is not None and not self.frozen
        if train_aux:
            self.aux_opt.zero_grad(set_to_none=True)
        total.backward()
        self.critic_opt.step()
        if train_aux:
            self.aux_opt.step()
        info = {"critic_loss": critic_loss.item(), "q": q1.mean().item()}
        info.update({f"{n}_loss": l.item() for n, l in aux_losses.items()})
        return info, feat, state

    def update_actor(self, feat: torch.Tensor, state: torch.Tensor) -> dict[str, float]:
        """Actor loss E[alpha log pi - min Q] and the temperature loss (target entropy -|A|)."""
        action, logp, _ = self.actor(feat, state)
        q1_pi, q2_pi = self.critic(feat, state, action)
        actor_loss = (self.alpha.detach() * logp - torch.min(q1_pi, q2_pi)).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        alpha_loss = (self.alpha * (-logp.detach() - self.target_entropy)).mean()
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()
        return {"actor_loss": actor_loss.item(), "alpha_loss": alpha_loss.item(), "entropy": -logp.mean().item()}


@torch.no_grad()
def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """target <- (1 - tau) * target + tau * online, parameters and buffers."""
    for t, o in zip(target.parameters(), online.parameters()):
        t.lerp_(o, tau)
    for t, o in zip(target.buffers(), online.buffers()):
        t.copy_(o)
