"""`bevnav reproduce`: table specifications, the Ray runner end to end on a tiny config with 2
local workers, resuming without redoing finished runs, the Markdown report, and one-line errors."""

import dataclasses
import json
import re
import time

import pytest

from bevnav.errors import BevnavError
from bevnav.reproduce import ReproduceConfig, Row, RunSpec, Table, execute, get_table, plan, run_config, write_table
from bevnav.reproduce.cache import eval_paths
from bevnav.reproduce.jobs import eval_job, train_job
from bevnav.reproduce.runner import check_ray_address
from tests.net import port_answers, start_server, stop_server

PAPER = {"sr": 0.9, "velocity": 0.7, "spl": 0.8, "reward": 60.0}


def test_tables_share_runs_and_cover_the_paper():
    t1, t2, t3 = (get_table(f"table{i}") for i in (1, 2, 3))
    assert [r.name for r in t1.runs(1)] == ["bevnav-s0", "curl-b-s0", "dmcl-s0", "drq-b-s0", "sac-b-s0", "sac-p-s0"]
    assert len(t1.evaluations(3)) == 12 * 3  # the paper's 8 rows of (method, world); drq-b in both; 2 more lobby
    beyond = {(r.method, r.world, r.pedestrians) for t in (t1, t2) for r in t.rows if not r.in_paper}
    assert beyond == {(m, "lobby", n) for m in ("sac-b", "drq-b", "curl-b") for n in (0, 5, 10, 15, 20)} | {
        ("drq-b", "square", 0)}
    square = [r.method for r in t1.rows if r.world == "square"]
    assert square[-1] == "drq-b" and len(square) == 6  # after the paper's rows of its setting
    t3_beyond = {(r.world, r.pedestrians, r.k) for r in t3.rows if not r.in_paper}
    assert t3_beyond == {("lobby", n, k) for n in (5, 10, 15, 20) for k in (0, 1, 2, None)}  # K = 0..3 in crowds
    assert len(t1.runs(3)) == 6 * 3 and len(t3.runs(3)) == 4 * 3  # drq-b is the only row with runs of its own
    assert {(w, p) for _, w, p in t2.evaluations(1)} == {("lobby", n) for n in (5, 10, 15, 20)}
    names = {r.name for r in t3.runs(2)}
    assert "bevnav-s1" in names and "bevnav-k0-s1" in names and "bevnav-k3-s0" not in names  # K=3 is plain bevnav
    assert run_config(RunSpec("bevnav", 0, 0), ReproduceConfig()).sac.k == 0
    assert run_config(RunSpec("bevnav", 0), ReproduceConfig()).sac.k == 3
    with pytest.raises(BevnavError, match="unknown table 'table4'"):
        get_table("table4")


def test_the_beyond_paper_note_names_each_row_and_its_worlds():
    from bevnav.reproduce.report import beyond_paper_note

    t1, t3 = get_table("table1"), get_table("table3")
    assert "(drq-b in Square-World and Lobby-World; sac-b in Lobby-World; curl-b in Lobby-World)" in \
        beyond_paper_note(t1)
    assert "(bevnav K=0 in Lobby-World; bevnav K=1 in Lobby-World;" in beyond_paper_note(t3)
    assert beyond_paper_note(Table("t", "t", [Row("sac-b", "square", 0, PAPER)])) == ""


def test_all_tables_are_one_plan_with_shared_runs_once_and_seed_zero_of_everything_first():
    from bevnav.reproduce import merge_tables, select_tables

    tables = select_tables("all")
    assert [t.name for t in tables] == ["table1", "table2", "table3"]
    assert [t.name for t in select_tables("table3, table1")] == ["table1", "table3"]  # the paper's order
    both = merge_tables(tables)
    runs = both.runs(3)
    names = [r.name for r in runs]
    assert len(names) == len(set(names)) == 3 * 9  # 6 methods + K = 0, 1, 2; bevnav-s<i> once for 3 tables
    assert names[:9] == ["bevnav-s0", "bevnav-k0-s0", "bevnav-k1-s0", "bevnav-k2-s0",
                         "curl-b-s0", "dmcl-s0", "drq-b-s0", "sac-b-s0", "sac-p-s0"]  # seed 0 of everything first
    assert [r.seed for r in runs] == sorted(r.seed for r in runs)
    evals = both.evaluations(1)
    t2_methods = {r.method for r in tables[1].rows}
    # table 1's 12 rows, table 2's 4 crowds per method, table 3's K = 0, 1, 2 in Square-World and in the
    # 4 crowds (its K = 3 rows are table 1's and table 2's bevnav evaluations)
    assert len(evals) == len(set(evals)) == 12 + 4 * len(t2_methods) + 3 * 5 and len(t2_methods) == 6
    with pytest.raises(BevnavError, match="unknown table 'table9'"):
        select_tables("table1,table9")
    with pytest.raises(BevnavError, match="expected table1"):
        select_tables(" , ")


def test_a_plan_resumes_half_done_runs_before_starting_new_ones(tmp_path):
    rc = tiny(tmp_path, steps=120)
    train_job(run_config(RunSpec("sac-b", 1), tiny(tmp_path, steps=60)).to_dict())  # seed 1 stopped at 60
    table = Table("t", "t", [Row("drq-b", "square", 0, PAPER), Row("sac-b", "square", 0, PAPER)])
    p = plan(table, rc)
    assert [(s.name, state) for s, state in p.train] == [
        ("sac-b-s1", "resume"), ("drq-b-s0", "new"), ("sac-b-s0", "new"), ("drq-b-s1", "new")]


def test_ray_address_errors_are_one_line():
    with pytest.raises(BevnavError, match="expected HOST:PORT"):
        check_ray_address("nonsense")
    with pytest.raises(BevnavError, match="cannot reach a Ray cluster at 127.0.0.1:1"):
        check_ray_address("127.0.0.1:1", timeout=1.0)


def tiny(tmp_path, steps=120) -> ReproduceConfig:
    return ReproduceConfig(
        out=str(tmp_path / "runs"), seeds=2, steps=steps, episodes=2, eval_envs=2, eval_max_steps=40,
        train={"num_envs": 2, "threads": 1, "warmup": 40, "updates_per_step": 0.5, "eval_every": 10**9,
               "checkpoint_every": 60, "save_buffer": False, "buffer_size": 1000, "max_steps": 40,
               "log_every": 60, "velocity_weight": 0.5},
        sac={"hidden_dim": 32, "batch_size": 16})


def mtimes(run_dir):
    return {p.name: p.stat().st_mtime_ns for p in sorted(run_dir.rglob("*")) if p.is_file()}


def test_ray_runner_resumes_without_redoing_finished_runs(tmp_path):
    pytest.importorskip("ray")
    table = Table("tiny", "tiny table", [Row("sac-b", "square", 0, PAPER), Row("sac-b", "lobby", 2, PAPER)])
    rc = tiny(tmp_path)
    # an earlier, interrupted reproduce: seed 0 trained and evaluated in the square only,
    # seed 1 stopped at step 60
    train_job(run_config(RunSpec("sac-b", 0), rc).to_dict())
    eval_job(f"{rc.out}/sac-b-s0", "square", 0, dataclasses.asdict(rc))
    train_job(run_config(RunSpec("sac-b", 1), tiny(tmp_path, steps=60)).to_dict())

    p = plan(table, rc)
    assert p.train == [(RunSpec("sac-b", 1), "resume")]
    assert [(s.seed, w) for s, w, _ in p.evaluate] == [(0, "lobby"), (1, "lobby"), (1, "square")]
    assert p.done_runs == [RunSpec("sac-b", 0)] and len(p.done_evals) == 1
    before = mtimes(tmp_path / "runs" / "sac-b-s0")

    results = execute(p, rc, executor="ray", num_cpus=1, log=lambda *_: None)

    jobs = [(r["job"], r["run"], r.get("setting")) for r in results]
    assert sorted(jobs) == [("eval", "sac-b-s0", "lobby-p2"), ("eval", "sac-b-s1", "lobby-p2"),
                            ("eval", "sac-b-s1", "square-p0"), ("train", "sac-b-s1", None)]
    # a run's evaluations follow its training in the same task, never queued behind other jobs
    i = jobs.index(("train", "sac-b-s1", None))
    assert [j[1] for j in jobs[i:i + 3]] == ["sac-b-s1"] * 3
    after = mtimes(tmp_path / "runs" / "sac-b-s0")
    assert {k: after[k] for k in before} == before  # the finished run: nothing rewritten, the lobby added
    assert set(after) - set(before) == {"lobby-p2.json", "lobby-p2.png"}
    done = json.loads((tmp_path / "runs" / "sac-b-s1" / "done.json").read_text())
    assert done["step"] >= 120
    for world, peds in (("square", 0), ("lobby", 2)):
        js, png = eval_paths(tmp_path / "runs" / "sac-b-s1", world, peds)
        report = json.loads(js.read_text())
        assert report["policy_step"] == done["step"] and report["num_episodes"] == 2 and png.exists()
        assert report["wall_s"] > 0  # for the dry run's estimate of evaluations
    again = plan(table, rc)
    assert not again.train and not again.evaluate

    md = write_table(table, rc, tmp_path / "results", "bevnav reproduce tiny").read_text()
    assert "- `sac-b-s0`: finished at 0.12k steps" in md and "- `sac-b-s1`: finished at 0.12k steps" in md
    from bevnav.machine import eval_code

    # 2 rows x 2 seeds, one evaluation code: this copy's
    assert re.search(rf"Every evaluation ran with one evaluation code .*: `{eval_code()}` \(4[;)]", md)
    results = md[:md.index("\n## ")]  # the results table, before the report's sections
    lines = [line for line in results.splitlines() if line.startswith(("| square", "| lobby"))]
    rows = [line for line in lines if "goal-seeker" not in line]
    assert "## How episodes end" in md and (tmp_path / "results" / "tiny" / "endings.png").exists()
    assert len(rows) == 2 and all("| 2 | 120 |" in r for r in rows)  # both seeds found, at 120 steps
    assert "0.90" in rows[0] and "60.0" in rows[0]  # the paper's numbers beside ours
    assert (tmp_path / "results" / "tiny" / "curves.png").exists()
    assert (tmp_path / "results" / "tiny" / "curves_by_method.png").exists() and "curves_by_method.png" in md
    assert "### How fast they learn" in md and "| sac-b | – | – | – | – | – | – |" in md  # no periodic evaluations
    # the scripted floor: one row per setting, evaluated once on the same episode set, then cached
    floors = [line for line in lines if "goal-seeker" in line]
    assert [f.split("|")[1].strip() for f in floors] == ["lobby", "square"]
    floor_json, _ = eval_paths(tmp_path / "runs" / "goal-seeker", "square", 0)
    assert json.loads(floor_json.read_text())["num_episodes"] == 2
    stamp = floor_json.stat().st_mtime_ns
    write_table(table, rc, tmp_path / "results", "bevnav reproduce tiny")
    assert floor_json.stat().st_mtime_ns == stamp


def test_a_run_trained_with_another_config_is_refused(tmp_path):
    rc = tiny(tmp_path, steps=40)
    train_job(run_config(RunSpec("sac-b", 0), rc).to_dict())
    other = dataclasses.replace(rc, sac={"hidden_dim": 64, "batch_size": 16})
    with pytest.raises(BevnavError, match="hidden_dim|sac"):
        plan(Table("t", "t", [Row("sac-b", "square", 0, PAPER)]), dataclasses.replace(other, seeds=1))


@pytest.mark.parametrize("argv, message", [
    (["reproduce", "table7"], "unknown table 'table7'"),
    (["reproduce", "table1,table7"], "unknown table 'table7'"),
    (["reproduce", "table3", "--methods", "drq-b"], "table3 has no rows for drq-b"),
    (["reproduce", "table1", "--methods", "sac-x"], "unknown method 'sac-x'"),
    (["reproduce", "table1", "--seeds", "1", "--ray-address", "127.0.0.1:1"], "cannot reach a Ray cluster"),
    # --eval-only with no finished run has nothing to run: the address it was given is checked all the same
    (["reproduce", "table1", "--seeds", "1", "--eval-only", "--ray-address", "127.0.0.1:1"],
     "cannot reach a Ray cluster"),
])
def test_reproduce_cli_errors_are_one_line(argv, message, tmp_path, capsys):
    from bevnav.cli import main

    assert main([*argv, "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_seed_interval_and_cell_format_by_hand():
    from bevnav.reproduce.cells import format_cell, seed_interval

    mean, half = seed_interval([0.8, 0.9, 1.0])
    assert mean == pytest.approx(0.9) and half == pytest.approx(4.302653 * 0.1 / 3 ** 0.5, rel=1e-5)
    assert format_cell(mean, half, 2) == "0.90 ± 0.25"
    # few seeds: each one's value too
    assert format_cell(mean, half, 2, [0.8, 0.9, 1.0]) == "0.90 ± 0.25 (0.80, 0.90, 1.00)"
    assert format_cell(mean, half, 2, [0.9] * 6) == "0.90 ± 0.25"
    assert format_cell(0.0, (0.0, 0.66), 2) == "0.00 [0.00, 0.66]"  # one seed: its episode interval
    assert format_cell(float("nan"), float("nan"), 2) == "–"


def test_an_evaluation_on_an_older_episode_set_definition_is_not_reused():
    from bevnav.evaluate import EPISODE_SET_VERSION
    from bevnav.reproduce.cache import same_episode_set
    from bevnav.reproduce.config import ReproduceConfig

    rc = ReproduceConfig()
    report = {"num_episodes": rc.episodes, "episodes_seed": rc.episode_seed, "num_envs": rc.eval_envs,
              "max_steps": rc.eval_max_steps, "episode_set_version": EPISODE_SET_VERSION}
    assert same_episode_set(report, rc)
    assert not same_episode_set({k: v for k, v in report.items() if k != "episode_set_version"}, rc)  # version 1
    assert not same_episode_set(dict(report, episodes_seed=rc.episode_seed + 1), rc)


def test_code_line_names_each_evaluation_code_of_a_tables_evaluations_with_its_commits():
    from bevnav.reproduce.report import code_line

    assert code_line([{}, {}]) == ""
    a, b = ({"eval_code": "aaaaaaaaaaaa", "code": f"bevnav 0.1.0 git {c * 12}"} for c in "12")
    evals = [{0: a, 1: {}}, {0: b}, {0: {"eval_code": "bbbbbbbbbbbb"}, 1: {"code": "bevnav 0.1.0 git 3333+dirty"}}]
    line = code_line(evals)
    assert line.startswith("The evaluations ran with 4 versions of the evaluation code") and "not known (1)" in line
    assert "`aaaaaaaaaaaa` (2; commits 1111111, 2222222), " in line and "`bbbbbbbbbbbb` (1)" in line
    assert "not recorded (1)" in line and "--same-code" in line
    assert code_line([{0: a, 1: b}]).startswith("Every evaluation ran with one evaluation code")  # two commits, one code
    assert code_line([{0: {}}]).startswith("No evaluation here recorded its code version")


def test_same_code_redoes_the_evaluations_another_evaluation_code_wrote(tmp_path):
    import torch

    from bevnav.evaluate import EPISODE_SET_VERSION
    from bevnav.machine import eval_code
    from bevnav.reproduce.cache import eval_done, eval_paths
    from bevnav.reproduce.config import ReproduceConfig

    rc = ReproduceConfig()
    run = tmp_path / "sac-b-s0"
    (run / "eval").mkdir(parents=True)
    (run / "done.json").write_text(json.dumps({"step": 1000}))
    path, _ = eval_paths(run, "square", 0, rc.collision)
    report = {"policy_step": 1000, "num_episodes": rc.episodes, "episodes_seed": rc.episode_seed,
              "num_envs": rc.eval_envs, "max_steps": rc.eval_max_steps, "episode_set_version": EPISODE_SET_VERSION}
    strict = ReproduceConfig(same_code=True)
    for extra, reused_strict in (({}, False), ({"code": "bevnav 0.0.9 git 0123456789ab"}, False),
                                 ({"eval_code": "000000000000"}, False),
                                 ({"eval_code": eval_code(), "torch": "0.0.1"}, False),  # another torch
                                 ({"eval_code": eval_code(), "code": "bevnav 0.0.9 git 0123456789ab"}, True),
                                 ({"eval_code": eval_code(), "torch": torch.__version__}, True)):
        path.write_text(json.dumps({**report, **extra}))
        assert eval_done(run, "square", 0, rc)  # by default any code version's evaluation is reused
        assert eval_done(run, "square", 0, strict) == reused_strict, extra


def test_a_redone_evaluation_records_what_it_replaced_and_the_table_says_what_the_redo_moved(tmp_path):
    from bevnav.evaluate import EPISODE_SET_VERSION
    from bevnav.reproduce.report import code_line
    from bevnav.reproduce.config import ReproduceConfig
    from bevnav.reproduce.jobs import replaced_report
    from bevnav.reproduce.runner import _replaced_note

    rc = ReproduceConfig(episodes=3)
    ending = lambda success, steps: {"success": success, "collision": not success, "timeout": False,
                                      "steps": steps, "ret": 1.0}
    old = {"policy_step": 1000, "num_episodes": 3, "episodes_seed": rc.episode_seed, "num_envs": rc.eval_envs,
           "max_steps": rc.eval_max_steps, "episode_set_version": EPISODE_SET_VERSION, "eval_code": "000000000000",
           "metrics": {"sr": 2 / 3}, "episodes": [ending(True, 50), ending(False, 20), ending(True, 70)]}
    new = {**old, "eval_code": "111111111111", "metrics": {"sr": 1 / 3},
           "episodes": [ending(True, 50), ending(False, 20), ending(False, 71)]}  # the last one ends otherwise
    path = tmp_path / "square-p0.json"
    assert replaced_report(path, new, rc) is None  # nothing there yet
    path.write_text(json.dumps(old))
    was = replaced_report(path, new, rc)
    assert was == {"eval_code": "000000000000", "sr": 2 / 3, "episodes_changed": 1}
    assert _replaced_note({"replaced": was}) == " (replaces eval code 000000000000's SR 0.67: 1 episode ends otherwise)"
    assert _replaced_note({}) == ""
    assert replaced_report(path, {**new, "policy_step": 2000}, rc) is None  # a later policy: not a redo
    assert replaced_report(path, new, ReproduceConfig(episodes=100)) is None  # another episode set
    path.write_text('{"policy_step": 10')  # cut short
    assert replaced_report(path, new, rc) is None

    redone = {**new, "replaced": was}
    same = {**new, "replaced": {**was, "eval_code": "111111111111"}}  # redone by the same code: not counted
    line = code_line([{0: redone, 1: same}, {0: {"eval_code": "111111111111", "episodes": []}}])
    assert line.endswith("(3). 1 of them redid an evaluation of another code: 1 of their 3 episodes ends otherwise.")


def test_the_scripted_floor_is_redone_for_another_evaluation_code_only_with_same_code(tmp_path):
    from bevnav.machine import eval_code
    from bevnav.reproduce.jobs import floor_eval

    rc = tiny(tmp_path)
    first = floor_eval("square", 0, rc)
    path, _ = eval_paths(tmp_path / "runs" / "goal-seeker", "square", 0)
    assert first["wall_s"] > 0 and "replaced" not in first
    path.write_text(json.dumps({**first, "eval_code": "000000000000"}))  # as if an older code wrote it
    assert floor_eval("square", 0, rc)["eval_code"] == "000000000000"  # kept by default
    redone = floor_eval("square", 0, dataclasses.replace(rc, same_code=True))
    assert redone["eval_code"] == eval_code() == json.loads(path.read_text())["eval_code"]
    # the same scripted driver on the same episodes: nothing moves
    assert redone["replaced"] == {"eval_code": "000000000000", "sr": first["metrics"]["sr"], "episodes_changed": 0}


def test_eval_code_changes_with_the_simulator_and_agent_not_with_the_reports_and_names_a_commit_alike(tmp_path):
    import pathlib
    import shutil
    import subprocess

    import bevnav
    from bevnav.machine import EVAL_CODE, eval_code, eval_code_at
    from bevnav.reproduce.cache import report_eval_code

    root = pathlib.Path(bevnav.__file__).resolve().parent.parent
    shutil.copytree(root / "bevnav", tmp_path / "bevnav", ignore=shutil.ignore_patterns("__pycache__", "*.pt"))
    here = eval_code.__wrapped__(str(tmp_path))
    assert here == eval_code()  # the copy's files are this checkout's
    (tmp_path / "bevnav" / "reproduce" / "report.py").write_text("# a report change\n")
    (tmp_path / "bevnav" / "notes.md").write_text("docs")
    assert eval_code.__wrapped__(str(tmp_path)) == here
    with open(tmp_path / "bevnav" / "rl" / "sac.py", "a") as f:
        f.write("\n# an agent change\n")
    assert eval_code.__wrapped__(str(tmp_path)) != here
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True)
    dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--", *EVAL_CODE],
                           capture_output=True, text=True)
    if (root / ".git").exists() and head.returncode == 0 and not dirty.stdout.strip():
        commit = head.stdout.strip()
        assert eval_code_at(commit) == here  # git's blob ids, computed here the same way
        assert report_eval_code({"code": f"bevnav 0.1.0 git {commit[:12]}"}) == here  # an older report: by its commit
    assert report_eval_code({"code": "bevnav 0.1.0 git 0123456789ab+dirty"}) is None
    assert eval_code_at("no-such-commit") is None


@pytest.mark.parametrize("executor", ["ray", "serial"])
def test_ctrl_c_during_a_reproduce_leaves_each_running_training_checkpointed(tmp_path, executor):
    if executor == "ray":
        pytest.importorskip("ray")
    import os
    import signal
    import threading
    import time

    from bevnav.runs import load_checkpoint

    table = Table("tiny", "tiny table", [Row("sac-b", "square", 0, PAPER)])
    rc = dataclasses.replace(tiny(tmp_path, steps=10**6), seeds=1)
    rc.train["checkpoint_every"] = 10**9  # the only checkpoint is the one Ctrl-C writes
    run = tmp_path / "runs" / "sac-b-s0"

    began = threading.Event()

    stopped = threading.Event()

    def ctrl_c_once_training_logs():
        # up to 10 min: on a loaded machine a Ray worker's start (torch import) and two episodes
        # can take minutes, and a Ctrl-C before the training began leaves no checkpoint (the
        # likely cause of one failure, in a full suite run beside two trainings, with 2 min here)
        for _ in range(3000):
            if (run / "train.csv").exists() and len((run / "train.csv").read_text().splitlines()) > 2:
                began.set()
                break
            time.sleep(0.2)
        # again every 30 s until the reproduce answers, so that a lost SIGINT fails the test
        # instead of hanging it (once is what a user does; none comes during the cleanup)
        for _ in range(10):
            os.kill(os.getpid(), signal.SIGINT)
            if stopped.wait(30.0):
                break

    old_handler = signal.signal(signal.SIGINT, signal.default_int_handler)  # Python's own Ctrl-C
    threading.Thread(target=ctrl_c_once_training_logs, daemon=True).start()
    try:
        with pytest.raises(KeyboardInterrupt):
            execute(plan(table, rc), rc, executor=executor, num_cpus=1,
                    log=lambda line: stopped.set() if line.startswith("interrupted") else None)
    finally:
        stopped.set()
        signal.signal(signal.SIGINT, old_handler)
    assert began.is_set(), "the training never logged two episodes in 10 minutes"
    assert load_checkpoint(run / "checkpoint.pt")["step"] > 0 and not (run / "done.json").exists()
    assert plan(table, rc).train == [(RunSpec("sac-b", 0), "resume")]


def test_wait_for_unlock_returns_once_the_trainings_have_let_go_of_their_runs(tmp_path):
    import threading

    from bevnav.runlock import run_lock, wait_for_unlock

    held, free = tmp_path / "held", tmp_path / "free"
    held.mkdir(), free.mkdir()
    release = threading.Event()

    def train_a_while():  # a training holding its run's lock until it has written its checkpoint
        with run_lock(held):
            release.wait(10)

    t = threading.Thread(target=train_a_while)
    t.start()
    time.sleep(0.2)
    assert wait_for_unlock([held, free], timeout=0.3) == [held]  # still training: reported, not waited for ever
    threading.Timer(0.5, release.set).start()
    t0 = time.monotonic()
    assert wait_for_unlock([held, free], timeout=10) == []
    assert time.monotonic() - t0 >= 0.4
    t.join()


def test_progress_line_gives_each_trainings_step_and_eta(tmp_path):
    from bevnav.reproduce.cache import logged_step
    from bevnav.reproduce.runner import Progress
    from bevnav.runlock import run_lock

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    (a / "losses.csv").write_text("step,updates\n1000,0\n2000,500\n")
    (b / "losses.csv").write_text("step,updates\n")
    assert logged_step(a) == 2000 and logged_step(b) is None and logged_step(tmp_path / "c") is None
    prog = Progress({"a": (a, 10_000), "b": (b, 10_000)})
    assert prog.line(["a", "b"], now=0.0) == "progress: a 2.0k/10k, 1 queued"  # Ray has not started b
    with run_lock(b):  # b's training has begun, before its first log row
        assert prog.line(["b"], now=0.0) == "progress: b starting"
    with (a / "losses.csv").open("a") as f:
        f.write("4000,1500\n")
    assert prog.line(["a"], now=3600.0) == "progress: a 4.0k/10k (ETA 3.0 h)"  # 2k steps an hour, 6k to go


@pytest.mark.parametrize("executor", ["serial", "ray"])
def test_a_reproduce_logs_progress_while_a_run_trains(tmp_path, executor):
    if executor == "ray":
        pytest.importorskip("ray")
    table = Table("tiny", "tiny table", [Row("sac-b", "square", 0, PAPER)])
    rc = dataclasses.replace(tiny(tmp_path, steps=600), seeds=1)
    lines = []
    execute(plan(table, rc), rc, executor=executor, num_cpus=1, log=lines.append, progress_every=0.2)
    progress = [line for line in lines if line.startswith("progress: ")]
    assert any(line.startswith("progress: sac-b-s0 0.") and "k/0.6k" in line for line in progress), lines
    n = len(lines)
    time.sleep(0.5)
    assert len(lines) == n  # the ticks stopped with the job


def test_footprint_evaluations_sit_beside_the_disc_ones_and_reuse_the_trained_runs(tmp_path):
    table = Table("tiny", "tiny table", [Row("sac-b", "square", 0, PAPER)])
    rc = dataclasses.replace(tiny(tmp_path), seeds=1)
    execute(plan(table, rc), rc, executor="serial", log=lambda *_: None)
    fp = dataclasses.replace(rc, collision="footprint")
    p = plan(table, fp)
    assert not p.train and [(s.name, w) for s, w, _ in p.evaluate] == [("sac-b-s0", "square")]  # only the eval
    results = execute(p, fp, executor="serial", log=lambda *_: None)
    assert [r["job"] for r in results] == ["eval"]
    disc_js, _ = eval_paths(tmp_path / "runs" / "sac-b-s0", "square", 0)
    fp_js, _ = eval_paths(tmp_path / "runs" / "sac-b-s0", "square", 0, "footprint")
    assert fp_js.name == "square-p0-footprint.json" and disc_js.exists()
    assert json.loads(fp_js.read_text())["collision_model"] == "footprint"
    assert not plan(table, fp).evaluate and not plan(table, rc).evaluate  # both cached, neither redone
    md = write_table(table, fp, tmp_path / "results", "bevnav reproduce tiny --collision footprint")
    assert md.name == "tiny-footprint.md" and "P3-DX's own" in md.read_text()


@pytest.fixture
def lock_from_another_process():
    """Hold run_lock(dir) in a child process; yields (start(dir) -> pid, crash())."""
    import signal
    import subprocess
    import sys

    procs = []

    def start(run_dir):
        code = ("import sys, time\nfrom bevnav.runlock import run_lock\n"
                "with run_lock(sys.argv[1]):\n    print('locked', flush=True)\n    time.sleep(120)\n")
        proc = subprocess.Popen([sys.executable, "-c", code, str(run_dir)], stdout=subprocess.PIPE, text=True)
        procs.append(proc)
        assert proc.stdout.readline().strip() == "locked"
        return proc.pid

    def crash():
        for proc in procs:
            proc.send_signal(signal.SIGKILL)  # no cleanup: the kernel releases the flock
            proc.wait()

    yield start, crash
    crash()


def test_a_run_another_process_trains_is_refused_by_train_and_skipped_by_reproduce(
        tmp_path, lock_from_another_process, capsys):
    from bevnav.cli import main
    from bevnav.runlock import lock_holder
    from bevnav.train import train

    start, crash = lock_from_another_process
    table = Table("tiny", "tiny table", [Row("sac-b", "square", 0, PAPER)])
    rc = tiny(tmp_path, steps=40)
    train_job(run_config(RunSpec("sac-b", 0), tiny(tmp_path, steps=20)).to_dict())  # seed 0: started, unfinished
    run = tmp_path / "runs" / "sac-b-s0"
    assert lock_holder(run) is None
    pid = start(run)
    assert lock_holder(run) == pid

    with pytest.raises(BevnavError, match=f"pid {pid}.*is training this run"):
        train(run_config(RunSpec("sac-b", 0), rc), resume=True)
    assert main(["train", "--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"another process (pid {pid}) is training this run" in err[0]

    p = plan(table, rc)
    assert p.busy == [(RunSpec("sac-b", 0), pid)] and [s.seed for s, _ in p.train] == [1]
    assert [s.seed for s, _, _ in p.evaluate] == [1]  # seed 0's evaluation waits for its training
    assert "1 busy" in p.summary()

    crash()  # a holder that dies without cleaning up leaves the file, not the lock
    assert (run / ".lock").exists() and lock_holder(run) is None
    assert plan(table, rc).train[0] == (RunSpec("sac-b", 0), "resume")


def test_a_run_taken_by_another_process_after_the_plan_is_busy_not_a_failure(tmp_path, lock_from_another_process):
    start, _ = lock_from_another_process
    table = Table("tiny", "tiny table", [Row("sac-b", "square", 0, PAPER)])
    rc = dataclasses.replace(tiny(tmp_path, steps=40), seeds=1)
    train_job(run_config(RunSpec("sac-b", 0), tiny(tmp_path, steps=20)).to_dict())  # started, unfinished
    p = plan(table, rc)
    assert p.train == [(RunSpec("sac-b", 0), "resume")] and not p.busy
    start(tmp_path / "runs" / "sac-b-s0")  # another reproduce takes it before this one gets to it
    logs = []
    assert execute(p, rc, executor="serial", log=logs.append) == []  # no JobsFailed
    assert any(line.startswith("busy: train job sac-b-s0: ") for line in logs)
    assert not any(line.startswith("failed") for line in logs)


def _no_interval(line: str) -> str:
    """A paired-comparison row without the bootstrap interval of its difference (tested in test_compare)."""
    return re.sub(r" \[[^\]]*\]", "", line)


def test_paired_comparisons_pool_the_seeds_both_methods_have(tmp_path):
    from bevnav.reproduce.report import paired_lines, table_reports

    rc = dataclasses.replace(tiny(tmp_path), seeds=3)
    table = Table("tiny", "tiny", [Row("bevnav", "square", 0, PAPER), Row("sac-b", "square", 0, PAPER),
                                   Row("bevnav", "lobby", 0, PAPER)])
    goals = [[i, 0.0] for i in range(4)]

    def report(run, successes):
        js, _ = eval_paths(tmp_path / "runs" / run, "square", 0)
        js.parent.mkdir(parents=True, exist_ok=True)
        js.write_text(json.dumps({"episodes": [{"goal": g, "success": s} for g, s in zip(goals, successes)]}))

    assert paired_lines(table, table_reports(table, rc)) == []  # nothing evaluated yet
    report("bevnav-s0", [1, 1, 1, 0])
    report("sac-b-s0", [1, 0, 0, 0])
    report("bevnav-s1", [1, 1, 0, 0])
    report("sac-b-s2", [1, 1, 1, 1])  # no bevnav seed 2: not paired
    report("bevnav-s9", [0, 0, 0, 0])  # outside the seeds asked for: ignored
    lines = paired_lines(table, table_reports(table, rc))
    rows = [_no_interval(line) for line in lines if line.startswith("| square")]
    assert rows == ["| square | 0 | bevnav vs sac-b | 0 | 4 | 2 | 0 | 0.75 | 0.25 | +0.50 | 0.5 |"]
    report("sac-b-s1", [0, 0, 0, 0])
    rows = [_no_interval(line) for line in paired_lines(table, table_reports(table, rc)) if line.startswith("| square")]
    assert rows == ["| square | 0 | bevnav vs sac-b | 0, 1 | 8 | 4 | 0 | 0.62 | 0.12 | +0.50 | 0.125 |"]


def test_paired_comparisons_pool_the_crowd_sizes_a_pair_met_in(tmp_path):
    from bevnav.reproduce.report import paired_lines, table_reports

    rc = dataclasses.replace(tiny(tmp_path), seeds=2)
    table = Table("tiny", "tiny", [Row(m, "lobby", p, PAPER) for p in (5, 10) for m in ("bevnav", "sac-b")])
    goals = [[i, 0.0] for i in range(4)]

    def report(run, peds, successes):
        js, _ = eval_paths(tmp_path / "runs" / run, "lobby", peds)
        js.parent.mkdir(parents=True, exist_ok=True)
        js.write_text(json.dumps({"episodes": [{"goal": g, "success": s} for g, s in zip(goals, successes)]}))

    report("bevnav-s0", 5, [1, 1, 1, 0])
    report("sac-b-s0", 5, [1, 0, 0, 0])
    report("bevnav-s1", 10, [1, 1, 0, 0])
    report("sac-b-s1", 10, [0, 0, 0, 1])
    lines = [_no_interval(line) for line in paired_lines(table, table_reports(table, rc))]
    assert "| lobby | 5 | bevnav vs sac-b | 0 | 4 | 2 | 0 | 0.75 | 0.25 | +0.50 | 0.5 |" in lines
    assert "| lobby | 10 | bevnav vs sac-b | 1 | 4 | 2 | 1 | 0.50 | 0.25 | +0.25 | 1 |" in lines
    # both crowd sizes, their seeds' episodes together: 4 against 1 of 8
    assert lines[-1] == "| lobby | 5/10 pooled | bevnav vs sac-b | 0, 1 | 8 | 4 | 1 | 0.62 | 0.25 | +0.38 | 0.375 |"


def test_reproduce_joins_a_ray_cluster_started_with_token_authentication(tmp_path):
    """A head from `ray start` that requires a token (Ray >= 2.59 turns that on once
    ~/.ray/auth_token exists); the client has the token but no RAY_AUTH_MODE, as a user who
    copied the token would. Then, beside that cluster, a reproduce without --ray-address starts
    a Ray of its own. The client runs in a process of its own (Ray reads its auth mode once per
    process)."""
    pytest.importorskip("ray")
    import os
    import pathlib
    import subprocess
    import sys

    token = "bevnav-test-token-0123456789abcdef0123456789abcdef"
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env["HOME"] = str(tmp_path / "home")  # no ~/.ray/auth_token of this machine's
    head_env = dict(env, RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=token)
    ray_bin = pathlib.Path(sys.executable).with_name("ray")

    def head_command(port, agent_port, client_port):
        return [str(ray_bin), "start", "--head", "--block", f"--port={port}", "--num-cpus=1", "--include-dashboard=false",
                "--disable-usage-stats", f"--dashboard-agent-listen-port={agent_port}", f"--ray-client-server-port={client_port}"]

    head, (port, _, _) = start_server(head_command, lambda port, *_: port_answers(port), log_path=tmp_path / "head.log",
                                      env=head_env, ports=3)
    try:
        client = f"""
import dataclasses, json, sys
sys.path.insert(0, {str(pathlib.Path(__file__).parents[1])!r})
from tests.test_reproduce import PAPER, tiny
from bevnav.reproduce import Row, Table, execute, plan
import pathlib
rc = dataclasses.replace(tiny(pathlib.Path({str(tmp_path)!r}), steps=60), seeds=1)
table = Table("tiny", "tiny", [Row("sac-b", "square", 0, PAPER)])
res = execute(plan(table, rc), rc, executor="ray", ray_address="127.0.0.1:{port}", log=lambda *_: None)
# without --ray-address: a Ray of its own beside the running cluster (ray.init() would join it)
table = Table("tiny", "tiny", [Row("sac-b", "square", 0, PAPER), Row("sac-b", "lobby", 0, PAPER)])
res += execute(plan(table, rc), rc, executor="ray", num_cpus=1, log=lambda *_: None)
print(json.dumps([[r["job"], r["run"], r.get("setting")] for r in res]))
"""
        res = subprocess.run([sys.executable, "-c", client], env=dict(env, RAY_AUTH_TOKEN=token),
                             capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr[-3000:]
        assert json.loads(res.stdout.strip().splitlines()[-1]) == [
            ["train", "sac-b-s0", None], ["eval", "sac-b-s0", "square-p0"], ["eval", "sac-b-s0", "lobby-p0"]]
        assert json.loads((tmp_path / "runs" / "sac-b-s0" / "done.json").read_text())["step"] >= 60
    finally:
        # SIGTERM to `ray start --block` alone: it drains the node and stops what it started (a
        # SIGTERM to its whole group stops the GCS first, and the drain waits 30 s for it)
        stop_server(head)


def test_reproduce_all_report_only_writes_each_table(tmp_path, capsys):
    from bevnav.cli import main

    argv = ["reproduce", "all", "--report-only", "--seeds", "1", "--episodes", "2", "--methods", "bevnav",
            "--out", str(tmp_path / "runs"), "--results", str(tmp_path / "results")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith("bevnav reproduce table1+table2+table3: 4 runs to train")  # bevnav, K = 0, 1, 2
    for name in ("table1", "table2", "table3"):
        md = (tmp_path / "results" / f"{name}.md").read_text()
        assert f"wrote {tmp_path / 'results' / name}.md" in out
        # the whole table's command, and every row: --methods chose what to train, not what to report
        assert f"`bevnav reproduce all --seeds 1 --episodes 2 --out {tmp_path / 'runs'}" in md and "--methods" not in md
    table1 = (tmp_path / "results" / "table1.md").read_text()
    assert "| square | 0 | sac-b | 0 | – |" in table1 and "| lobby | 0 | dmcl | 0 | – |" in table1
    runs = table1[table1.index("## Runs"):]
    assert "- `bevnav-s0`: not started" in runs and "- `sac-p-s0`: not started" in runs
    k_rows = [line.split("|")[4].strip() for line in (tmp_path / "results" / "table3.md").read_text().splitlines()
              if line.startswith("| square | 0 | bevnav")]
    assert k_rows == ["0", "1", "2", "3"]
    # every table: the README's summary too, with nothing evaluated but the scripted floor
    summary = (tmp_path / "results" / "summary.md").read_text()
    assert f"wrote {tmp_path / 'results' / 'summary.md'}" in out
    table = summary[summary.index("<!-- results table -->"):summary.index("<!-- end of results table -->")].splitlines()
    assert len(table) == 4 and table[3].startswith("| Square-World / Lobby-World | goal-seeker (floor) | – | ")
    def block(name):
        return summary[summary.index(f"<!-- {name} -->"):summary.index(f"<!-- end of {name} -->")].splitlines()[1:]

    assert len(block("aggregate table")) == 2  # header only: no runs yet
    assert len(block("paired table")) == 2
    compute = block("compute table")  # no run has logged: the header, then the plan's lines
    assert len(compute) == 5 and compute[3].startswith("`plan: ") and compute[4].startswith("`training: ")
    assert (tmp_path / "results" / "aggregate.png").exists()


def test_reports_go_beside_a_trials_own_runs_and_to_docs_results_for_the_default_ones(tmp_path, monkeypatch, capsys):
    from bevnav.cli import main
    from bevnav.commands.reproduce import results_dir

    monkeypatch.chdir(tmp_path)  # the defaults are relative: nothing here may touch the repo's docs/results
    assert results_dir("runs/reproduce") == results_dir(str(tmp_path / "runs" / "reproduce")) == "docs/results"
    assert results_dir("trial") == "trial/results"
    assert main(["reproduce", "table1", "--report-only", "--seeds", "1", "--episodes", "2", "--out", "trial"]) == 0
    assert (tmp_path / "trial" / "results" / "table1.md").exists() and not (tmp_path / "docs").exists()
    assert "wrote trial/results/table1.md" in capsys.readouterr().out


def test_eval_only_keeps_the_evaluations_of_finished_runs_alone(tmp_path, capsys):
    from bevnav.cli import main
    from bevnav.reproduce.runner import Plan

    a, b = RunSpec("bevnav", 0), RunSpec("sac-b", 0)
    p = Plan(train=[(a, "new")], evaluate=[(a, "square", 0), (b, "lobby", 0), (b, "square", 0)],
             done_runs=[b], done_evals=[])
    only = p.evaluations_only()
    assert only.train == [] and only.evaluate == [(b, "lobby", 0), (b, "square", 0)] and only.done_runs == [b]
    argv = ["reproduce", "table1", "--seeds", "1", "--eval-only", "--dry-run", "--out", str(tmp_path / "runs")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith("bevnav reproduce table1: 0 runs to train (0 new, 0 resumed), 0 done; 0 evaluations to run")
    assert "training:" not in out and "plan:" not in out  # no training estimate for evaluations alone


def test_reproduce_trains_with_bevnav_trains_default_recipe():
    from bevnav.runs import RECIPES

    rc = ReproduceConfig()
    tuned = RECIPES["tuned"]
    assert {k: rc.train[k] for k in tuned["train"]} == tuned["train"]
    assert {k: rc.sac[k] for k in tuned["sac"]} == tuned["sac"]
    # the dataclass defaults the recipe leaves: 4 envs, 0.5 updates per env step, 1-step returns
    assert (rc.train["num_envs"], rc.train["updates_per_step"], rc.sac.get("n_step", 1)) == (4, 0.5, 1)


def table1_sac_b_argv(tmp_path) -> list[str]:
    """A serial reproduce of Table 1's sac-b row, one seed, long enough that only a limit stops it."""
    return ["reproduce", "table1", "--methods", "sac-b", "--seeds", "1", "--steps", "100000", "--num-envs", "2",
            "--serial", "--out", str(tmp_path / "runs"), "--results", str(tmp_path / "results")]


def test_reproduce_time_limit_stops_the_training_with_its_checkpoint_and_exit_code_124(tmp_path, capsys):
    from bevnav.cli import main

    argv = table1_sac_b_argv(tmp_path)
    assert main([*argv, "--time-limit", str(15 / 3600)]) == 124  # room for setting up on a busy machine
    assert "bevnav reproduce: time limit of" in capsys.readouterr().out
    run = tmp_path / "runs" / "sac-b-s0"
    assert (run / "checkpoint.pt").exists() and not (run / "done.json").exists()
    assert not (tmp_path / "results").exists()  # no report from a stopped reproduce
    assert main([*argv, "--dry-run"]) == 0
    out = capsys.readouterr().out
    *_, training, evaluations = out.splitlines()
    assert "train sac-b-s0 (resume" in out and training.startswith("training: ")  # the estimates
    assert evaluations.startswith("evaluations: 2 to run; none ")  # the square and the lobby, none logged yet


def test_a_closed_stdout_ends_the_command_without_a_traceback(tmp_path):
    import subprocess
    import sys

    # 100 seeds: ~90 KB of plan, more than a pipe holds (64 KiB), so the write must meet the closed
    # pipe; with 3 seeds (3 KB) the whole output could be written before head exits (exit 0, a race)
    cmd = (f"{sys.executable} -m bevnav.cli reproduce all --seeds 100 --dry-run --out {tmp_path / 'runs'} | head -1; "
           "exit ${PIPESTATUS[0]}")
    res = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=120)
    assert res.stdout.startswith("bevnav reproduce table1+table2+table3: 900 runs to train")  # 9 configurations x 100 seeds
    assert res.returncode == 141 and "Traceback" not in res.stderr, res.stderr[-1000:]


def test_report_lists_each_runs_state(tmp_path):
    from bevnav.reproduce.report import run_states

    rc = ReproduceConfig(out=str(tmp_path), seeds=2, steps=200_000)
    (tmp_path / "sac-b-s0").mkdir()
    (tmp_path / "sac-b-s0" / "done.json").write_text('{"step": 201500}\n')
    (tmp_path / "sac-b-s1").mkdir()
    (tmp_path / "sac-b-s1" / "losses.csv").write_text("step,updates\n1000,0\n76000,37500\n")
    lines = run_states(Table("t", "t", [Row("sac-b", "square", 0, PAPER)]), rc)
    assert lines == ["- `sac-b-s0`: finished at 201.5k steps", "- `sac-b-s1`: trained to 76k of 200k steps so far"]
    lines = run_states(Table("t", "t", [Row("dmcl", "square", 0, PAPER)]), dataclasses.replace(rc, seeds=1))
    assert lines == ["- `dmcl-s0`: not started"]


def test_a_failed_run_does_not_stop_the_others_on_ray(tmp_path):
    """One run fails (its checkpoint is not one); the other trains and is evaluated, then the
    reproduce names the failure."""
    pytest.importorskip("ray")
    from bevnav.reproduce.runner import JobsFailed

    table = Table("tiny", "tiny table", [Row("sac-b", "square", 0, PAPER)])
    rc = tiny(tmp_path)
    broken = tmp_path / "runs" / "sac-b-s1"
    train_job(run_config(RunSpec("sac-b", 1), rc).to_dict())
    (broken / "done.json").unlink()
    (broken / "checkpoint.pt").write_bytes(b"not a checkpoint")
    p = plan(table, rc)
    assert p.train == [(RunSpec("sac-b", 1), "resume"), (RunSpec("sac-b", 0), "new")]
    logs = []
    with pytest.raises(JobsFailed, match="1 job failed .*train job sac-b-s1: ") as info:
        execute(p, rc, executor="ray", num_cpus=1, log=logs.append)
    assert (tmp_path / "runs" / "sac-b-s0" / "done.json").exists()
    assert [(r["job"], r["run"]) for r in info.value.results] == [("train", "sac-b-s0"), ("eval", "sac-b-s0")]
    assert any(line.startswith("failed: train job sac-b-s1: ") for line in logs)


def test_a_reproduce_with_a_failed_run_still_writes_its_reports_and_exits_1(tmp_path, capsys):
    from bevnav.cli import main

    argv = table1_sac_b_argv(tmp_path)
    assert main([*argv, "--time-limit", str(15 / 3600)]) == 124  # a half-done run with its checkpoint
    (tmp_path / "runs" / "sac-b-s0" / "checkpoint.pt").write_bytes(b"not a checkpoint")
    capsys.readouterr()
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("bevnav reproduce: error: 1 job failed (the others finished): train job sac-b-s0: ")
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert (tmp_path / "results" / "table1.md").exists()


def write_losses(run_dir, rates, updates_from: int = 1):
    """A losses.csv with one row per rate (1,000 env steps each); rows before ``updates_from`` are warm-up."""
    run_dir.mkdir(parents=True)
    rows = ["step,updates,critic_loss,env_steps_per_s"]
    rows += [f"{1000 * (i + 1)},{0 if i < updates_from else 500 * i},1.0,{r}" for i, r in enumerate(rates)]
    (run_dir / "losses.csv").write_text("\n".join(rows) + "\n")


def test_estimates_use_a_runs_own_rate_else_its_configuration_s_else_its_method_s_else_its_twins(tmp_path):
    from bevnav.reproduce.estimate import estimate_trainings, recent_rate, total_line

    write_losses(tmp_path / "bevnav-s0", [5000.0, 10.0, 11.0, 400.0, 12.0])  # warm-up row, a refill outlier
    write_losses(tmp_path / "bevnav-s1", [5000.0, 30.0, 30.0, 30.0])
    write_losses(tmp_path / "bevnav-k0-s0", [5000.0, 40.0, 40.0])
    write_losses(tmp_path / "dmcl-s0", [5000.0])  # warm-up only: no rate yet
    write_losses(tmp_path / "sac-b-s0", [5000.0, 20.0, 22.0])
    assert recent_rate(tmp_path / "bevnav-s0") == 11.5  # the median without the warm-up row
    assert recent_rate(tmp_path / "dmcl-s0") is None and recent_rate(tmp_path / "nowhere") is None

    left = [(RunSpec("bevnav", 0), 36_000), (RunSpec("bevnav", 2), 72_000), (RunSpec("bevnav", 1, 1), 20_000),
            (RunSpec("dmcl", 1), 200_000), (RunSpec("drq-b", 0), 1000), (RunSpec("curl-b", 0), 1000)]
    e = {x.spec.name: x for x in estimate_trainings(left, tmp_path)}
    own = e["bevnav-s0"]
    assert (own.rate, own.source, own.hours) == (11.5, "bevnav-s0", 36_000 / 11.5 / 3600)
    assert (e["bevnav-s2"].rate, e["bevnav-s2"].source) == ((11.5 + 30.0) / 2, "bevnav-s0, bevnav-s1")  # same K
    assert (e["bevnav-k1-s1"].rate, e["bevnav-k1-s1"].source) == (30.0, "bevnav-k0-s0, bevnav-s0, bevnav-s1")
    assert e["dmcl-s1"].rate is None and e["dmcl-s1"].hours is None
    assert (e["drq-b-s0"].rate, e["drq-b-s0"].source) == (21.0, "sac-b-s0")  # same encoder, no auxiliary loss
    assert e["curl-b-s0"].rate is None  # CURL's extra passes: sac-b is no twin of it

    hours = [x.hours for x in e.values() if x.hours is not None]
    line = total_line(list(e.values()), parallel=2)
    assert f"about {sum(hours):.1f} h one after another" in line and "(2 runs with no rate logged left out)" in line
    assert f"at least {max(sum(hours) / 2, max(hours)):.1f} h with 2 at once" in line
    assert "at once" not in total_line(list(e.values()), parallel=None)
    assert total_line([], parallel=2) == "training: nothing left to train"
    assert "no estimate" in total_line([e["dmcl-s1"]], parallel=2)


def test_logged_hours_sum_each_rows_steps_over_its_rate_and_the_plan_line_adds_what_is_left(tmp_path):
    from bevnav.reproduce.estimate import Estimate, logged_hours, plan_line

    write_losses(tmp_path / "sac-b-s0", [5000.0, 10.0, 20.0])
    with (tmp_path / "sac-b-s0" / "losses.csv").open("a") as f:  # a resume re-logs step 2000, then goes on
        f.write("2000,500,1.0,50.0\n4000,1500,1.0,8.0\n5000,2000,1.0,\n")  # and a row cut short
    assert logged_hours(tmp_path / "sac-b-s0") == pytest.approx((1000 / 5000 + 1000 / 10 + 1000 / 20 + 1000 / 8) / 3600)
    write_losses(tmp_path / "dmcl-s0", [])  # header only
    assert logged_hours(tmp_path / "dmcl-s0") is None and logged_hours(tmp_path / "nowhere") is None

    spent = {"sac-b-s0": 2.0, "sac-b-s1": 1.0, "sac-b-s2": None}
    left = [Estimate(RunSpec("sac-b", 1), 36_000, 10.0, "sac-b-s1"), Estimate(RunSpec("sac-b", 2), 72_000, 10.0, "x")]
    assert plan_line(spent, left, seeds=3) == \
        "plan: about 6.0 h of training in all (3.0 h logged by 2 runs, 3.0 h left), 2.0 h a seed"
    assert "no total" in plan_line(spent, [Estimate(RunSpec("sac-b", 2), 72_000, None, None)], seeds=3)


def test_evaluations_are_estimated_from_the_wall_time_their_settings_logged_else_from_all(tmp_path):
    from bevnav.reproduce.estimate import eval_line, logged_eval_seconds

    def report(run, stem, **fields):
        (tmp_path / run / "eval").mkdir(parents=True, exist_ok=True)
        (tmp_path / run / "eval" / f"{stem}.json").write_text(json.dumps({"world": "lobby", **fields}))

    assert "no estimate" in eval_line(["lobby-p20"], tmp_path, parallel=2)  # nothing logged yet
    report("sac-b-s0", "lobby-p20", wall_s=30.0)
    report("sac-b-s1", "lobby-p20", wall_s=50.0)
    report("sac-b-s0", "square-p0", wall_s=10.0)
    report("sac-b-s1", "square-p0")  # written before reports logged their time
    (tmp_path / "sac-b-s2" / "eval").mkdir(parents=True)
    (tmp_path / "sac-b-s2" / "eval" / "square-p0.json").write_text('{"wall_s": 9')  # cut short
    assert logged_eval_seconds(tmp_path) == {"lobby-p20": [30.0, 50.0], "square-p0": [10.0]}
    # lobby-p20: its own median 40 s, twice; square-p0: its own 10 s; lobby-p5: none of its own, all's 30 s
    line = eval_line(["lobby-p20", "lobby-p20", "square-p0", "lobby-p5"], tmp_path, parallel=2)
    assert line == ("evaluations: 4 to run, about 0.0 h one after another at the times logged by 3 "
                    "(30 s each, median), at least 0.0 h with 2 at once")
    many = eval_line(["lobby-p20"] * 360, tmp_path, parallel=None)
    assert "about 4.0 h one after another" in many and "at once" not in many
    assert eval_line([], tmp_path, parallel=2) is None


def test_the_summary_has_a_line_per_configuration_and_both_collision_models(tmp_path):
    from bevnav.reproduce.summary import summary_lines

    rows = [Row("sac-b", "square", 0, PAPER), Row("sac-b", "lobby", 1, {**PAPER, "sr": 0.8}),
            Row("sac-b", "lobby", 2, {**PAPER, "sr": 0.7}), Row("curl-b", "square", 0, PAPER)]
    table = Table("tiny", "tiny table", rows)
    rc = dataclasses.replace(tiny(tmp_path), seeds=1)
    trained = Table("tiny", "tiny table", rows[:3])  # curl-b never trains: no line
    execute(plan(trained, rc), rc, executor="serial", log=lambda *_: None)

    def sr(setting, collision="disc"):
        path, _ = eval_paths(tmp_path / "runs" / "sac-b-s0", *setting, collision)
        m = json.loads(path.read_text())["metrics"]
        return m["sr"], m["sr_ci"]

    (s, (lo, hi)), (l1, _), (l2, _) = sr(("square", 0)), sr(("lobby", 1)), sr(("lobby", 2))
    lines = summary_lines([table], rc)
    assert lines[2] == f"| Square-World | sac-b | 1 | {s:.2f} [{lo:.2f}, {hi:.2f}] | – | 0.90 |"
    assert lines[3] == f"| Lobby-World + 1 / 2 pedestrians | sac-b | 1 | {l1:.2f} / {l2:.2f} | – / – | 0.80 / 0.70 |"
    assert len(lines) == 5 and lines[4].startswith("| Square-World / Lobby-World | goal-seeker (floor) | – | ")
    fp = dataclasses.replace(rc, collision="footprint")
    execute(plan(trained, fp), fp, executor="serial", log=lambda *_: None)
    (f, (flo, fhi)) = sr(("square", 0), "footprint")
    assert summary_lines([table], rc)[2] == \
        f"| Square-World | sac-b | 1 | {s:.2f} [{lo:.2f}, {hi:.2f}] | {f:.2f} [{flo:.2f}, {fhi:.2f}] | 0.90 |"
    # the same as data (summary.json): strict JSON, the rows evaluated, the paper beside them
    from bevnav.reproduce.summary import summary_data

    data = summary_data([table], rc)
    json.dumps(data, allow_nan=False)
    square = [r for r in data["rows"] if (r["method"], r["world"], r["collision"]) == ("sac-b", "square", "disc")]
    assert len(square) == 1 and square[0]["seeds"] == [0] and square[0]["paper"]["sr"] == 0.9
    assert square[0]["sr"]["mean"] == s and square[0]["sr"]["interval"] == [lo, hi] and square[0]["sr"]["per_seed"] == [s]
    assert not [r for r in data["rows"] if r["method"] == "curl-b"] and len(data["rows"]) == 6  # 3 settings x 2 models


def test_a_row_beyond_the_paper_shows_dashes_for_the_paper_and_is_paired_with_bevnav(tmp_path):
    from bevnav.reproduce.summary import summary_lines

    rows = [Row("bevnav", "lobby", 0, PAPER), Row("sac-b", "lobby", 0, {})]  # sac-b: not in the paper here
    table = Table("tiny", "tiny table", rows)
    rc = dataclasses.replace(tiny(tmp_path), seeds=1)
    execute(plan(table, rc), rc, executor="serial", log=lambda *_: None)
    md = write_table(table, rc, tmp_path / "results", "bevnav reproduce tiny").read_text()
    sac_b = next(line for line in md.splitlines() if line.startswith("| lobby | 0 | sac-b "))
    cells = [c.strip() for c in sac_b.strip("|").split("|")]
    assert [cells[i] for i in (6, 8, 10, 12)] == ["–"] * 4 and cells[5] != "–"  # ours measured, the paper's empty
    assert "beyond the paper's table (sac-b in Lobby-World" in md
    assert "| lobby | 0 | bevnav vs sac-b | 0 | 2 |" in md  # paired like any row
    summary = summary_lines([table], rc)
    assert summary[2].endswith(" | 0.90 |") and summary[3].startswith("| Lobby-World | sac-b | 1 |")
    assert summary[3].endswith(" | – |")


def test_estimates_say_when_their_rate_came_from_another_machine_or_an_unrecorded_one(tmp_path):
    from bevnav.machine import cpu_model, log_machine
    from bevnav.reproduce.estimate import estimate_trainings, logged_here, total_line

    for name in ("sac-b-s0", "sac-b-s1", "bevnav-s0"):
        write_losses(tmp_path / name, [5000.0, 20.0, 20.0])
    log_machine(tmp_path / "sac-b-s0", 0)  # started here
    log_machine(tmp_path / "bevnav-s0", 0)
    with (tmp_path / "bevnav-s0" / "machines.csv").open("a") as f:  # then resumed on another CPU
        f.write(f"2000,2026-12-17T00:00:00+00:00,Not {cpu_model()},AVX512,64,Linux,2.13.0\n")
    assert logged_here(tmp_path / "sac-b-s0") is True
    assert logged_here(tmp_path / "bevnav-s0") is False and logged_here(tmp_path / "sac-b-s1") is None

    left = [(RunSpec("sac-b", 0), 1000), (RunSpec("sac-b", 2), 1000), (RunSpec("bevnav", 0), 1000),
            (RunSpec("dmcl", 0), 1000)]
    e = {x.spec.name: x for x in estimate_trainings(left, tmp_path)}
    assert e["sac-b-s0"].here is True and e["sac-b-s0"].machine_note == ""
    assert e["sac-b-s2"].here is None and "not recorded" in e["sac-b-s2"].machine_note  # sac-b-s1 has no record
    assert e["bevnav-s0"].here is False and "another machine" in e["bevnav-s0"].machine_note
    assert e["dmcl-s0"].rate is None and e["dmcl-s0"].machine_note == ""
    assert total_line(list(e.values()), parallel=1).endswith("; 2 of the 3 rates come from another machine or one not recorded")


def test_the_compute_table_gives_each_seeds_steps_hours_rate_and_cpus_then_the_plan(tmp_path):
    from bevnav.reproduce.summary import compute_lines

    write_losses(tmp_path / "sac-b-s0", [1.0, 0.5, 0.25])  # 1000 + 2000 + 4000 s over 3k steps
    with (tmp_path / "sac-b-s0" / "machines.csv").open("w") as f:
        f.write("step,utc,cpu,cpu_capability,cpus,platform,torch,code\n"
                "0,2026-12-18T00:00:00+00:00,Some CPU,AVX2,2,Linux,2.13.0,x\n"
                "2000,2026-12-18T01:00:00+00:00,Other CPU,AVX512,8,Linux,2.13.0,x\n")
    rows = [Row("sac-b", "square", 0, PAPER), Row("dmcl", "square", 0, PAPER)]
    rc = ReproduceConfig(out=str(tmp_path), seeds=2, steps=10_000)
    lines = compute_lines([Table("table1", "Table 1", rows)], rc, parallel=2)
    assert lines[2] == "| sac-b | 0 of 2 | 3k / – | 1.9 / – | 0.4 / – | Some CPU AVX2, Other CPU AVX512 |"
    assert len(lines) == 6 and lines[3] == ""  # dmcl never started: no line
    assert lines[4].startswith("`plan: ") and lines[5].startswith("`training: ")


def test_a_cloud_history_trial_needs_its_own_out_and_point_cloud_methods_and_reaches_the_runs(tmp_path, capsys):
    from bevnav.cli import main
    from bevnav.reproduce.config import run_config
    from bevnav.runs import write_config

    trial = ["--cloud-history", "2", "--history-stride", "3", "--dry-run"]
    assert main(["reproduce", "table2", "--methods", "bevnav", *trial]) == 2  # the default --out
    assert "give it its own --out" in capsys.readouterr().err
    assert main(["reproduce", "table2", "--out", str(tmp_path), *trial]) == 2  # dmcl is in Table 2
    assert capsys.readouterr().err.strip() == ("bevnav reproduce: error: --cloud-history: dmcl see depth images, not "
                                               "clouds; choose point-cloud methods with --methods, e.g. --methods bevnav")
    argv = ["reproduce", "table2", "--methods", "bevnav", "--seeds", "1", "--out", str(tmp_path)]
    assert main([*argv, *trial]) == 0 and "train bevnav-s0 (new" in capsys.readouterr().out
    # a run of the paper's configuration in the trial's folder: the trial's flags make it another one
    (tmp_path / "bevnav-s0").mkdir()
    write_config(run_config(RunSpec("bevnav", 0), ReproduceConfig(out=str(tmp_path))), tmp_path / "bevnav-s0")
    assert main([*argv, *trial]) == 2
    assert "trained with cloud_history = 0, this reproduce asks for 2" in capsys.readouterr().err
    assert main([*argv, "--dry-run"]) == 0  # without them, the same run
