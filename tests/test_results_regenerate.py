"""`make results` on a fresh clone: the committed reports come back from artifacts/ alone.

runs/ is ignored by git, so a clone has no runs/reproduce; the reports must be rebuilt from the
repo's copy of the runs (artifacts/runs/reproduce: config, logs, evaluation JSON, no plots)."""

import pathlib
import shutil

from bevnav.cli import main
from bevnav.commands.reproduce import ARTIFACTS_OUT, table_command

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_table1_report_rebuilt_from_the_artifacts_is_the_committed_one(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)  # ARTIFACTS_OUT is relative to the repo root
    results = tmp_path / "results"
    results.mkdir()
    shutil.copytree(ROOT / "docs/results/table1", results / "table1")  # the trajectory plots live only here
    before = {p.name: p.read_bytes() for p in (results / "table1").glob("*_*.png")}
    argv = ["reproduce", "table1", "--seeds", "3", "--report-only", "--out", ARTIFACTS_OUT, "--results", str(results)]
    assert main(argv) == 0
    # the committed report was written by `make results` (`reproduce all`): the same but its command
    md = (results / "table1.md").read_text()
    assert "Produced by `bevnav reproduce table1 --seeds 3`." in md  # no --out, no --results
    assert md.replace("reproduce table1 --seeds", "reproduce all --seeds") == (ROOT / "docs/results/table1.md").read_text()
    assert {p.name: p.read_bytes() for p in (results / "table1").glob("*_*.png")} == before
    assert f"wrote {results / 'table1.md'}" in capsys.readouterr().out


def test_the_reports_command_drops_where_things_go_but_keeps_a_trials_own_runs():
    assert table_command(["all", "--seeds", "3", "--out", ARTIFACTS_OUT, "--results=docs/results"]) == ["all", "--seeds", "3"]
    assert table_command(["all", "--out=runs/reproduce", "--methods", "bevnav", "--report-only"]) == ["all"]
    assert table_command(["table1", "--out", "runs/memory", "--cloud-history", "3"]) == [
        "table1", "--out", "runs/memory", "--cloud-history", "3"]
