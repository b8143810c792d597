"""The learner learns: a tiny agent reaches a goal 2 m ahead in an open world."""

import time

from tests.tiny import tiny_goal_ahead_config

from bevnav.train import evaluate_agent, load_policy, train


def test_tiny_agent_learns_to_reach_a_goal_2m_ahead_within_3_minutes(tmp_path):
    cfg = tiny_goal_ahead_config(tmp_path / "run")
    t0 = time.time()
    train(cfg, progress=False)
    agent, _ = load_policy(tmp_path / "run" / "policy.pt")
    metrics = evaluate_agent(agent, cfg, "cpu", episodes=10)
    assert time.time() - t0 < 180
    assert metrics["sr"] >= 0.9, metrics
