"""The tiny agent of tests/test_learning.py and of the ROS drive test's policy
(tests/data/tiny_goal_ahead.pt, made by ``python tools/make_tiny_policy.py``)."""

import pathlib

from bevnav.runs import make_config

GOAL_AHEAD = pathlib.Path(__file__).parent / "data" / "goal_ahead.toml"


def tiny_goal_ahead_config(out, seed: int = 0, steps: int = 4000, method: str = "sac-b"):
    """``method`` (sac-b by default) with MLPs of 64 in the goal-ahead world.

    Fast targets (tau 0.05 every update), gamma 0.95 and batch 32 so values propagate in a few
    thousand cheap updates (seeds 0-3 all reach SR 1.0 with these settings); the official
    reward weighting (v/2 - |w|/2): with the paper's weight 1 and no walls, driving on past the
    goal earns as much discounted reward as stopping at it (see RewardConfig).
    """
    return make_config(method, "cpu", world=str(GOAL_AHEAD), steps=steps, seed=seed, warmup=400, num_envs=4,
                       updates_per_step=1.0, eval_every=10**9, eval_episodes=10, checkpoint_every=10**9,
                       save_buffer=False, buffer_size=20_000, max_steps=40, velocity_weight=0.5, threads=1,
                       out=str(out), sac_overrides={"hidden_dim": 64, "tau": 0.05, "encoder_tau": 0.05,
                                                    "target_update_every": 1, "actor_update_every": 1,
                                                    "gamma": 0.95, "batch_size": 32})
