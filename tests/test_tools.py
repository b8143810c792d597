"""The scripts under tools/ and the research probes under experiments/ still run (tiny inputs)."""

import json
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY = ROOT / "tests" / "data" / "tiny_goal_ahead.pt"
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT / "experiments"))

import latent_probe  # noqa: E402


def _tool(*args, cwd):
    return subprocess.run([sys.executable, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600)


@pytest.fixture
def fake_run(tmp_path):
    """A run directory holding the tiny policy as its policy.pt and as the one kept at step 100."""
    run = tmp_path / "tiny-run"
    (run / "policies").mkdir(parents=True)
    (run / "config.toml").write_text('method = "sac-b"\n')
    shutil.copy(TINY, run / "policy.pt")
    shutil.copy(TINY, run / "policies" / "step_0000100.pt")
    return run


def test_linear_probe_recovers_a_linear_map_and_not_noise():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(600, 10))
    y = x @ rng.normal(size=(10, 5)) + 3.0
    assert latent_probe.linear_probe(x[:500], y[:500], x[500:], y[500:]).min() > 0.99
    noise = rng.normal(size=(600, 5))
    assert latent_probe.linear_probe(x[:500], noise[:500], x[500:], noise[500:]).max() < 0.1


def test_latent_probe_runs_on_a_policy_and_a_random_encoder(tmp_path):
    out = tmp_path / "probe.json"
    res = _tool(ROOT / "experiments" / "latent_probe.py", f"tiny={TINY}", "random-max", "--steps", "30", "--json", out,
                cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    results = json.loads(out.read_text())["results"]
    assert [r["policy"] for r in results] == ["tiny", "random-max"]
    assert all(np.isfinite(r["linear_r2_mean"]) and len(r["mlp_r2_per_sector"]) == 5 for r in results)


def test_compare_pairs_evaluation_jsons_and_refuses_unpaired_reports(tmp_path):
    import json

    from bevnav.reproduce import paired as paired_test

    def ep(goal, ok, time=10.0, closest=None):
        return {"goal": goal, "success": ok, "collision": not ok, "timeout": False, "time": time,
                "min_pedestrian_distance": closest}

    a = {"episodes": [ep([0, 1], True), ep([1, 1], True, 20.0), ep([2, 1], False), ep([3, 1], False)],
         "metrics": {"pedestrian_collision_rate": None}}  # no pedestrians, as bevnav eval writes it
    b = {"episodes": [ep([0, 1], True, 6.0, 1.0), ep([1, 1], False, closest=0.2), ep([2, 1], True, 8.0, 0.6),
                      {**ep([3, 1], False, closest=0.6), "collision": False, "timeout": True}],
         "metrics": {"pedestrian_collision_rate": 0.25}}
    assert paired_test.paired_counts([a, a], [b, b]) == {"both": 2, "a_only": 2, "b_only": 2, "neither": 2}
    assert paired_test.mcnemar_exact(10, 0) == pytest.approx(2 * 0.5 ** 10)
    assert paired_test.mcnemar_exact(0, 0) == 1.0
    other = {**b, "episodes": [ep([9, 9], True)] + b["episodes"][1:]}
    with pytest.raises(paired_test.UnpairedReports, match="not played on the same episodes"):
        paired_test.paired_counts([a], [other])
    # the command line (`bevnav compare A.json --vs B.json`): counts and p, or a one-line refusal
    for name, report in (("a", a), ("b", b), ("other", other)):
        (tmp_path / f"{name}.json").write_text(json.dumps(report))
    cli = ("-c", "import sys; from bevnav.cli import main; sys.exit(main(sys.argv[1:]))")
    res = _tool(*cli, "compare", "a.json", "--vs", "b.json", "--json", "c.json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    line, = json.loads((tmp_path / "c.json").read_text())
    assert {k: line[k] for k in ("both", "a_only", "b_only", "neither", "episodes")} == {
        "both": 1, "a_only": 1, "b_only": 1, "neither": 1, "episodes": 4}
    assert line["a"]["collision"] == 0.5 and line["b"]["timeout"] == 0.25 and line["b"]["time to goal"] == 7.0
    assert "| given | disc | 4 | 0.500 | 0.500 |" in res.stdout
    res = _tool(*cli, "compare", "a.json", "--vs", "other.json", cwd=tmp_path)
    assert res.returncode == 2 and "a.json and other.json were not played on the same episodes" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_select_policy_chooses_on_validation_and_scores_only_the_choice_on_the_test_set(fake_run, tmp_path):
    out = tmp_path / "select.json"
    res = _tool(ROOT / "tools" / "select_policy.py", fake_run, "--episodes", "2", "--collision", "footprint",
                "--json", out, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    r = json.loads(out.read_text())
    assert len(r["validation"]) == 1 and r["chosen"].endswith("step_0000100.pt")  # the one kept policy
    assert r["validation_seed"] == 1 and r["test_seed"] == 0 and r["collision"] == "footprint"
    assert _tool(ROOT / "tools" / "select_policy.py", fake_run, "--val-seed", "0", cwd=tmp_path).returncode != 0


def test_aux_difficulty_reports_each_aux_loss_against_its_chance_level(tmp_path):
    import math

    import aux_difficulty

    from bevnav.runs import make_config, write_config

    run = tmp_path / "bevnav-run"
    run.mkdir()
    write_config(make_config("bevnav", "cpu", out=str(run)), run)
    lines = ["step,scl_loss,tcl_loss,critic_loss"]
    lines += [f"{s},{0.5 if s <= 50 else 0.01},{4.0 if s <= 50 else 1.0},3.0" for s in range(10, 101, 10)]
    (run / "losses.csv").write_text("\n".join(lines) + "\n")
    out = aux_difficulty.summarize(run)  # the second half: steps 50-100
    assert out["steps"] == [50.0, 100.0] and out["method"] == "bevnav"
    assert out["losses"]["scl"] == {"median": 0.01, "chance": 1.0, "solved": 0.99}
    tcl = out["losses"]["tcl"]
    assert tcl["median"] == 1.0 and tcl["chance"] == round(math.log(64), 3)  # batch 64: ln 64 = 4.159
    assert tcl["solved"] == round(1 - 1.0 / math.log(64), 3)
    early = aux_difficulty.summarize(run, 0.0, 0.3)
    assert early["losses"]["scl"]["median"] == 0.5


def test_the_readme_results_table_is_the_generated_summary():
    """README.md's results table is docs/results/summary.md's (bevnav reproduce all writes that)."""
    res = _tool(ROOT / "tools" / "readme_results.py", "--check", cwd=ROOT)
    assert res.returncode == 0, res.stderr


def test_readme_results_copies_the_summary_tables_and_check_spots_a_difference(tmp_path):
    summary, readme = tmp_path / "summary.md", tmp_path / "README.md"
    summary.write_text("# S\n<!-- results table -->\n| a | b |\n| 1 | 2 |\n<!-- end of results table -->\n"
                       "text\n<!-- aggregate table -->\n| iqm |\n<!-- end of aggregate table -->\n")
    readme.write_text("intro\n<!-- results table -->\n| old |\n<!-- end of results table -->\nmiddle\n"
                      "<!-- aggregate table -->\n| old iqm |\n<!-- end of aggregate table -->\noutro\n")
    args = ("--summary", summary, "--readme", readme)
    res = _tool(ROOT / "tools" / "readme_results.py", *args, "--check", cwd=tmp_path)
    assert res.returncode == 1 and "results table and aggregate table differ" in res.stderr
    assert _tool(ROOT / "tools" / "readme_results.py", *args, cwd=tmp_path).returncode == 0
    assert readme.read_text() == ("intro\n<!-- results table -->\n| a | b |\n| 1 | 2 |\n"
                                  "<!-- end of results table -->\nmiddle\n"
                                  "<!-- aggregate table -->\n| iqm |\n<!-- end of aggregate table -->\noutro\n")
    assert _tool(ROOT / "tools" / "readme_results.py", *args, "--check", cwd=tmp_path).returncode == 0
    readme.write_text("intro\n<!-- results table -->\n| old |\n<!-- end of results table -->\n")
    res = _tool(ROOT / "tools" / "readme_results.py", *args, cwd=tmp_path)  # a README with the results table only
    assert res.returncode == 0 and readme.read_text() == ("intro\n<!-- results table -->\n| a | b |\n| 1 | 2 |\n"
                                                          "<!-- end of results table -->\n")
    readme.write_text("intro\n")
    res = _tool(ROOT / "tools" / "readme_results.py", *args, cwd=tmp_path)  # that one it must have
    assert res.returncode == 1 and "no '<!-- results table -->'" in res.stderr
    readme.write_text("no markers\n")
    res = _tool(ROOT / "tools" / "readme_results.py", *args, cwd=tmp_path)
    assert res.returncode == 1 and "no '<!-- results table -->'" in res.stderr


def test_cloud_cut_drops_the_points_above_the_height_or_beyond_the_range():
    import cloud_cut_probe

    pts = torch.tensor([[[1.0, 0.0, 0.5], [1.0, 0.0, 1.5], [5.0, 0.0, 0.5], [3.0, 4.0, 0.2]]])
    out = cloud_cut_probe.cut(pts, z_max=1.0, max_range=4.9)
    assert out.tolist() == [[[1.0, 0.0, 0.5], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]]
    assert cloud_cut_probe.cut(pts, None, None).tolist() == pts.tolist()


def test_cloud_cut_probe_evaluates_a_policy_with_its_clouds_cut(tmp_path):
    res = _tool(ROOT / "experiments" / "cloud_cut_probe.py", TINY, "--world", "square", "--z-max", "0.5",
                "--episodes", "2", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    r = json.loads(res.stdout.splitlines()[-1])
    assert r["z_max"] == 0.5 and r["range"] is None and r["episodes"] == 2 and 0.0 <= r["sr"] <= 1.0
    bad = _tool(ROOT / "experiments" / "cloud_cut_probe.py", tmp_path / "missing.pt", cwd=tmp_path)
    assert bad.returncode == 1 and bad.stderr.strip().startswith("cloud_cut_probe: ") and "Traceback" not in bad.stderr


def test_episode_difficulty_counts_the_policies_that_solve_each_episode(tmp_path, capsys):
    import episode_difficulty

    def write(run, successes, collisions, seed=0):
        (tmp_path / run / "eval").mkdir(parents=True)
        eps = [{"success": s, "collision": c, "optimal_path_length": 2.0} for s, c in zip(successes, collisions)]
        (tmp_path / run / "eval" / "square-p0.json").write_text(json.dumps(
            {"episodes_seed": seed, "episode_set_version": 1, "num_episodes": len(eps), "episodes": eps}))

    write("a-s0", [True, False, True], [False, True, False])
    write("b-s0", [True, False, False], [False, False, True])
    write("goal-seeker", [False, True, False], [True, False, True])  # the floor is not a policy here
    out = tmp_path / "d.json"
    assert episode_difficulty.main(["--runs", str(tmp_path), "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["policies"] == ["a-s0", "b-s0"] and d["solved_by"] == [2, 0, 1] and d["never_solved"] == [1]
    assert "episode 1 solved by none (shortest path 2.0 m): a-s0 collision, b-s0 timeout" in capsys.readouterr().out
    assert episode_difficulty.main(["--runs", str(tmp_path), "--collision", "footprint"]) == 1  # none evaluated
    write("c-s0", [True, True, True], [False] * 3, seed=5)
    with pytest.raises(SystemExit, match="episode set"):
        episode_difficulty.load_outcomes(tmp_path, "square-p0", "disc")


def test_pedestrian_hits_pools_the_seeds_crowd_collisions_by_where_and_when(tmp_path):
    import pedestrian_hits

    def hit(bearing, seen="absent", since=None):
        e = {"success": False, "collision": True, "timeout": False, "collided_with": "pedestrian",
             "collision_bearing": bearing}
        if seen != "absent":
            e.update(collision_pedestrian_seen=seen, collision_pedestrian_steps_since_seen=since)
        return e

    def write(run, name, episodes):
        (tmp_path / run / "eval").mkdir(parents=True, exist_ok=True)
        (tmp_path / run / "eval" / name).write_text(json.dumps({"sensor": "d435", "episodes": episodes}))

    goal = {"success": True, "collision": False, "timeout": False}
    write("bevnav-s0", "lobby-p5-footprint.json", [goal, hit(10.0, True, 1), hit(-90.0, True, 4)])
    write("bevnav-s1", "lobby-p20-footprint.json", [hit(170.0, False), hit(100.0, True, 30), hit(60.0)])
    write("bevnav-s1", "lobby-p20.json", [hit(0.0, True, 1)])  # the disc's: not counted with the footprint
    write("bevnav-s1", "lobby-p0-footprint.json", [hit(0.0, True, 1)])  # no crowd: not Table 2's
    rows = pedestrian_hits.pedestrian_hits(tmp_path, "footprint")
    r = rows["bevnav"]
    assert (r["seeds"], r["episodes"], r["hits"]) == ([0, 1], 6, 5)
    assert dict(r["where"]) == {"front": 1, "side": 3, "rear": 1}
    assert dict(r["when"]) == {"last view": 1, "2-10 steps": 1, "never": 1, "> 10 steps": 1, "not recorded": 1}
    write("sac-b-s0", "lobby-p10-footprint.json", [hit(20.0, False), goal])
    rows = pedestrian_hits.pedestrian_hits(tmp_path, "footprint")
    table = pedestrian_hits.markdown(rows).splitlines()
    assert "| bevnav | 2 | 6 | 5 | 1 / 3 / 1 | 1 / 1 / 1 / 1 / 1 |" in table
    # pooled: 6 collisions, 2 of them front and 2 never seen
    assert table[-1] == "| all 2 configurations, shares | 3 runs | 8 | 6 | 0.33 / 0.50 / 0.17 | 0.33 / 0.17 / 0.17 / 0.17 / 0.17 |"
    assert pedestrian_hits.pedestrian_hits(tmp_path, "disc")["bevnav"]["hits"] == 1
    out = _tool(ROOT / "experiments" / "pedestrian_hits.py", tmp_path, "--json", tmp_path / "h.json", "--plot",
                tmp_path / "h.png", cwd=tmp_path)
    assert out.returncode == 0 and "footprint:" in out.stdout and (tmp_path / "h.png").stat().st_size > 0
    assert json.loads((tmp_path / "h.json").read_text())["disc"]["bevnav"]["hits"] == 1
    bad = _tool(ROOT / "experiments" / "pedestrian_hits.py", tmp_path / "none", cwd=tmp_path)
    assert bad.returncode == 1 and bad.stderr.strip() == f"pedestrian_hits: {tmp_path / 'none'}: no such directory"


def test_run_tool_exits_quietly_when_the_pipe_closes_or_on_ctrl_c(monkeypatch, capsys):
    from bevnav.cli import run_tool

    def closed_pipe():
        raise BrokenPipeError

    def ctrl_c():
        raise KeyboardInterrupt

    monkeypatch.setattr(sys, "stdout", sys.stdout)  # run_tool points stdout at /dev/null: undone after the test
    assert run_tool(lambda: None) == 0 and run_tool(lambda: 3) == 3
    assert run_tool(ctrl_c) == 130 and capsys.readouterr().err == "interrupted\n"
    assert run_tool(closed_pipe) == 141 and sys.stdout.name == "/dev/null"
    with pytest.raises(SystemExit):  # a tool's own exit code passes through
        run_tool(lambda: sys.exit(1))


def test_recheck_eval_replays_an_evaluation_and_counts_the_episodes_that_differ(fake_run, tmp_path):
    import recheck_eval

    from bevnav.cli import main
    from bevnav.errors import BevnavError

    js = fake_run / "eval" / "square-p0.json"
    assert main(["eval", str(fake_run / "policy.pt"), "--world", "square", "--episodes", "4", "--num-envs", "2",
                 "--max-steps", "30", "--seed", "3", "--json", str(js)]) == 0
    assert recheck_eval.main([str(js), "--json", str(tmp_path / "r.json")]) == 0  # this code wrote it: all the same
    r = json.loads((tmp_path / "r.json").read_text())[0]
    assert (r["episodes"], r["identical"]) == (4, 4)
    report = json.loads(js.read_text())
    report["episodes"][1]["ret"] += 1.0  # as if another code had rounded one episode's return differently
    js.write_text(json.dumps(report))
    assert recheck_eval.main([str(js)]) == 1
    report["policy_step"] = 12345
    js.write_text(json.dumps(report))
    with pytest.raises(BevnavError, match="evaluated the policy of step 12345"):
        recheck_eval.recheck(js)
