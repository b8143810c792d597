"""bevnav compare: two groups of run directories paired setting by setting (bevnav/reproduce/paired.py)."""

import json

import pytest

from bevnav.cli import main
from bevnav.reproduce.paired import CROWDS, UnpairedReports, compare_runs


def _report(successes, goals=None):
    goals = goals or [[float(i), 1.0] for i in range(len(successes))]
    eps = [{"goal": g, "success": ok, "collision": not ok, "timeout": False, "time": 10.0,
            "min_pedestrian_distance": None} for g, ok in zip(goals, successes)]
    return {"episodes": eps, "metrics": {"pedestrian_collision_rate": None}}


def _write(run, setting, report, collision="disc"):
    path = run / "eval" / (setting + ("" if collision == "disc" else f"-{collision}") + ".json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report))


def test_compare_pairs_seed_by_seed_in_every_shared_setting_then_pools(tmp_path):
    a = [tmp_path / "bevnav-s0", tmp_path / "bevnav-s1"]
    b = [tmp_path / "sac-b-s0", tmp_path / "sac-b-s1"]
    for setting in ["square-p0", "lobby-p5", "lobby-p10", "lobby-p15", "lobby-p20"]:
        for run in a:
            _write(run, setting, _report([True, True, False]))
        for run in b:
            _write(run, setting, _report([True, False, False]))
    _write(a[0], "lobby-p0", _report([True]))  # only one run has it: not compared
    _write(a[0], "square-p0", _report([False, False, False]), "footprint")  # another collision model
    lines = compare_runs(a, b)
    assert [x["setting"] for x in lines] == ["square-p0", "lobby-p5", "lobby-p10", "lobby-p15", "lobby-p20",
                                             CROWDS, "all"]
    first = lines[0]
    assert (first["episodes"], first["both"], first["a_only"], first["b_only"], first["neither"]) == (6, 2, 2, 0, 2)
    assert first["sr_a"] == pytest.approx(4 / 6) and first["sr_b"] == pytest.approx(2 / 6)
    assert first["p"] == pytest.approx(0.5)  # 2 discordant pairs, both for A: 2 * 0.5 ** 2
    assert lines[-2]["episodes"] == 24 and lines[-2]["a_only"] == 8 and lines[-1]["episodes"] == 30
    assert first["a"]["collision"] == pytest.approx(2 / 6)
    assert compare_runs(a[:1], b[:1], "footprint") == []  # sac-b-s0 has no footprint evaluations


def test_compare_refuses_groups_of_different_sizes_and_unpaired_episodes(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _write(a, "square-p0", _report([True, False]))
    _write(b, "square-p0", _report([True, False], goals=[[5.0, 5.0], [6.0, 6.0]]))
    with pytest.raises(UnpairedReports, match="1 runs for A but 2 for B"):
        compare_runs([a], [b, b])
    with pytest.raises(UnpairedReports, match="not played on the same episodes"):
        compare_runs([a], [b])


def test_the_compare_command_prints_a_table_and_errors_in_one_line(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    _write(a, "square-p0", _report([True, True]))
    _write(b, "square-p0", _report([True, False]))
    out = tmp_path / "cmp.json"
    assert main(["compare", str(a), "--vs", str(b), "--collision", "disc", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    # 2 paired episodes: the bootstrap draws the one A-only episode 0, 1 or 2 times
    assert "| square-p0 | disc | 2 | 1.000 | 0.500 | +0.500 [+0.000, +1.000] | 1 | 0 | 1 |" in text
    assert json.loads(out.read_text())[0]["a_only"] == 1
    assert main(["compare", str(a), "--vs", str(b), "--collision", "footprint"]) == 2
    assert "no setting is evaluated in every run of both groups with --collision footprint" in capsys.readouterr().err
    assert main(["compare", str(a), "--vs", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert "nowhere: no eval/ folder" in err and len(err.strip().splitlines()) == 1


def test_the_summary_pairs_each_configuration_with_bevnav_pooling_crowds_and_shared_seeds(tmp_path):
    from bevnav.reproduce.config import ReproduceConfig
    from bevnav.reproduce.summary import paired_summary_lines
    from bevnav.reproduce.tables import Row, Table

    rows = [Row(m, w, p, {}) for m in ("bevnav", "sac-b", "dmcl") for w, p in (("square", 0), ("lobby", 5), ("lobby", 10))]
    for seed in (0, 1):
        for setting in ("square-p0", "lobby-p5", "lobby-p10"):
            _write(tmp_path / f"bevnav-s{seed}", setting, _report([True, True, True, False]))
    for setting, successes in (("square-p0", [True, False, False, False]), ("lobby-p5", [False, True, True, True]),
                               ("lobby-p10", [True, True, True, True])):
        _write(tmp_path / "sac-b-s0", setting, _report(successes))  # sac-b: seed 0 only
    _write(tmp_path / "sac-b-s0", "square-p0", _report([False] * 4), "footprint")
    _write(tmp_path / "bevnav-s0", "square-p0", _report([True] * 4), "footprint")
    lines = paired_summary_lines([Table("table1", "Table 1", rows)], ReproduceConfig(seeds=2, out=str(tmp_path)))
    assert lines[2] == ("| Square-World | sac-b | 0 | 0.75 / 0.25 (2 : 0, p = 0.5) | "
                        "1.00 / 0.00 (4 : 0, p = 0.12) |")
    # lobby p5 and p10 pooled, seed 0 only (the one sac-b has): 8 episodes, bevnav 6, sac-b 7
    assert lines[3] == "| Lobby-World + 5 / 10 pedestrians | sac-b | 0 | 0.75 / 0.88 (1 : 2, p = 1) | – |"
    assert len(lines) == 4  # bevnav is the reference; dmcl has no evaluations


def test_the_paired_difference_interval_covers_the_difference_and_shrinks_with_episodes(tmp_path):
    from bevnav.report import plot_paired
    from bevnav.reproduce.paired import difference_interval

    small = {"both": 50, "a_only": 12, "b_only": 4, "neither": 34}  # SR A - SR B = 0.08 over 100
    lo, hi = difference_interval(small)
    assert lo < 0.08 < hi and lo > -0.02 and hi < 0.18
    assert difference_interval(small) == (lo, hi)  # fixed seed: the same report twice
    big = {k: 10 * v for k, v in small.items()}
    blo, bhi = difference_interval(big)
    assert blo < 0.08 < bhi and (bhi - blo) < 0.5 * (hi - lo)  # ~1/sqrt(10) as wide
    assert difference_interval({"both": 60, "a_only": 0, "b_only": 0, "neither": 40}) == (0.0, 0.0)
    stats = {"sr_a": 0.62, "sr_b": 0.54, "p": 0.04, "diff_ci": (lo, hi)}
    out = plot_paired({"disc": [("Square-World: sac-b", stats)], "footprint": []}, tmp_path / "p" / "paired.png")
    assert out.read_bytes()[:4] == b"\x89PNG" and out.stat().st_size > 5_000


def test_compare_pairs_two_world_set_reports_world_by_world(tmp_path, capsys):
    def world_set(successes, worlds=None):
        rows = [{"world": w, "success": ok, "collision": not ok, "timeout": False, "time_s": 9.0}
                for w, ok in zip(worlds or range(len(successes)), successes)]
        return {"benchmark": "barn", "collision_model": "footprint", "metrics": {"sr": 0.0}, "per_world": rows}

    a, b, c = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    a.write_text(json.dumps(world_set([True, True, False, True])))
    b.write_text(json.dumps(world_set([True, False, False, False])))
    c.write_text(json.dumps(world_set([True, False, False, False], worlds=[0, 1, 2, 5])))
    assert main(["compare", str(a), "--vs", str(b)]) == 0
    assert "| given | footprint | 4 | 0.750 | 0.250 |" in capsys.readouterr().out
    assert main(["compare", str(a), "--vs", str(c)]) == 2  # world 5 is not world 3
    assert "not played on the same episodes" in capsys.readouterr().err
