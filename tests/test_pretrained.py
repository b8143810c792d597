"""The policy shipped in bevnav/pretrained/ loads and runs through `bevnav eval --pretrained`."""

import json

from bevnav.cli import main
from bevnav.pretrained import pretrained_card, pretrained_path
from bevnav.runs import load_policy


def test_pretrained_policy_is_small_and_described_by_its_card():
    path = pretrained_path()
    assert path.stat().st_size < 20 * 2**20
    agent, cfg = load_policy(path)
    card = pretrained_card()
    assert (card["method"], card["preset"], card["step"]) == (cfg.method, cfg.preset, agent.step)


def test_eval_pretrained_runs_and_writes_json(tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["eval", "--pretrained", "--world", "square", "--episodes", "2", "--num-envs", "2",
                 "--max-steps", "30", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["num_episodes"] == 2 and len(report["episodes"]) == 2 and 0.0 <= report["metrics"]["sr"] <= 1.0
    assert main(["eval", "--pretrained", "some.pt"]) == 2  # both a file and --pretrained: one-line error
    assert "exactly one of CHECKPOINT, --pretrained, --scripted and --planner" in capsys.readouterr().err
