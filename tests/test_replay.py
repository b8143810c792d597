"""Replay buffer: sequences never cross an episode end; frame stacks; save/load."""

import numpy as np
import pytest
import torch

from bevnav.rl.replay import ReplayBuffer


def fill(buf, episode_lengths_per_env, steps):
    """Simulate next_step autoreset streams; obs['x'] = (episode id, index in episode)."""
    E = buf.num_envs
    ep = np.arange(E)
    idx = np.zeros(E, int)
    next_ep = E
    resetting = np.zeros(E, bool)
    lengths = [list(l) for l in episode_lengths_per_env]
    for _ in range(steps):
        obs = {"x": np.stack([ep, idx], 1).astype(np.float32), "depth": np.stack([ep * 100 + idx] * 1, 1)[:, :, None]
               .astype(np.float32)}
        term = np.zeros(E, bool)
        for e in range(E):
            if not resetting[e] and idx[e] + 1 >= lengths[e][0]:
                term[e] = True
        buf.add(obs, np.stack([ep, idx], 1).astype(np.float32), idx.astype(np.float32), term & (ep % 2 == 0),
                term & (ep % 2 == 1), ~resetting)
        for e in range(E):
            if resetting[e]:
                ep[e], idx[e] = next_ep, 0
                next_ep += 1
                lengths[e] = lengths[e][1:] + lengths[e][:1]
            else:
                idx[e] += 1
        resetting = term


@pytest.mark.parametrize("capacity", [10_000, 90])  # 90: the ring wraps around
def test_no_sample_crosses_an_episode_end(capacity):
    buf = ReplayBuffer(capacity, 3, {"x": (2,), "depth": (1, 1)}, 2)
    fill(buf, [[3, 7, 2], [5, 1, 9], [4, 4, 6]], 200)
    rng = np.random.default_rng(0)
    for K in (0, 1, 3):
        b = buf.sample(256, K, rng)
        o, n = b["obs"]["x"], b["next_obs"]["x"]
        assert torch.all(o[:, 0] == n[:, 0]) and torch.all(n[:, 1] == o[:, 1] + 1)  # same episode, next index
        np.testing.assert_array_equal(b["action"].numpy(), o.numpy())  # the action stored with o_t
        assert ("seq_mask" in b) == (K > 0)
        if K > 0:
            m = b["seq_mask"]
            f, om = b["future_obs"]["x"], o[m]
            assert bool(m.all()) if K == 1 else 0 < int(m.sum()) < 256  # a transition always reaches 1 step on
            assert torch.all(f[:, 0] == om[:, 0]) and torch.all(f[:, 1] == om[:, 1] + K)
            assert torch.all(b["actions"][:, :, 1] == om[:, 1:2] + torch.arange(K))
    # terminal rows are sampled as transitions (their next row is the final obs)
    b = buf.sample(2000, 0, rng)
    assert b["terminated"].sum() > 0 and b["truncated"].sum() > 0


def test_sequences_never_reach_past_the_episode_but_every_transition_is_sampled():
    buf = ReplayBuffer(1000, 2, {"x": (2,), "depth": (1, 1)}, 2)
    fill(buf, [[2, 6], [2, 2]], 100)
    b = buf.sample(400, 5, np.random.default_rng(1))
    # a 6-transition episode has rows 0..6: only starts 0 and 1 reach 5 steps ahead; 2-step episodes never
    assert set(b["obs"]["x"][b["seq_mask"], 1].tolist()) == {0.0, 1.0}
    # ...while the SAC transitions include the last (terminal) ones of every episode
    assert b["terminated"].sum() + b["truncated"].sum() > 0
    assert set(b["obs"]["x"][:, 1].tolist()) == {0.0, 1.0, 2.0, 3.0, 4.0, 5.0}


def test_frame_stack_repeats_the_first_frame_of_an_episode():
    buf = ReplayBuffer(1000, 1, {"x": (2,), "depth": (1, 1)}, 2)
    fill(buf, [[5]], 40)
    b = buf.sample(300, 0, np.random.default_rng(2), frame_stack={"depth": 3})
    d, x = b["obs"]["depth"][:, :, 0, 0], b["obs"]["x"]
    idx = x[:, 1]
    expect_prev = torch.clamp(idx - 1, min=0)
    assert torch.all(d[:, 2] - d[:, 1] == idx - expect_prev)  # consecutive frames or a repeat at the start
    assert torch.all(d[:, 2] == x[:, 0] * 100 + idx)


@pytest.mark.parametrize("capacity", [10_000, 90])  # 90: the ring wraps around
def test_sequence_frame_stacks_are_each_steps_own_stack(capacity):
    """MLR's o_t .. o_{t+K-1}, frame-stacked (taken as windows of one gathered run of frames):
    step k's stack ends at row t + k and repeats the episode's first frame held before its start."""
    buf = ReplayBuffer(capacity, 3, {"x": (2,), "depth": (1, 1)}, 2, {"depth": np.float32})  # ids > float16's 2048
    fill(buf, [[3, 7, 12], [9, 1, 5], [4, 10, 6]], 200)
    K, n = 4, 3
    b = buf.sample(256, K, np.random.default_rng(3), frame_stack={"depth": n}, sequence=True)
    x0 = b["obs"]["x"][b["seq_mask"]]  # (M, 2): episode, index of o_t
    seq = b["sequence_obs"]
    assert seq["depth"].shape == (len(x0), K, n, 1, 1) and seq["x"].shape == (len(x0), K, 2)
    steps, frames = torch.arange(K)[None, :, None], torch.arange(n)[None, None, :]
    stored = buf.obs["x"][:buf.count].reshape(-1, 2)  # the first index of each episode still held
    first = {ep: stored[stored[:, 0] == ep, 1].min() for ep in np.unique(stored[:, 0])}
    start = torch.tensor([first[ep] for ep in x0[:, 0].tolist()])
    index = torch.maximum(x0[:, 1, None, None] + steps - (n - 1) + frames, start[:, None, None])  # (M, K, n)
    torch.testing.assert_close(seq["depth"][..., 0, 0], x0[:, 0, None, None] * 100 + index, rtol=0, atol=0)
    torch.testing.assert_close(seq["x"][..., 1], x0[:, 1, None] + torch.arange(K), rtol=0, atol=0)
    assert (x0[:, 1] - start < n - 1).any() and (x0[:, 1] - start >= n - 1).any()  # near and away from a start
    torch.testing.assert_close(seq["depth"][:, 0], b["obs"]["depth"][b["seq_mask"]], rtol=0, atol=0)


def test_save_and_load_round_trip(tmp_path):
    buf = ReplayBuffer(500, 2, {"x": (2,), "depth": (1, 1)}, 2)
    fill(buf, [[4, 3], [6, 2]], 120)
    buf.save(tmp_path / "r.npz")
    other = ReplayBuffer(500, 2, {"x": (2,), "depth": (1, 1)}, 2)
    other.load(tmp_path / "r.npz")
    a = buf.sample(50, 2, np.random.default_rng(3))
    b = other.sample(50, 2, np.random.default_rng(3))
    for k in ("action", "reward", "terminated"):
        assert torch.equal(a[k], b[k])
    assert other.obs["depth"].dtype == np.float16 and len(other) == len(buf)


@pytest.mark.parametrize("capacity", [10_000, 90])  # 90: the ring wraps around
def test_n_step_returns_sum_discounted_rewards_and_stop_at_the_episode_end(capacity):
    # rewards are the step index in the episode; even episodes terminate, odd ones truncate
    buf = ReplayBuffer(capacity, 3, {"x": (2,)}, 2)
    fill(buf, [[3, 7, 2], [5, 1, 9], [4, 4, 6]], 200)
    rows, trans = buf.episode[:buf.count], buf.is_transition[:buf.count]
    first = buf.obs["x"][:buf.count, :, 1] == 0
    # episodes stored whole: their first and their final (reset-only) rows are in the buffer
    complete = set(rows[~trans].tolist()) & set(rows[first & trans].tolist())
    length = {int(ep): int((trans & (rows == ep)).sum()) for ep in complete}
    n, gamma = 3, 0.5
    b = buf.sample(1024, 0, np.random.default_rng(0), n_step=n, gamma=gamma)
    ep, idx = b["obs"]["x"][:, 0].long(), b["obs"]["x"][:, 1].long()
    checked = 0
    for i in range(len(ep)):
        e, j = int(ep[i]), int(idx[i])
        if e not in length:
            continue
        m = min(n, length[e] - j)
        ends = j + m == length[e]
        assert b["next_obs"]["x"][i].tolist() == [e, j + m]
        assert b["reward"][i].item() == pytest.approx(sum(gamma ** k * (j + k) for k in range(m)))
        assert b["discount"][i].item() == pytest.approx(gamma ** m)
        assert (b["terminated"][i].item(), b["truncated"][i].item()) == (float(ends and e % 2 == 0),
                                                                          float(ends and e % 2 == 1))
        checked += 1
    assert checked > (500 if capacity > 1000 else 300)
    one = buf.sample(64, 0, np.random.default_rng(0))
    assert "discount" not in one and torch.equal(one["next_obs"]["x"][:, 1], one["obs"]["x"][:, 1] + 1)


@pytest.mark.parametrize("capacity", [10_000, 90])
def test_with_n_step_equal_to_the_horizon_next_obs_is_the_future_obs_of_every_sequence_row(capacity):
    # what lets TCL reuse the TD target's latent of next_obs as s_{t+K} (aux_losses.TemporalContrast)
    buf = ReplayBuffer(capacity, 3, {"x": (2,)}, 2)
    fill(buf, [[3, 7, 2], [5, 1, 9], [4, 4, 6]], 200)
    b = buf.sample(512, 3, np.random.default_rng(1), n_step=3)
    m = b["seq_mask"]
    assert 50 < int(m.sum()) < len(m)  # some rows reach 3 steps ahead, some do not
    assert torch.equal(b["next_obs"]["x"][m], b["future_obs"]["x"])
