"""Self-supervised auxiliary losses that train the encoder beside the critic.

* :class:`SpatialContrast` (SCL, paper eq. 3): SimSiam between two shifted views of a cloud.
* :class:`TemporalContrast` (TCL, eqs. 4-7): predict the latent K steps ahead from s_t and the
  actions in between; InfoNCE against the target encoder's latent, in-batch negatives.
* :class:`CURLContrast` (CURL-B): bilinear InfoNCE between an anchor view and a momentum view.
* :class:`MaskedLatentReconstruction` (DMCL): mask frames of a depth sequence, reconstruct their
  latents with one attention layer, InfoNCE against the EMA encoder's latents.

Each module's ``loss(agent, batch, ctx)`` returns a scalar; ``ctx`` carries what the SAC update
already computed (``feat``: online latents of the critic's input view, with gradients;
``next_feat_target``: the target encoder's latents of ``next_obs``, when unshifted).
SCL, TCL and CURL use the first ``agent.cfg.aux_rows`` rows of the (randomly sampled) batch
when that is > 0, MLR its first ``aux_rows`` sequences: their extra encoder passes cost in
proportion to the rows.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from bevnav.rl.networks import mlp


def _rows(agent, n: int) -> slice:
    """The first ``aux_rows`` of ``n`` rows (all when ``aux_rows`` is 0)."""
    r = agent.cfg.aux_rows
    return slice(0, min(r, n) if r > 0 else n)


def _take(obs: dict, rows) -> dict:
    """The rows (a slice, indices or a boolean mask) of every tensor of an observation dict."""
    return {k: v[rows] for k, v in obs.items()}


def info_nce(query: torch.Tensor, keys: torch.Tensor) -> torch.Tensor:
    """Softmax cross-entropy over the logits ``query @ keys.T``; the positive of row i is key i.

    The paper's eq. 7 is printed without the exponential (a ratio of raw dot products, which is
    undefined for negative products); we use the standard InfoNCE, i.e. eq. 7 with exp(.).
    Callers choose the similarity: bilinear ``q W k^T`` for CURL (as CURL and the official
    code), cosine / temperature 0.1 for TCL and MLR (bounded logits with tanh latents).
    Logits are shifted by their row max for stability.
    """
    logits = query @ keys.T
    logits = logits - logits.max(dim=1, keepdim=True).values.detach()
    return F.cross_entropy(logits, torch.arange(len(query), device=query.device))


class SpatialContrast(nn.Module):
    """L_sc (eq. 3): 1 - cos(h(g(y1)), sg(g(y2))) over two independently shifted views.

    One-sided, as eq. 3 is printed: the online branch is the critic's input view y1 (already
    computed, with gradients); the stop-gradient branch y2 is a second shift of the same cloud
    through the same encoder under no_grad (SimSiam's stop-gradient; symmetrising the loss
    would need a second backward pass through the encoder, ~1.8x the update cost).
    """

    def __init__(self, feature_dim: int, hidden: int, shift: float):
        super().__init__()
        self.projector = mlp(feature_dim, hidden, feature_dim, layers=1)  # g
        self.predictor = mlp(feature_dim, hidden, feature_dim, layers=1)  # h
        self.shift = shift

    def loss(self, agent, batch, ctx) -> torch.Tensor:
        rows = _rows(agent, len(ctx["feat"]))
        y1 = ctx["feat"][rows]  # view 1: the critic's input, already shifted
        with torch.no_grad():
            y2 = agent.encoder(_take(batch["obs"], rows), shift=self.shift)  # view 2: an independent shift
            z2 = self.projector(y2)
        p1 = self.predictor(self.projector(y1))
        return 1.0 - F.cosine_similarity(p1, z2, dim=-1).mean()


class TemporalContrast(nn.Module):
    """L_tc (eqs. 4-7) with prediction window K.

    c = MLP([a_t .. a_{t+K-1}]) (eq. 4), x_hat = MLP([c, s_t]) (eq. 5), x = MLP(s_{t+K}) with
    s_{t+K} from the target encoder (eq. 6), InfoNCE (eq. 7). The K actions a_t .. a_{t+K-1}
    are the ones that lead from o_t to o_{t+K} (the official code uses these K; the paper's
    a_{t+k} is taken after o_{t+k} and carries nothing about it).

    With ``n_step == K`` the critic's bootstrap observation of every row that reaches K steps
    ahead is o_{t+K} itself (the replay cuts neither at those rows), so s_{t+K} is taken from
    the TD target's target-encoder pass instead of a second one: the same numbers, one
    target-encoder pass fewer per update.
    """

    def __init__(self, feature_dim: int, hidden: int, k: int, action_dim: int = 2, code_dim: int = 16):
        super().__init__()
        self.k = k
        self.action_mlp = mlp(k * action_dim, hidden, code_dim, layers=1)  # eq. 4
        self.predict = mlp(code_dim + feature_dim, hidden, feature_dim, layers=1)  # eq. 5
        self.target_mlp = mlp(feature_dim, hidden, feature_dim, layers=1)  # eq. 6

    def loss(self, agent, batch, ctx) -> torch.Tensor:
        m = batch["seq_mask"]  # rows that reach K steps ahead inside their episode
        if int(m.sum()) < 2:
            return ctx["feat"].sum() * 0.0
        rows = _rows(agent, int(m.sum()))  # actions and future_obs hold the masked rows, in order
        c = self.action_mlp(batch["actions"][rows].flatten(1))
        x_hat = self.predict(torch.cat([c, ctx["feat"][m][rows]], 1))
        x = self.target_mlp(self.future_latent(agent, batch, ctx, m, rows))
        return info_nce(F.normalize(x_hat, dim=-1) / 0.1, F.normalize(x, dim=-1))

    @torch.no_grad()
    def future_latent(self, agent, batch, ctx, m: torch.Tensor, rows: slice) -> torch.Tensor:
        """s_{t+K} from the target encoder for the masked rows (eq. 6's input)."""
        if agent.cfg.n_step == self.k and "next_feat_target" in ctx:
            return ctx["next_feat_target"][m][rows]  # next_obs is o_{t+K} at these rows
        return agent.encoder_target(_take(batch["future_obs"], rows))


class CURLContrast(nn.Module):
    """CURL: logits = q W k^T, q from the online encoder (anchor view), k from the momentum
    (target) encoder on an independent view."""

    def __init__(self, feature_dim: int, shift: float):
        super().__init__()
        self.W = nn.Parameter(torch.rand(feature_dim, feature_dim) * 0.01)
        self.shift = shift

    def loss(self, agent, batch, ctx) -> torch.Tensor:
        rows = _rows(agent, len(ctx["feat"]))
        q = ctx["feat"][rows]
        with torch.no_grad():
            k = agent.encoder_target(_take(batch["obs"], rows), shift=self.shift)
        return info_nce(q @ self.W, k)


class MaskedLatentReconstruction(nn.Module):
    """DMCL / MLR: over a sequence of T depth stacks, replace the latents of a random half of
    the steps by a learned mask token, add action and position embeddings, run one
    Transformer layer, and match each masked step's prediction to the EMA encoder's latent of
    that step (InfoNCE over all masked steps of the batch)."""

    def __init__(self, feature_dim: int, seq_len: int, mask_ratio: float = 0.5, action_dim: int = 2, heads: int = 2):
        super().__init__()
        self.seq_len, self.mask_ratio = seq_len, mask_ratio
        self.mask_token = nn.Parameter(torch.zeros(feature_dim))
        self.action_embed = nn.Linear(action_dim, feature_dim)
        self.pos_embed = nn.Parameter(torch.randn(seq_len, feature_dim) * 0.02)
        self.attention = nn.TransformerEncoderLayer(feature_dim, heads, dim_feedforward=2 * feature_dim,
                                                    dropout=0.0, batch_first=True)
        self.projector = nn.Linear(feature_dim, feature_dim)
        self.target_projector = nn.Linear(feature_dim, feature_dim)

    def loss(self, agent, batch, ctx) -> torch.Tensor:
        rows = _rows(agent, len(batch["actions"]))  # the first aux_rows sequences (all when 0)
        seq = _take(batch["sequence_obs"], rows)  # dict of (M, T, ...) tensors, the rows of batch["seq_mask"]
        actions = batch["actions"][rows]
        B, T = actions.shape[:2]
        if B < 2:
            return ctx["feat"].sum() * 0.0
        mask = torch.rand(B, T, device=actions.device) < self.mask_ratio
        mask[:, 0] |= ~mask.any(1)  # at least one masked step per sequence
        # Each step goes through one encoder only: the online one for the visible steps (a masked
        # step's latent is replaced by the token, so it is never used) and the target one for the
        # masked steps (the only keys). Half the stacks of encoding every step with both; the
        # encoders treat each stack on its own, so the loss and its gradients are the same.
        # (the boolean masks pick (sequence, step) pairs row-major, straight from the (M, T, ...)
        # tensors, which may be views of the replay's frame runs: one copy each)
        visible = (~mask).flatten().nonzero().squeeze(1)
        z_visible = agent.encoder(_take(seq, ~mask), shift=1.0)
        with torch.no_grad():
            target = agent.encoder_target(_take(seq, mask), shift=1.0)  # (masked steps, D), row-major
        z = z_visible.new_zeros(B * T, z_visible.shape[1]).index_copy(0, visible, z_visible)
        x = torch.where(mask[..., None], self.mask_token.expand(B, T, -1), z.view(B, T, -1))
        x = x + self.action_embed(actions) + self.pos_embed[:T]
        pred = self.projector(self.attention(x))[mask]
        keys = self.target_projector(target)
        return info_nce(F.normalize(pred, dim=-1) / 0.1, F.normalize(keys, dim=-1))


#: name (``SACConfig.aux``) -> builder ``(cfg, action_dim) -> module`` (``None``: off for this
#: config). A new auxiliary loss is a module with ``loss(agent, batch, ctx)`` plus an entry here;
#: the agent builds them in this order (which fixes the aux optimiser's parameter order).
AUX_LOSSES = {
    "scl": lambda cfg, action_dim: SpatialContrast(cfg.feature_dim, cfg.hidden_dim, cfg.shift),
    "tcl": lambda cfg, action_dim: (TemporalContrast(cfg.feature_dim, cfg.hidden_dim, cfg.k, action_dim)
                                    if cfg.k > 0 else None),  # K = 0 disables TCL (Table 3)
    "curl": lambda cfg, action_dim: CURLContrast(cfg.feature_dim, cfg.shift),
    "mlr": lambda cfg, action_dim: MaskedLatentReconstruction(cfg.feature_dim, cfg.seq_len, action_dim=action_dim),
}
