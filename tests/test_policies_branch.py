"""The archived policies on the ``policies`` branch: ``make policies`` puts each run's final
policy beside its logs and reports, and it is the policy those reports evaluated."""

from __future__ import annotations

import json
import pathlib
import shutil
import subprocess

import pytest

from bevnav.runs import CheckpointError, load_checkpoint, load_policy

REPO = pathlib.Path(__file__).resolve().parents[1]


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True)


def _has_branch() -> bool:
    if shutil.which("git") is None or _git("rev-parse", "--git-dir").returncode:
        return False
    last_tracked = (REPO / "tools/policies.sh").read_text().split("LAST_TRACKED=")[1].split()[0]
    return any(_git("rev-parse", "-q", "--verify", f"{ref}^{{commit}}").returncode == 0
               for ref in ("policies", "origin/policies", last_tracked))


@pytest.mark.skipif(not _has_branch(), reason="no git checkout with the policies branch or main's history (a tarball, a shallow clone)")
def test_make_policies_restores_the_reproduce_runs_policies(tmp_path):
    done = subprocess.run(["make", "-s", "-C", str(REPO), "policies", f"POLICIES_DEST={tmp_path}"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    runs = sorted(p for p in (REPO / "artifacts/runs/reproduce").iterdir() if (p / "done.json").exists())
    assert len(runs) >= 27  # 9 methods x 3 seeds (the goal-seeker has no policy and no done.json)
    restored = tmp_path / "artifacts/runs/reproduce"
    missing = [r.name for r in runs if not (restored / r.name / "policy.pt").exists()]
    assert not missing, f"no archived policy for {missing}"
    # a restored policy is the one its reports evaluated: the same env step
    run = runs[0]
    report = json.loads((run / "eval/square-p0.json").read_text())
    agent, cfg = load_policy(restored / run.name / "policy.pt")
    assert agent.step == report["policy_step"]
    assert cfg.method == report["method"]


def test_a_missing_archived_policy_names_make_policies(tmp_path):
    with pytest.raises(CheckpointError, match="make policies"):
        load_checkpoint(tmp_path / "artifacts/runs/reproduce/bevnav-s0/policy.pt")
    with pytest.raises(CheckpointError, match="no such checkpoint$"):
        load_checkpoint(tmp_path / "runs/x/policy.pt")
