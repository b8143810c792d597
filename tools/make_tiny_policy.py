"""Train the tiny goal-ahead policy the ROS drive test runs (tests/data/tiny_goal_ahead.pt).

    python tools/make_tiny_policy.py          # ~2 minutes on one core

The agent of tests/test_learning.py (sac-b, MLPs of 64) trained 4,000 env steps in
tests/data/goal_ahead.toml; it is written only if its 10 evaluation episodes all succeed.
"""

from __future__ import annotations

import pathlib
import shutil
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.tiny import tiny_goal_ahead_config  # noqa: E402

from bevnav.train import evaluate_agent, train  # noqa: E402

from bevnav.runs import load_policy


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = tiny_goal_ahead_config(pathlib.Path(tmp) / "run")
        train(cfg, progress=False)
        agent, _ = load_policy(pathlib.Path(cfg.out) / "policy.pt")
        sr = evaluate_agent(agent, cfg, "cpu", episodes=10)["sr"]
        if sr < 1.0:
            sys.exit(f"make_tiny_policy: SR {sr:.2f} < 1, not written")
        dest = ROOT / "tests" / "data" / "tiny_goal_ahead.pt"
        shutil.copy2(pathlib.Path(cfg.out) / "policy.pt", dest)
        print(f"wrote {dest} (SR {sr:.2f} on 10 episodes)")


if __name__ == "__main__":
    from bevnav.cli import run_tool

    sys.exit(run_tool(main))
