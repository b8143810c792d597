"""SEER's frozen encoder: stored latents, MLP-only updates, the switch inside training and its resume."""

import copy
import csv

import numpy as np
import pytest
import torch

from bevnav.errors import BevnavError
from bevnav.rl.replay import ReplayBuffer
from bevnav.rl.sac import SACAgent
from bevnav.runs import load_checkpoint, make_config, recipe_config
from bevnav.train import train
from tests.test_sac import fake_batch, small


def frozen_agent(method="bevnav", seed=0):
    torch.manual_seed(seed)
    agent = SACAgent(small(method))
    agent.freeze_encoder()
    return agent


def with_latents(agent, batch):
    """The batch as the replay gives it once frozen: each observation's latent, no cloud."""
    out = dict(batch)
    for key in ("obs", "next_obs"):
        with torch.no_grad():
            latent = agent.encoder(batch[key])
        out[key] = {"latent": latent, "goal": batch[key]["goal"], "prev_action": batch[key]["prev_action"]}
    return out


def test_freezing_makes_the_target_encoder_the_encoder_and_updates_leave_both_unchanged():
    agent = SACAgent(small("bevnav"))
    agent.update(fake_batch(agent.cfg, seed=1, horizon=agent.cfg.horizon), 0)  # the target drifts from the encoder
    agent.freeze_encoder()
    for a, b in zip(agent.encoder.parameters(), agent.encoder_target.parameters()):
        assert torch.equal(a, b)
    encoder = copy.deepcopy(agent.encoder.state_dict())
    critic = copy.deepcopy(agent.critic.state_dict())
    for step in range(4):
        agent.update(fake_batch(agent.cfg, seed=2 + step), step)
    for k, v in agent.encoder.state_dict().items():
        assert torch.equal(v, encoder[k]), k
    for k, v in agent.encoder_target.state_dict().items():
        assert torch.equal(v, encoder[k]), k
    assert any(not torch.equal(v, critic[k]) for k, v in agent.critic.state_dict().items())


@pytest.mark.parametrize("method", ["bevnav", "drq-b"])
def test_an_update_on_stored_latents_equals_one_that_encodes_the_clouds(method):
    a, b = frozen_agent(method), frozen_agent(method)
    batch = fake_batch(a.cfg, seed=4)
    torch.manual_seed(7)
    info_clouds = a.update(batch, 0)
    torch.manual_seed(7)
    info_latents = b.update(with_latents(b, batch), 0)
    assert info_clouds == pytest.approx(info_latents, rel=1e-5, abs=1e-6)
    assert set(info_clouds) == {"critic_loss", "q", "actor_loss", "alpha_loss", "entropy", "alpha"}  # no aux loss
    for (k, x), y in zip(a.critic.state_dict().items(), b.critic.state_dict().values()):
        torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-6, msg=k)
    for (k, x), y in zip(a.actor.state_dict().items(), b.actor.state_dict().values()):
        torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-6, msg=k)


def test_act_returns_the_latent_the_encoder_gives():
    agent = frozen_agent()
    obs = fake_batch(agent.cfg)["obs"]
    action, latent = agent.act(obs, deterministic=True, return_latent=True)
    torch.testing.assert_close(latent, agent.encoder(obs))
    torch.testing.assert_close(action, agent.act(obs, deterministic=True))


def test_replay_entries_added_later_are_gathered_saved_and_loaded(tmp_path):
    rng = np.random.default_rng(0)
    shapes = {"points": (4, 3), "goal": (2,)}
    buf = ReplayBuffer(40, 2, shapes, 2)
    for _ in range(5):
        buf.add({"points": rng.random((2, 4, 3)), "goal": rng.random((2, 2))}, rng.random((2, 2)),
                np.zeros(2), np.zeros(2, bool), np.zeros(2, bool), np.ones(2, bool))
    latent = buf.add_entry("latent", (3,))
    latent[buf.written_rows()] = rng.random((5, 2, 3))
    with pytest.raises(ValueError, match="'latent' exists"):
        buf.add_entry("latent", (3,))
    batch = buf.sample(6, rng=rng, entries=("latent", "goal"))
    assert set(batch["obs"]) == {"latent", "goal"} and batch["obs"]["latent"].shape == (6, 3)
    buf.save(tmp_path / "replay.npz")
    fresh = ReplayBuffer(40, 2, shapes, 2)
    fresh.load(tmp_path / "replay.npz")
    np.testing.assert_array_equal(fresh.obs["latent"], latent)
    rows, envs = np.array([0, 4]), np.array([1, 0])
    torch.testing.assert_close(fresh.gather(rows, envs)["latent"], torch.from_numpy(latent[rows, envs]))


def frozen_run(out, world, steps, freeze_at=60, **kw):
    kw = {"checkpoint_every": 10**9, "buffer_size": 2000, **kw}
    return make_config("drq-b", "cpu", world=str(world), steps=steps, warmup=40, num_envs=2, updates_per_step=0.5,
                       eval_every=10**9, max_steps=30, log_every=2, seed=5, freeze_encoder_at=freeze_at,
                       frozen_updates_per_step=2.0, frozen_batch_size=16, out=str(out),
                       sac_overrides={"hidden_dim": 32, "batch_size": 8}, **kw)


def test_training_freezes_the_encoder_at_its_step_and_then_updates_at_the_frozen_ratio(tmp_path, open_world, capsys):
    cfg = frozen_run(tmp_path / "run", open_world, steps=100)
    train(cfg, progress=False)
    assert "encoder frozen at step 60" in capsys.readouterr().out
    rows = {int(r["step"]): r for r in csv.DictReader(open(tmp_path / "run" / "losses.csv"))}
    updates = {s: int(r["updates"]) for s, r in rows.items()}
    assert updates[60] - updates[50] == 5  # 0.5 updates per env step before the freeze
    assert updates[70] - updates[60] == 20  # 2 per env step after it
    ckpt = load_checkpoint(tmp_path / "run" / "checkpoint.pt")["model"]
    for k, v in ckpt.items():  # frozen: the target encoder is the encoder
        if k.startswith("encoder_target."):
            assert torch.equal(v, ckpt["encoder." + k[len("encoder_target."):]]), k


def test_a_run_resumed_after_the_freeze_goes_on_from_its_stored_latents(tmp_path, open_world):
    full = frozen_run(tmp_path / "full", open_world, steps=90)
    train(full, progress=False)
    part = frozen_run(tmp_path / "part", open_world, steps=80, checkpoint_every=80)
    train(part, progress=False)
    part.steps = 90
    train(part, resume=True, progress=False)
    loss = lambda run: {r["step"]: r["critic_loss"] for r in csv.DictReader(open(tmp_path / run / "losses.csv"))}
    # the first losses after the resume come from the same agent and replay (latents included);
    # later ones differ, as for every resume: the envs start fresh episodes
    assert loss("full")["82"] == loss("part")["82"]


def test_a_run_resumed_before_the_freeze_freezes_at_its_step(tmp_path, open_world, capsys):
    part = frozen_run(tmp_path / "part", open_world, steps=40)
    train(part, progress=False)
    part.steps = 80
    train(part, resume=True, progress=False)
    assert "encoder frozen at step 60" in capsys.readouterr().out
    updates = {int(r["step"]): int(r["updates"]) for r in csv.DictReader(open(tmp_path / "part" / "losses.csv"))}
    assert updates[70] - updates[60] == 20


def test_freeze_before_the_warmup_ends_is_refused_in_one_line():
    with pytest.raises(BevnavError, match=r"freeze_encoder_at: must be 0 \(never\) or >= warmup \(1000\), got 500"):
        make_config("bevnav", "cpu", freeze_encoder_at=500)


def test_the_frozen_recipe_is_fast_until_it_freezes():
    fast, frozen = recipe_config("bevnav", "fast"), recipe_config("bevnav", "frozen")
    assert fast.freeze_encoder_at == 0 and frozen.freeze_encoder_at > frozen.warmup
    for name in ("num_envs", "updates_per_step"):
        assert getattr(frozen, name) == getattr(fast, name), name
    assert frozen.env == fast.env
    assert frozen.sac == fast.sac


@pytest.mark.parametrize("argv, expected", [
    ([], (20_000, 1.0, 128, 1_000_000)),  # the default recipe, long: frozen-memory keeping 1M latents
    (["--recipe", "frozen-memory"], (20_000, 1.0, 128, 0)),  # freezes as frozen does
    (["--recipe", "tuned"], (0, 1.0, 256, 0)),  # never frozen
    (["--recipe", "frozen"], (20_000, 1.0, 128, 0)),
    (["--recipe", "frozen", "--freeze-encoder-at", "0"], (0, 1.0, 128, 0)),  # flags win
    (["--freeze-encoder-at", "5000", "--frozen-updates-per-step", "2", "--frozen-batch-size", "64"],
     (5000, 2.0, 64, 1_000_000)),
])
def test_train_flags_and_recipe_set_the_freeze(argv, expected):
    import argparse

    from bevnav.commands.train import add_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    cfg = config_from_args(parser.parse_args(argv))
    got = (cfg.freeze_encoder_at, cfg.frozen_updates_per_step, cfg.frozen_batch_size, cfg.frozen_buffer_size)
    assert got == expected


def test_a_resized_replay_keeps_the_rows_in_order_without_the_dropped_entries_and_goes_on():
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(20, 2, {"points": (4, 3), "goal": (2,)}, 2)
    for t in range(13):  # 13 steps into a 10-row ring: it has wrapped
        buf.add({"points": rng.normal(size=(2, 4, 3)), "goal": np.full((2, 2), t)}, np.full((2, 2), t),
                np.full(2, t), np.zeros(2, bool), np.zeros(2, bool), np.array([True, t % 5 != 4]))
    big = buf.resized(60, drop=("points",))
    assert set(big.obs) == {"goal"} and big.rows == 30 and big.count == 10 and big.pos == 10
    assert big.reward[:10, 0].tolist() == list(range(3, 13))  # oldest first
    assert np.array_equal(big.episode[:10], buf.episode[(buf.pos + np.arange(10)) % 10])
    small_ = buf.resized(8)  # fewer rows: the newest
    assert small_.count == 4 and small_.pos == 0 and small_.reward[:, 1].tolist() == [9, 10, 11, 12]
    big.add({"goal": np.full((2, 2), 13)}, np.zeros((2, 2)), np.full(2, 13), np.zeros(2, bool), np.zeros(2, bool),
            np.ones(2, bool))
    assert big.reward[10].tolist() == [13, 13] and big.episode[10, 1] == buf._next_episode[1]
    # samples follow episodes across the copy: 3-step returns sum rewards of rows that follow each other
    batch = big.sample(64, rng=np.random.default_rng(1), n_step=3, gamma=0.5)
    t, m = batch["obs"]["goal"][:, 0].numpy(), np.round(np.log2(1 / batch["discount"].numpy())).astype(int)
    expected = [sum(0.5 ** j * (ti + j) for j in range(mi)) for ti, mi in zip(t, m)]
    assert batch["reward"].numpy() == pytest.approx(expected) and (m == 3).any()
    assert np.array_equal(batch["next_obs"]["goal"][:, 0].numpy(), t + m)  # o_{t+m}: the row m steps on


def test_once_frozen_the_replay_keeps_latents_only_and_a_resume_goes_on_from_them(tmp_path, open_world, capsys):
    full = frozen_run(tmp_path / "full", open_world, steps=90, frozen_buffer_size=4000)
    train(full, progress=False)
    assert "encoder frozen at step 60" in capsys.readouterr().out
    part = frozen_run(tmp_path / "part", open_world, steps=80, checkpoint_every=80, frozen_buffer_size=4000)
    train(part, progress=False)
    saved = ReplayBuffer.from_file(tmp_path / "part" / "replay.npz")
    assert "points" not in saved.obs and "latent" in saved.obs and saved.capacity == 4000 and saved.count == 40
    part.steps = 90
    train(part, resume=True, progress=False)
    loss = lambda run: {r["step"]: r["critic_loss"] for r in csv.DictReader(open(tmp_path / run / "losses.csv"))}
    assert loss("full")["82"] == loss("part")["82"]  # the same agent and the same (latent) replay


def test_a_larger_latent_replay_is_the_same_run_until_the_ring_fills(tmp_path, open_world):
    """``long`` is ``frozen-memory`` with ``frozen_buffer_size`` 1M: the same samples, so the same
    losses, until the replay of ``buffer_size`` rows would drop its first row; then they part."""
    for name, rows in (("ring", 0), ("kept", 4000)):
        train(frozen_run(tmp_path / name, open_world, steps=100, buffer_size=80, frozen_buffer_size=rows),
              progress=False)
    loss = lambda run: {int(r["step"]): r["critic_loss"] for r in csv.DictReader(open(tmp_path / run / "losses.csv"))}
    ring, kept = loss("ring"), loss("kept")
    assert [ring[s] for s in ring if s <= 80] == [kept[s] for s in ring if s <= 80]
    assert any(ring[s] != kept[s] for s in ring if s > 84)
