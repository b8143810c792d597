"""Wall-clock training (budget, evaluation marks with their own time excluded) and the
learning-speed benchmark built on it (``bevnav bench learning``)."""

import csv
import dataclasses
import json
import time

import pytest

from bevnav.bench import learning
from bevnav.runs import load_checkpoint, make_config
from bevnav.train import train


def tiny(out, world, **kw):
    kw = {"checkpoint_every": 10**9, **kw}
    return make_config("sac-b", "cpu", world=str(world), out=str(out), steps=10**9, warmup=40, num_envs=2,
                       updates_per_step=0.25, eval_every=10**9, eval_episodes=2, buffer_size=2000, max_steps=30,
                       save_buffer=False, keep_policies=False, threads=1, log_every=40,
                       sac_overrides={"hidden_dim": 32, "batch_size": 8}, **kw)


def eval_rows(out):
    with (out / "eval.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_time_budget_ends_a_run_as_finished_and_evaluations_do_not_count_against_it(tmp_path, open_world,
                                                                                  monkeypatch):
    import bevnav.train as train_mod

    real = train_mod.evaluate_agent

    def slow_evaluation(*a, **kw):  # each evaluation takes 1.5 s more than it did
        time.sleep(1.5)
        return real(*a, **kw)

    monkeypatch.setattr(train_mod, "evaluate_agent", slow_evaluation)
    out = tmp_path / "run"
    t0 = time.perf_counter()
    train(tiny(out, open_world, time_budget_s=4.0, eval_every_s=1.0, eval_seed=7), progress=False)
    wall = time.perf_counter() - t0
    done = json.loads((out / "done.json").read_text())
    rows = eval_rows(out)
    assert 4.0 <= done["train_s"] < 4.0 + 3.0  # stopped at the budget (an iteration past it at most)
    assert len(rows) >= 3  # a mark at about 1, 2, 3 (and 4) s of training
    marks = [float(r["train_s"]) for r in rows]
    assert marks == sorted(marks) and all(float(r["eval_s"]) >= 1.5 for r in rows)
    # the wall clock paid for the evaluations; the training clock did not
    assert wall >= done["train_s"] + sum(float(r["eval_s"]) for r in rows) - 0.5
    assert float(rows[-1]["wall_time"]) > float(rows[-1]["train_s"]) + 1.5 * (len(rows) - 1)


def test_the_mark_at_the_end_of_the_budget_is_evaluated_when_a_checkpoint_passes_it(tmp_path, open_world,
                                                                                   monkeypatch):
    import bevnav.train as train_mod

    real = train_mod.save_checkpoint

    def slow_checkpoint(*a, **kw):  # a checkpoint that takes 1.5 s (a large replay being written)
        time.sleep(1.5)
        return real(*a, **kw)

    monkeypatch.setattr(train_mod, "save_checkpoint", slow_checkpoint)
    out = tmp_path / "run"
    train(tiny(out, open_world, time_budget_s=2.0, eval_every_s=2.0, checkpoint_every=40), progress=False)
    (row,) = eval_rows(out)
    assert float(row["train_s"]) >= 2.0  # the 2-s mark, evaluated although the clock passed it in a checkpoint


def test_resumed_run_keeps_counting_its_training_seconds(tmp_path, open_world):
    out = tmp_path / "run"
    cfg = tiny(out, open_world)
    train(dataclasses.replace(cfg, steps=120), progress=False)
    first = load_checkpoint(out / "checkpoint.pt")["extra"]["train_s"]
    assert first > 0
    longer = dataclasses.replace(cfg, steps=240, eval_every=200)
    train(longer, resume=True, progress=False)
    (row,) = eval_rows(out)  # the evaluation at step 200, after the resume
    assert float(row["train_s"]) > first
    assert json.loads((out / "done.json").read_text())["train_s"] > float(row["train_s"]) - 1e-6
    with (out / "losses.csv").open(newline="") as f:  # where each logging interval's time went
        logged = list(csv.DictReader(f))
    for r in logged:
        shares = [float(r[f"{phase}_share"]) for phase in ("update", "act", "env", "store")]
        assert all(x >= 0 for x in shares) and 0.3 < sum(shares) <= 1.0 + 1e-6, r
    assert float(logged[0]["update_share"]) == 0.0 and float(logged[-1]["update_share"]) > 0.0  # warm-up: no updates


def test_marks_thresholds_selection_and_case_medians():
    marks = [{"step": s, "train_s": 60.0 * i, "sr": sr} for i, (s, sr) in
             enumerate([(100, 0.2), (200, 0.85), (300, 0.6), (400, 0.85)], start=1)]
    assert learning.first_reaching(marks, 0.8)["step"] == 200
    assert learning.first_reaching(marks, 0.9) is None
    assert learning.selected_mark(marks)["step"] == 400  # the later of the tied best
    row = lambda seed, minutes, sr: {"method": "bevnav", "recipe": "fast", "seed": seed, "minutes_to_threshold": minutes,
                                     "test": {"sr": sr}, "test_selected": {"sr": sr}, "env_steps_per_s": 10.0,
                                     "updates_per_s": 1.0}
    s = learning.case_summary([row(0, 12.0, 0.8), row(1, None, 0.5), row(2, 20.0, 0.9)], 30)
    assert s["median_minutes_to_threshold"] == 20.0 and s["reached"] == "2/3 within 30 min"
    assert s["mean_test_sr"] == pytest.approx(0.733, abs=1e-3)
    s = learning.case_summary([row(0, 12.0, 0.8), row(1, None, 0.5), row(2, None, 0.9)], 30)
    assert s["median_minutes_to_threshold"] is None  # half or more never reached it


def test_a_policy_of_an_earlier_mark_is_paired_with_the_final_one_on_the_same_episodes():
    marks = [{"step": s, "train_s": t, "sr": 0.5} for s, t in [(100, 290.0), (200, 600.5), (300, 900.0)]]
    assert learning.mark_at(marks, 10)["step"] == 200  # within a second of the minute
    assert learning.mark_at(marks, 14.9)["step"] == 200 and learning.mark_at(marks, 4) is None
    final = {"sr": 0.5, "outcomes": "SSSCTSCT"}
    then = {"sr": 0.375, "outcomes": "SCTSTCCS"}
    assert learning.paired(final, then) == {"sr_difference": 0.125, "final_only": 3, "earlier_only": 2,
                                            "mcnemar_p": 1.0}


def test_bad_case_is_a_one_line_error():
    from bevnav.errors import BevnavError

    with pytest.raises(BevnavError, match="--cases sac-x:fast: unknown method 'sac-x'"):
        learning.parse_case("sac-x:fast")
    with pytest.raises(BevnavError, match="unknown recipe 'slow'"):
        learning.parse_case("bevnav:slow")
    assert learning.parse_case("drq-b") == ("drq-b", "fast")


def test_quick_learning_bench_reports_marks_test_sr_and_a_plot_and_reuses_finished_runs(tmp_path, monkeypatch):
    from bevnav.cli import main

    argv = ["bench", "learning", "--quick", "--cases", "sac-b:fast", "--seeds", "0", "--threads", "1",
            "--out", str(tmp_path / "runs"), "--plot", str(tmp_path / "sr.png"), "--json", str(tmp_path / "l.json")]
    assert main(argv) == 0
    result = json.loads((tmp_path / "l.json").read_text())
    (run,) = result["runs"]
    assert result["settings"]["validation_set"] == {"episodes": 10, "seed": 1}
    assert result["machine"]["cpus"] >= 1
    assert 0.5 <= run["train_minutes"] < 1.5
    assert [m["minutes"] for m in run["marks"]] == sorted(m["minutes"] for m in run["marks"]) and len(run["marks"]) >= 2
    assert run["env_steps_per_s"] > 0 and run["updates_per_s"] > 0
    assert 0.0 <= run["test"]["sr"] <= 1.0 and run["test"]["policy_step"] == run["env_steps"]
    assert run["test_selected"]["policy_step"] == run["selected_step"]
    assert (tmp_path / "sr.png").stat().st_size > 4_000
    (case,) = result["cases"]
    assert case["method"] == "sac-b" and case["recipe"] == "fast" and case["seeds"] == [0]
    policy = tmp_path / "runs" / "sac-b-fast-s0" / "policy.pt"
    stamp = policy.stat().st_mtime_ns
    played = []
    real_play = learning._play_test_set
    monkeypatch.setattr(learning, "_play_test_set", lambda *a: played.append(a) or real_play(*a))
    assert main(argv) == 0  # a finished run is read again, not retrained, and its test set not played again
    assert played == []
    again = json.loads((tmp_path / "l.json").read_text())["runs"][0]
    assert policy.stat().st_mtime_ns == stamp
    assert again["env_steps"] == run["env_steps"] and again["marks"] == run["marks"] and again["test"] == run["test"]
    assert main([*argv, "--budget", "0.75", "--test-at", "0.5"]) == 0  # a longer budget continues the finished run
    longer = json.loads((tmp_path / "l.json").read_text())["runs"][0]
    (then,) = longer["test_at"]  # the policy of the last mark within the first 0.5 minutes, paired with the final
    assert then["step"] == learning.mark_at(learning.read_marks(policy.parent), 0.5)["step"] < longer["env_steps"]
    assert then["test"]["policy_step"] == then["step"] and len(then["test"]["outcomes"]) == 10
    diff = then["final_vs_this"]
    assert diff["sr_difference"] == pytest.approx(longer["test"]["sr"] - then["test"]["sr"])
    assert diff["final_only"] - diff["earlier_only"] == round(10 * diff["sr_difference"])
    assert json.loads((tmp_path / "l.json").read_text())["cases"][0]["mean_test_sr_at"] == {"0.5": then["test"]["sr"]}
    assert played  # the longer run's final policy is a new one: played
    assert longer["train_minutes"] >= 0.75 and longer["env_steps"] > run["env_steps"]
    assert longer["marks"][:len(run["marks"])] == run["marks"] and len(longer["marks"]) > len(run["marks"])
