"""The learner learns: a tiny agent reaches a goal 2 m ahead in an open world."""

import time

import pytest

from bevnav.train import make_config, train

GOAL_AHEAD = """
[meta]
name = "goal-ahead"
[bounds]
extent = [-4.0, 8.0, -6.0, 6.0]
[spawn]
region = [1.95, 2.05, -0.05, 0.05]   # the goal, 2 m straight ahead of the fixed start
starts = [[0.0, 0.0, 0.0]]
yaw_range = [0.0, 0.0]
goal_distance = [1.9, 2.1]
clearance = 0.0
"""


def test_tiny_agent_learns_to_reach_a_goal_2m_ahead_within_3_minutes(tmp_path):
    world = tmp_path / "ahead.toml"
    world.write_text(GOAL_AHEAD)
    # fast targets (tau 0.05 every update), gamma 0.95 and batch 32 so values propagate in a few
    # thousand cheap updates (seeds 0-3 all reach SR 1.0 with these settings);
    # official reward weighting (v/2 - |w|/2): with the paper's weight 1 and no walls, driving on
    # past the goal earns as much discounted reward as stopping at it (see RewardConfig)
    cfg = make_config("sac-b", "cpu", world=str(world), steps=4000, warmup=400, num_envs=4, updates_per_step=1.0,
                      eval_every=10**9, eval_episodes=10, checkpoint_every=10**9, save_buffer=False,
                      buffer_size=20_000, max_steps=40, velocity_weight=0.5, threads=1, out=str(tmp_path / "run"),
                      sac_overrides={"hidden_dim": 64, "tau": 0.05, "encoder_tau": 0.05, "target_update_every": 1,
                                     "actor_update_every": 1, "gamma": 0.95, "batch_size": 32})
    t0 = time.time()
    train(cfg, progress=False)
    from bevnav.train import evaluate_agent, load_policy

    agent, _ = load_policy(tmp_path / "run" / "policy.pt")
    metrics = evaluate_agent(agent, cfg, "cpu", episodes=10)
    assert time.time() - t0 < 180
    assert metrics["sr"] >= 0.9, metrics
