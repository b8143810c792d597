"""``bevnav reproduce barn``: the runs' final policies and the planners on BARN, each report
written once, the table from the reports."""

from __future__ import annotations

import json
import os
import pathlib
import shutil

from bevnav.cli import main
from bevnav.reproduce import barn

TINY = pathlib.Path(__file__).parent / "data" / "tiny_goal_ahead.pt"


def test_barn_runs_are_every_tables_runs_once():
    runs = barn.barn_runs(3)
    assert len(runs) == 27 == len({r.name for r in runs})  # 9 configurations x 3 seeds
    assert {r.name for r in barn.barn_runs(1, ["bevnav"])} == {"bevnav-s0", "bevnav-k0-s0", "bevnav-k1-s0",
                                                             "bevnav-k2-s0"}


def test_reproduce_barn_evaluates_what_is_missing_and_tabulates_it(tmp_path, capsys):
    out = tmp_path / "runs"
    (out / "bevnav-s0").mkdir(parents=True)
    shutil.copy(TINY, out / "bevnav-s0" / "policy.pt")
    argv = ["reproduce", "barn", "--seeds", "1", "--methods", "bevnav", "--out", str(out), "--worlds", "0-1",
            "--serial"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "no policy file for bevnav-k0-s0, bevnav-k1-s0, bevnav-k2-s0" in err and "make policies" in err
    report = json.loads((out / "bevnav-s0/eval/barn.json").read_text())
    assert report["worlds"] == [0, 1] and report["collision_model"] == "footprint"
    assert json.loads((out / "dwa/eval/barn.json").read_text())["method"] == "dwa"
    table = (out / "results/barn.md").read_text()
    m = report["metrics"]
    assert f"| bevnav | 1 | {m['sr']:.2f} | {m['score']:.3f} | {m['collision_rate']:.2f} |" in table
    assert "| bevnav K = 0 | 0 | – | – | – | – |" in table  # no policy, no report: an empty row
    dwa = json.loads((out / "dwa/eval/barn.json").read_text())["metrics"]
    assert f"| DWA (the classical baseline) | – | {dwa['sr']:.2f} |" in table
    assert "Command: `bevnav reproduce barn --seeds 1 --out" in table and "--methods" not in table

    # a second call reuses the reports; other worlds are evaluated again
    before = (out / "bevnav-s0/eval/barn.json").stat().st_mtime_ns
    assert main(argv) == 0
    assert (out / "bevnav-s0/eval/barn.json").stat().st_mtime_ns == before
    shutil.copy(TINY, out / "bevnav-s0" / "policy.pt")  # trained again: a newer policy is evaluated again
    os.utime(out / "bevnav-s0" / "policy.pt", ns=(before + 10**9, before + 10**9))
    assert main(argv) == 0
    assert (out / "bevnav-s0/eval/barn.json").stat().st_mtime_ns > before
    assert main(argv[:-3] + ["--worlds", "2", "--serial"]) == 0
    assert json.loads((out / "bevnav-s0/eval/barn.json").read_text())["worlds"] == [2]
    assert "# BARN worlds 2:" in (out / "results/barn.md").read_text()


def test_report_only_trains_and_evaluates_nothing(tmp_path):
    out = tmp_path / "runs"
    (out / "sac-b-s0").mkdir(parents=True)
    shutil.copy(TINY, out / "sac-b-s0" / "policy.pt")
    assert main(["reproduce", "barn", "--seeds", "1", "--out", str(out), "--report-only"]) == 0
    assert not list(out.rglob("barn.json"))
    assert "| sac-b | 0 | – |" in (out / "results/barn.md").read_text()


def test_a_pool_of_workers_writes_the_reports_one_process_would(tmp_path):
    worlds = [3]
    alone, pooled = tmp_path / "alone.json", tmp_path / "pooled.json"
    barn.barn_job(str(TINY), str(alone), worlds)
    todo = [barn.BarnJob("tiny", str(TINY), pooled), barn.BarnJob("dwa", "dwa", tmp_path / "dwa.json")]
    assert barn.evaluate(todo, worlds, workers=2, progress=False) == []
    assert json.loads(pooled.read_text())["per_world"] == json.loads(alone.read_text())["per_world"]
    assert json.loads((tmp_path / "dwa.json").read_text())["worlds"] == worlds
