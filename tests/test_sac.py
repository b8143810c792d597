"""SAC + auxiliary losses: targets, gradient flow, loss behaviour, per-method smoke runs, resume."""

import copy
import json

import numpy as np
import pytest
import torch

from bevnav.rl.methods import METHODS, method_config
from bevnav.rl.sac import SACAgent, soft_update
from bevnav.train import train
from bevnav.runs import CheckpointError, load_checkpoint, load_policy, make_config, open_policy

B = 16


def fake_batch(cfg, seed=0, horizon=0):
    g = torch.Generator().manual_seed(seed)
    def obs():
        pts = torch.rand(B, 256, 3, generator=g) * torch.tensor([6.0, 8.0, 1.5]) + torch.tensor([0.5, -4.0, 0.1])
        o = {"points": pts, "goal": torch.rand(B, 2, generator=g) * 3, "prev_action": torch.rand(B, 2, generator=g)}
        if cfg.encoder == "depth":  # smooth images (planes), so random crops of one image look alike
            c = torch.rand(B, cfg.frame_stack, 3, 1, 1, generator=g)
            rows, cols = torch.linspace(0, 1, 60)[:, None], torch.linspace(0, 1, 80)[None]
            o["depth"] = 5 * (c[:, :, 0] + c[:, :, 1] * rows + c[:, :, 2] * cols) / 3
        return o
    b = {"obs": obs(), "next_obs": obs(), "action": torch.rand(B, 2, generator=g) * 2 - 1,
         "reward": torch.randn(B, generator=g), "terminated": torch.zeros(B), "truncated": torch.zeros(B)}
    if horizon > 0:
        b["seq_mask"] = torch.ones(B, dtype=torch.bool)
        b["actions"] = torch.rand(B, horizon, 2, generator=g) * 2 - 1
        b["future_obs"] = obs()
        seq = [obs() for _ in range(horizon)]
        b["sequence_obs"] = {k: torch.stack([s[k] for s in seq], 1) for k in seq[0]}
    return b


def small(method, **kw):
    return method_config(method, "cpu", hidden_dim=32, **kw)


def test_dmcl_crops_most_of_the_image_and_augments_the_critic_and_old_runs_keep_their_crop():
    from bevnav.rl.sac import LEGACY_DEPTH_CROP, SACConfig

    cfg = small("dmcl")
    assert cfg.augment_critic and cfg.depth_crop == (50, 67)  # 84 % of each side of 60 x 80
    agent = SACAgent(cfg)
    b = fake_batch(cfg)
    torch.manual_seed(0)
    a1 = agent.encoder(b["obs"], shift=cfg.shift)
    torch.manual_seed(1)
    assert not torch.allclose(a1, agent.encoder(b["obs"], shift=cfg.shift))  # the critic's view: a random crop
    assert torch.equal(agent.encoder(b["obs"]), agent.encoder(b["obs"]))  # acting: the centre crop
    old = {k: v for k, v in cfg.to_dict().items() if k != "depth_crop"}  # a config written before the field
    assert SACConfig.from_dict(old).depth_crop == LEGACY_DEPTH_CROP == (56, 56)
    assert SACConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize("method, shifted", [("sac-b", False), ("drq-b", True), ("curl-b", True), ("bevnav", True)])
def test_the_critic_trains_on_shifted_views_where_the_method_s_code_does(method, shifted, monkeypatch):
    # CURL's and DrQ's code crop the critic's o_t and the TD target's o_{t+1}; bevnav's critic
    # trains on SCL's shifted anchor view; plain SAC-B sees the clouds as they are
    cfg = small(method)
    agent = SACAgent(cfg)
    calls = []
    for name in ("encoder", "encoder_target"):
        module = getattr(agent, name)
        def record(obs, shift=0.0, _forward=module.forward, _name=name):
            calls.append((_name, shift))
            return _forward(obs, shift=shift)
        monkeypatch.setattr(module, "forward", record)
    agent.update_critic(fake_batch(cfg, horizon=cfg.horizon))
    critic_view = next(s for n, s in calls if n == "encoder")  # feat = encoder(o_t): the critic's input
    td_view = next(s for n, s in calls if n == "encoder_target")  # the TD target's o_{t+1}
    assert critic_view == (cfg.shift if shifted else 0.0)
    assert td_view == (cfg.shift if method in ("drq-b", "curl-b") else 0.0)  # bevnav's target is unshifted


def test_truncation_bootstraps_and_termination_does_not():
    cfg = small("sac-b")
    agent = SACAgent(cfg)
    b = fake_batch(cfg)
    torch.manual_seed(0)
    y_boot = agent.td_target(b)
    b_term = dict(b, terminated=torch.ones(B))
    b_trunc = dict(b, truncated=torch.ones(B))
    torch.manual_seed(0)
    assert torch.allclose(agent.td_target(b_term), b["reward"])  # no bootstrap at termination
    torch.manual_seed(0)
    assert torch.allclose(agent.td_target(b_trunc), y_boot)  # a timeout still bootstraps
    assert not torch.allclose(y_boot, b["reward"])


def test_n_step_target_bootstraps_with_the_batch_discount():
    cfg = small("sac-b")
    agent = SACAgent(cfg)
    b = fake_batch(cfg)
    torch.manual_seed(0)
    v = (agent.td_target(b) - b["reward"]) / cfg.gamma  # the bootstrap value, one-step
    discount = torch.full((B,), cfg.gamma ** 3)
    torch.manual_seed(0)
    assert torch.allclose(agent.td_target(dict(b, discount=discount)), b["reward"] + discount * v, atol=1e-5)


def test_targets_move_by_tau():
    cfg = small("sac-b")
    agent = SACAgent(cfg)
    with torch.no_grad():
        for p in agent.critic.parameters():
            p.add_(1.0)
    before = [p.clone() for p in agent.critic_target.parameters()]
    soft_update(agent.critic_target, agent.critic, cfg.tau)
    for b0, t, o in zip(before, agent.critic_target.parameters(), agent.critic.parameters()):
        assert torch.allclose(t, (1 - cfg.tau) * b0 + cfg.tau * o, atol=1e-6)


def test_update_moves_the_target_encoder_by_encoder_tau_every_target_period():
    cfg = small("sac-b")
    agent = SACAgent(cfg)
    b = fake_batch(cfg)
    tgt0 = [p.clone() for p in agent.encoder_target.parameters()]
    agent.update(b, step=1)  # odd step: no target update
    assert all(torch.equal(a, p) for a, p in zip(tgt0, agent.encoder_target.parameters()))
    agent.update(b, step=2)
    online = list(agent.encoder.parameters())
    moved = [torch.allclose(t, (1 - cfg.encoder_tau) * a + cfg.encoder_tau * o, atol=1e-6)
             for a, t, o in zip(tgt0, agent.encoder_target.parameters(), online)]
    assert all(moved)


def test_actor_loss_leaves_the_encoder_unchanged():
    cfg = small("bevnav")
    agent = SACAgent(cfg)
    b = fake_batch(cfg, horizon=3)
    enc = copy.deepcopy(agent.encoder.state_dict())
    actor0 = copy.deepcopy(agent.actor.state_dict())
    feat = agent.encoder(b["obs"]).detach()
    from bevnav.rl.networks import state_vector
    agent.update_actor(feat, state_vector(b["obs"]))
    for k, v in agent.encoder.state_dict().items():
        assert torch.equal(v, enc[k])
    assert all(p.grad is None or torch.all(p.grad == 0) for p in agent.encoder.parameters())
    assert any(not torch.equal(v, actor0[k]) for k, v in agent.actor.state_dict().items())


@pytest.mark.parametrize("method, loss", [("bevnav", "scl_loss"), ("bevnav", "tcl_loss"), ("curl-b", "curl_loss"),
                                          ("dmcl", "mlr_loss")])
def test_each_auxiliary_loss_falls_when_overfitting_one_batch(method, loss):
    torch.manual_seed(0)
    cfg = small(method, seq_len=4) if method == "dmcl" else small(method)
    agent = SACAgent(cfg)
    b = fake_batch(cfg, horizon=cfg.horizon)
    if method == "dmcl":  # a coherent sequence: masked steps are predictable from their context
        b["sequence_obs"] = {k: v[:, :1].expand_as(v).clone() for k, v in b["sequence_obs"].items()}
    n, fall = (80, 0.85) if method == "dmcl" else (40, 0.7)  # MLR predicts through attention: slower
    first = [agent.update(b, i)[loss] for i in range(3)]
    last = [agent.update(b, i)[loss] for i in range(3, n)][-3:]
    assert np.mean(last) < fall * np.mean(first), (first, last)


@pytest.mark.parametrize("method", sorted(METHODS))
def test_smoke_run_per_method_writes_a_checkpoint(method, tmp_path, open_world):
    cfg = make_config(method, "cpu", world=str(open_world), steps=120, warmup=40, num_envs=2, updates_per_step=0.25,
                      eval_every=10**9, checkpoint_every=10**9, buffer_size=2000, out=str(tmp_path / method),
                      max_steps=30, sac_overrides={"hidden_dim": 32, "batch_size": 8, "seq_len": 4})
    train(cfg, progress=False)
    ckpt = load_checkpoint(tmp_path / method / "checkpoint.pt")
    assert ckpt["step"] == 120 and ckpt["updates"] > 0
    agent, _ = load_policy(tmp_path / method / "policy.pt")
    assert agent.cfg.method == method
    assert (tmp_path / method / "config.toml").exists() and (tmp_path / method / "train.csv").exists()


def test_a_new_run_into_a_trained_run_directory_is_refused_and_overwrites_nothing(tmp_path, open_world, capsys):
    from bevnav.cli import main
    from bevnav.errors import BevnavError

    out = tmp_path / "run"
    cfg = make_config("sac-b", "cpu", world=str(open_world), steps=60, warmup=40, num_envs=2, updates_per_step=0.25,
                      eval_every=10**9, checkpoint_every=10**9, buffer_size=2000, out=str(out), max_steps=30,
                      sac_overrides={"hidden_dim": 32, "batch_size": 8})
    train(cfg, progress=False)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != ".lock"}
    with pytest.raises(BevnavError, match=r"already holds a sac-b run \(done at step 60\); continue it with --resume"):
        train(cfg, progress=False)
    assert main(["train", "--method", "bevnav", "--out", str(out), "--steps", "10"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file() and p.name != ".lock"} == before
    train(cfg, progress=False, overwrite=True)  # what bevnav reproduce does for a run that lost its checkpoint
    assert load_checkpoint(out / "checkpoint.pt")["step"] == 60


@pytest.mark.parametrize("keep", [True, False])
def test_every_evaluation_keeps_its_policy_unless_told_not_to(keep, tmp_path, open_world):
    out = tmp_path / "run"
    cfg = make_config("sac-b", "cpu", world=str(open_world), steps=120, warmup=40, num_envs=2, updates_per_step=0.25,
                      eval_every=40, eval_episodes=2, checkpoint_every=10**9, buffer_size=2000, out=str(out),
                      max_steps=30, keep_policies=keep, sac_overrides={"hidden_dim": 32, "batch_size": 8})
    train(cfg, progress=False)
    kept = sorted(p.name for p in (out / "policies").glob("*.pt")) if (out / "policies").exists() else []
    if not keep:
        assert kept == []
        return
    assert kept == ["step_0000040.pt", "step_0000080.pt", "step_0000120.pt"]
    agent, _ = load_policy(out / "policies" / "step_0000080.pt")
    assert agent.step == 80
    final, _ = load_policy(out / "policy.pt")  # the last kept policy is the final one
    last, _ = load_policy(out / "policies" / "step_0000120.pt")
    for (k, a), b in zip(final.actor.state_dict().items(), last.actor.state_dict().values()):
        assert torch.equal(a, b), k


def test_resume_gives_the_same_next_losses_as_an_uninterrupted_run(tmp_path, open_world):
    common = dict(world=str(open_world), warmup=40, num_envs=2, updates_per_step=0.5, eval_every=10**9,
                  checkpoint_every=100, buffer_size=2000, max_steps=30, log_every=2, seed=3,
                  sac_overrides={"hidden_dim": 32, "batch_size": 8})
    full = make_config("bevnav", "cpu", steps=140, out=str(tmp_path / "full"), **common)
    train(full, progress=False)
    part = make_config("bevnav", "cpu", steps=100, out=str(tmp_path / "part"), **common)
    train(part, progress=False)
    with open(tmp_path / "part" / "losses.csv", "a") as f:  # logged after the checkpoint, then killed
        f.write("104,50,1.0,,,,,,,,,,,\n")
    part.steps = 140
    train(part, resume=True, progress=False)
    import csv
    steps = [r["step"] for r in csv.DictReader(open(tmp_path / "part" / "losses.csv"))]
    assert len(steps) == len(set(steps)), steps  # no row logged twice across the resume
    rows_full = {r["step"]: r for r in csv.DictReader(open(tmp_path / "full" / "losses.csv"))}
    rows_part = {r["step"]: r for r in csv.DictReader(open(tmp_path / "part" / "losses.csv"))}
    # the first logged losses after the resume point come from identical state
    assert rows_full["102"]["critic_loss"] == rows_part["102"]["critic_loss"]
    assert rows_full["102"]["scl_loss"] == rows_part["102"]["scl_loss"]
    # each start logs the machine its rates come from: the first at step 0, the resume at 100
    starts = list(csv.DictReader(open(tmp_path / "part" / "machines.csv")))
    assert [r["step"] for r in starts] == ["0", "100"]
    assert all(r["cpu"] and r["cpu_capability"] and int(r["cpus"]) >= 1 for r in starts)
    assert all(r["code"].startswith("bevnav ") for r in starts)  # which code trained each part


def test_resume_without_the_replay_buffer_refills_it_before_updating(tmp_path, open_world, capsys):
    import csv

    cfg = make_config("sac-b", "cpu", world=str(open_world), steps=80, warmup=40, num_envs=2, updates_per_step=0.5,
                      eval_every=10**9, checkpoint_every=10**9, buffer_size=2000, max_steps=30, log_every=10,
                      out=str(tmp_path / "run"), sac_overrides={"hidden_dim": 32, "batch_size": 8})
    train(cfg, progress=False)
    (tmp_path / "run" / "replay.npz").unlink()  # the checkpoint travelled without it
    cfg.steps = 160
    train(cfg, resume=True, progress=False)
    assert "no replay.npz; refilling the replay with 40 env steps" in capsys.readouterr().out
    updates = {int(r["step"]): int(r["updates"]) for r in csv.DictReader(open(tmp_path / "run" / "losses.csv"))}
    assert updates[120] == updates[80] > 0  # no update while the 40 refill steps run
    assert updates[160] > updates[120]


def test_corrupt_or_foreign_checkpoint_gives_a_clear_error(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(bad)
    torch.save({"hello": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a bevnav checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


@pytest.mark.parametrize("k", [0, 1, 2])
def test_bevnav_trains_with_each_of_table3s_horizons(k, tmp_path, open_world):
    """Table 3's K = 0 (no TCL), 1 and 2 (K = 3 is the default, in the smoke run above): K = 1
    once sampled no sequences (the replay took horizon 1 for "none") and TCL failed on seq_mask."""
    import csv

    cfg = make_config("bevnav", "cpu", world=str(open_world), steps=160, warmup=40, num_envs=2, updates_per_step=0.25,
                      eval_every=10**9, checkpoint_every=10**9, buffer_size=2000, out=str(tmp_path / "run"),
                      max_steps=30, log_every=40, sac_overrides={"hidden_dim": 32, "batch_size": 8, "k": k})
    assert cfg.sac.horizon == k
    train(cfg, progress=False)
    with open(tmp_path / "run" / "losses.csv") as f:
        tcl = [r["tcl_loss"] for r in csv.DictReader(f) if int(r["updates"]) > 0]
    assert tcl and all((v == "") == (k == 0) for v in tcl)
    assert k == 0 or all(np.isfinite(float(v)) for v in tcl)


def encoder_rows_of_one_update(cfg):
    """The rows of each online / target encoder pass in one update of a fresh agent, and its info."""
    agent = SACAgent(cfg)
    seen = {"online": [], "target": []}
    agent.encoder.register_forward_hook(lambda m, a, out: seen["online"].append(len(out)))
    agent.encoder_target.register_forward_hook(lambda m, a, out: seen["target"].append(len(out)))
    return seen, agent.update(fake_batch(cfg, horizon=cfg.horizon), 1)


@pytest.mark.parametrize("aux_rows, expected", [(0, B), (6, 6)])
def test_aux_rows_limits_the_rows_of_the_auxiliary_encoder_passes(aux_rows, expected):
    cfg = small("bevnav", aux_rows=aux_rows)
    seen, _ = encoder_rows_of_one_update(cfg)
    # online: the critic's view (all B rows), then SCL's second view; target: TD target, then TCL's s_{t+K}
    assert seen["online"] == [B, expected] and seen["target"] == [B, expected]


@pytest.mark.parametrize("aux_rows, sequences", [(0, B), (5, 5)])
def test_aux_rows_limits_the_sequences_of_dmcls_masked_reconstruction(aux_rows, sequences):
    cfg = small("dmcl", aux_rows=aux_rows, seq_len=3)
    seen, info = encoder_rows_of_one_update(cfg)
    # the critic's view and the TD target (B rows each), then MLR's T steps of each sequence:
    # the visible ones through the online encoder, the masked ones through the target encoder
    assert seen["online"][0] == seen["target"][0] == B
    assert seen["online"][1] + seen["target"][1] == sequences * 3 and seen["target"][1] >= sequences
    assert np.isfinite(info["mlr_loss"])


def test_mlr_encoding_each_step_once_gives_the_loss_and_gradients_of_encoding_every_step_twice(monkeypatch):
    """MLR sends the visible steps through the online encoder and the masked ones through the
    target encoder only; the reference (the code before) encodes every step with both."""
    import torch.nn.functional as F

    from bevnav.perception.depth import center_crop
    from bevnav.rl import networks
    from bevnav.rl.aux_losses import info_nce

    # centred crops, so that the two computations see the same pixels (the mask is their only randomness)
    monkeypatch.setattr(networks, "random_crop", lambda images, size, generator=None: center_crop(images, size))
    cfg = small("dmcl", seq_len=4)
    agent = SACAgent(cfg)
    mlr = agent.aux["mlr"]
    b = fake_batch(cfg, horizon=cfg.horizon)

    def reference():
        actions = b["actions"]
        Bs, T = actions.shape[:2]
        mask = torch.rand(Bs, T) < mlr.mask_ratio
        mask[:, 0] |= ~mask.any(1)
        stacks = {k: v.flatten(0, 1) for k, v in b["sequence_obs"].items()}
        z = agent.encoder(stacks, shift=1.0).view(Bs, T, -1)
        with torch.no_grad():
            target = agent.encoder_target(stacks, shift=1.0).view(Bs, T, -1)
        x = torch.where(mask[..., None], mlr.mask_token.expand_as(z), z) + mlr.action_embed(actions) + mlr.pos_embed[:T]
        pred = mlr.projector(mlr.attention(x))[mask]
        keys = mlr.target_projector(target)[mask]
        return info_nce(F.normalize(pred, dim=-1) / 0.1, F.normalize(keys, dim=-1))

    params = list(agent.encoder.parameters()) + list(mlr.parameters())
    results = []
    for compute in (lambda: mlr.loss(agent, b, {"feat": torch.zeros(B, 1)}), reference):
        torch.manual_seed(3)
        loss = compute()
        grads = torch.autograd.grad(loss, params, allow_unused=True)
        results.append((loss, [torch.zeros_like(p) if g is None else g for p, g in zip(params, grads)]))
    (loss, grads), (loss_ref, grads_ref) = results
    assert torch.allclose(loss, loss_ref, atol=1e-6)
    assert any(g.abs().sum() > 0 for g in grads)
    for g, g_ref in zip(grads, grads_ref):
        assert torch.allclose(g, g_ref, rtol=1e-4, atol=1e-7)


def test_tcl_with_n_step_equal_to_k_reuses_the_td_targets_latent_and_gives_the_same_loss():
    cfg = small("bevnav", n_step=3)
    assert cfg.k == 3
    agent = SACAgent(cfg)
    b = fake_batch(cfg, horizon=cfg.horizon)
    b["seq_mask"][:4] = False  # rows that do not reach K steps ahead have no future_obs
    m = b["seq_mask"]
    b["future_obs"] = {k: v[m] for k, v in b["next_obs"].items()}  # as the replay gives them (test_replay)
    tcl = agent.aux["tcl"]
    ctx = {"feat": agent.encoder(b["obs"])}
    agent.td_target(b, ctx)
    assert torch.allclose(tcl.loss(agent, b, ctx), tcl.loss(agent, b, {"feat": ctx["feat"]}))
    seen = []
    agent.encoder_target.register_forward_hook(lambda mod, a, out: seen.append(len(out)))
    agent.update(b, 1)
    assert seen == [B]  # one target-encoder pass: the TD target's


def test_a_new_auxiliary_loss_plugs_in_through_the_registry(monkeypatch):
    from torch import nn

    from bevnav.rl import aux_losses
    from bevnav.runlog import loss_fields

    class LatentNorm(nn.Module):  # a toy loss: keep the latents small
        def __init__(self):
            super().__init__()
            self.scale = nn.Parameter(torch.ones(()))

        def loss(self, agent, batch, ctx):
            return (self.scale * ctx["feat"]).pow(2).mean()

    monkeypatch.setitem(aux_losses.AUX_LOSSES, "norm", lambda cfg, action_dim: LatentNorm())
    cfg = small("sac-b", aux=("norm",))
    agent = SACAgent(cfg)
    scale = agent.aux["norm"].scale.item()
    info = agent.update(fake_batch(cfg), 1)
    assert info["norm_loss"] > 0 and agent.aux["norm"].scale.item() != scale  # its own optimiser steps
    assert "norm_loss" in loss_fields()
    with pytest.raises(ValueError, match="unknown auxiliary loss 'nope'"):
        small("sac-b", aux=("nope",))


def test_resume_refuses_options_it_would_not_apply_in_one_line(tmp_path, capsys):
    from bevnav.cli import main

    assert main(["train", "--resume", str(tmp_path / "run"), "--lr-decay-every", "5000", "--seed", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seed, --lr-decay-every cannot change a run" in err[0], err
    assert main(["train", "--resume", str(tmp_path / "run"), "--recipe", "paper"]) == 2
    assert "--recipe cannot change a run" in capsys.readouterr().err


def test_train_refuses_counts_out_of_range_in_one_line_before_making_a_run_directory(tmp_path, capsys):
    from bevnav.cli import main

    for argv, msg in ((["--steps", "-5"], "--steps: must be >= 1, got -5"),
                      (["--num-envs", "0"], "--num-envs: must be >= 1, got 0"),
                      (["--warmup", "-1"], "--warmup: must be >= 0, got -1"),
                      (["--max-steps", "0"], "--max-steps: must be >= 1, got 0"),
                      (["--max-episode-steps", "0"], "--max-steps: must be >= 1, got 0"),  # its older spelling
                      (["--cloud-history", "2", "--history-stride", "0"], "--history-stride: must be >= 1, got 0")):
        assert main(["train", "--out", str(tmp_path / "run"), *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"bevnav train: error: {msg}"]
    assert not (tmp_path / "run").exists()
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "config.toml").write_text(f'out = "{tmp_path / "old"}"\n')  # a run's saved config
    assert main(["train", "--resume", str(tmp_path / "old"), "--steps", "0"]) == 2
    assert "--steps: must be >= 1, got 0" in capsys.readouterr().err


@pytest.mark.parametrize("argv, expected", [
    ([], (0.5, 10.0, "flatten")),  # the default recipe is the one that learns here
    (["--recipe", "paper"], (1.0, 1.0, "max")),  # eq. 1 and eq. 2 as printed
    (["--recipe", "paper", "--pool", "flatten", "--progress-weight", "3"], (1.0, 3.0, "flatten")),  # flags win
])
def test_train_recipe_sets_the_reward_weights_and_pooling_that_flags_do_not(argv, expected):
    import argparse

    from bevnav.commands.train import add_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    cfg = config_from_args(parser.parse_args(["--method", "curl-b", *argv]))
    assert (cfg.env.velocity_weight, cfg.env.progress_weight, cfg.sac.pool) == expected
    assert cfg.sac.aux == ("curl",)  # the method's own settings untouched


@pytest.mark.parametrize("argv, expected", [
    ([], (8, 0.25, 3)),  # the default, long (frozen-memory's): fast's envs and ratio until the freeze
    (["--recipe", "tuned"], (4, 0.5, 1)),  # the long runs' 4 envs, 0.5 updates per env step, 1-step returns
    (["--recipe", "fast"], (8, 0.25, 3)),
    (["--recipe", "fast", "--num-envs", "16", "--n-step", "1"], (16, 0.25, 1)),  # flags win
])
def test_train_recipe_sets_envs_update_ratio_and_n_step_that_flags_do_not(argv, expected):
    import argparse

    from bevnav.commands.train import add_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    cfg = config_from_args(parser.parse_args(argv))
    assert (cfg.num_envs, cfg.updates_per_step, cfg.sac.n_step) == expected


def test_train_help_gives_each_recipe_the_value_it_sets():
    from bevnav.commands.train import recipe_defaults
    from bevnav.runs import DEFAULT_RECIPE, RECIPE_FIELDS, RECIPE_SUMMARY, RECIPES, config_field, recipe_config

    assert set(RECIPE_SUMMARY) == set(RECIPES)  # a recipe added without its phrase fails here
    texts = recipe_defaults()
    for name in RECIPE_FIELDS:
        first, *rest = texts[name].split("; ")
        said = {r: first.removeprefix("from --recipe: ") for r in RECIPES}  # the default recipe's, unless named
        for part in rest:
            recipes, value = part.rsplit(" ", 1)
            said.update({r: value for r in recipes.split(", ")})
        for recipe in RECIPES:
            assert said[recipe] == str(config_field(recipe_config(recipe=recipe), name)), (name, recipe)
        assert said[DEFAULT_RECIPE] == first.removeprefix("from --recipe: ")  # never listed as differing


def test_the_sensor_is_part_of_a_run_and_its_evaluations(tmp_path, open_world):
    from bevnav.errors import BevnavError
    from bevnav.evaluate import evaluate_policy

    out = tmp_path / "lidar"
    cfg = make_config("sac-b", "cpu", world=str(open_world), steps=80, warmup=40, num_envs=2, updates_per_step=0.25,
                      eval_every=10**9, checkpoint_every=10**9, buffer_size=2000, out=str(out), max_steps=30,
                      sensor="vlp16", sac_overrides={"hidden_dim": 32, "batch_size": 8})
    train(cfg, progress=False)
    with np.load(out / "replay.npz") as z:  # what the agent saw: the lidar's 180 deg, not the camera's 85
        pts = z["obs/points"].astype(np.float32).reshape(-1, 3)
    pts = pts[np.abs(pts).sum(1) > 0]
    assert np.degrees(np.abs(np.arctan2(pts[:, 1], pts[:, 0]))).max() > 60.0
    policy = open_policy(out / "policy.pt")
    report, _ = evaluate_policy(policy, policy.env.for_evaluation(max_steps=20), episodes=2, num_envs=2)
    assert load_policy(out / "policy.pt")[1].env.sensor == "vlp16" and report["sensor"] == "vlp16"
    with pytest.raises(BevnavError, match="unknown sensor 'kinect'"):
        make_config("sac-b", "cpu", sensor="kinect")


def test_interrupt_after_sends_sigint_at_the_limit_and_never_without_one():
    import time

    from bevnav.deadline import interrupt_after

    with interrupt_after(0.2 / 3600) as deadline:
        with pytest.raises(KeyboardInterrupt):
            time.sleep(5)
    assert deadline.expired
    with interrupt_after(None) as deadline:
        time.sleep(0.3)
    assert not deadline.expired


def test_train_time_limit_checkpoints_exits_124_and_resumes(tmp_path, open_world, capsys):
    import torch

    from bevnav.cli import main

    run = tmp_path / "run"
    argv = ["train", "--method", "sac-b", "--world", str(open_world), "--steps", "100000", "--warmup", "40",
            "--num-envs", "2", "--buffer-size", "2000", "--max-episode-steps", "30", "--eval-every", "1000000000",
            "--checkpoint-every", "1000000000", "--threads", "1", "--no-progress", "--out", str(run)]
    assert main([*argv, "--time-limit", str(10 / 3600)]) == 124  # room for setting up on a busy machine
    out = capsys.readouterr().out
    assert "bevnav train: time limit of 0.00277778 h reached" in out and "interrupted at step" in out
    step = torch.load(run / "checkpoint.pt", weights_only=True)["step"]
    assert 0 < step < 100_000 and not (run / "done.json").exists()
    assert main(["train", "--resume", str(run), "--steps", str(step + 20), "--no-progress", "--time-limit", "1"]) == 0
    assert json.loads((run / "done.json").read_text())["step"] >= step + 20
    assert main([*argv, "--time-limit", "-1"]) == 2
    assert "--time-limit: must be > 0 hours, got -1" in capsys.readouterr().err


def test_bev_blocks_ends_the_encoder_on_finer_cells_and_the_policy_keeps_them(tmp_path):
    from bevnav.runs import export_policy

    cfg = make_config("sac-b", sac_overrides={"pool": "flatten", "bev_blocks": 3}, out=str(tmp_path / "run"))
    agent = SACAgent(cfg.sac)
    default = SACAgent(method_config("sac-b", pool="flatten"))
    assert default.encoder.trunk.bev_shape == (8, 16)  # the cpu preset's four blocks: 1.2 m cells
    assert agent.encoder.trunk.bev_shape == (16, 32)  # three: 0.6 m cells, four times the flattened latent
    assert agent.encoder.trunk.out_dim == 4 * default.encoder.trunk.out_dim
    export_policy(tmp_path / "policy.pt", agent, cfg, step=1)
    loaded, loaded_cfg = load_policy(tmp_path / "policy.pt")
    assert loaded_cfg.sac.bev_blocks == 3 and loaded.encoder.trunk.bev_shape == (16, 32)
    clouds = torch.rand(2, 256, 3) * torch.tensor([9.0, 18.0, 1.5]) - torch.tensor([0.0, 9.0, 0.0])
    with torch.no_grad():
        assert torch.equal(loaded.encoder.trunk(clouds), agent.encoder.trunk(clouds))
    with pytest.raises(ValueError, match="bev_blocks: the cpu preset has 1 to 4 sparse blocks, got 5"):
        method_config("sac-b", bev_blocks=5)
