"""Evaluation metrics against hand-computed cases, the intervals, and determinism of eval."""

import json
import math

import numpy as np
import pytest

from bevnav.analysis.stats import bootstrap_interval, wilson_interval
from bevnav.cli import main
from bevnav.errors import BevnavError
from bevnav.evaluate import EpisodeResult, spl, summarize, summarize_with_ci
from bevnav.task import EnvSpec
from bevnav.machine import code_version


def ep(success, path, optimal, time=10.0, ret=0.0, collision=False, ped=math.inf, hit=None):
    return EpisodeResult(success=success, collision=collision, timeout=not (success or collision), ret=ret, steps=int(time * 10),
                   time=time, path_length=path, optimal_path_length=optimal, min_obstacle_distance=1.0,
                   min_pedestrian_distance=ped, trajectory=[], collided_with=hit)


def test_spl_failures_add_zero_and_short_paths_cap_at_one():
    eps = [ep(True, 10.0, 5.0), ep(False, 3.0, 5.0, collision=True), ep(True, 4.0, 5.0)]
    # (5/10 + 0 + 5/max(4, 5)) / 3
    assert spl(eps) == pytest.approx((0.5 + 0.0 + 1.0) / 3)


def test_summary_velocity_is_over_successful_episodes_only():
    eps = [ep(True, 10.0, 8.0, time=20.0, ret=50.0), ep(True, 6.0, 6.0, time=10.0, ret=70.0),
           ep(False, 100.0, 5.0, time=5.0, ret=-100.0, collision=True)]
    s = summarize(eps)
    assert s["sr"] == pytest.approx(2 / 3) and s["collision_rate"] == pytest.approx(1 / 3)
    assert s["velocity"] == pytest.approx((0.5 + 0.6) / 2)
    assert s["reward"] == pytest.approx(20 / 3) and s["time_to_goal"] == pytest.approx(15.0)


def test_wilson_interval_known_values_and_edges():
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-3) and hi == pytest.approx(0.9433, abs=1e-3)
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and 0.1 < hi < 0.2  # not the degenerate [0, 0] of the normal approximation
    lo, hi = wilson_interval(20, 20)
    assert hi == 1.0 and 0.8 < lo < 0.9


def test_bootstrap_interval_covers_the_mean_and_narrows_with_n():
    rng = np.random.default_rng(0)
    small = bootstrap_interval(rng.normal(3.0, 1.0, 20))
    big = bootstrap_interval(rng.normal(3.0, 1.0, 2000))
    assert small[0] < 3.0 < small[1] and big[0] < 3.0 < big[1]
    assert (big[1] - big[0]) < (small[1] - small[0]) / 5
    assert all(math.isnan(v) for v in bootstrap_interval([1.0]))


def test_summary_with_ci_has_an_interval_per_metric():
    eps = [ep(i % 3 != 0, 5.0 + i % 4, 5.0, ret=float(i)) for i in range(30)]
    s = summarize_with_ci(eps)
    for k in ("sr", "spl", "reward", "velocity"):
        lo, hi = s[f"{k}_ci"]
        assert lo <= s[k] <= hi


def test_pedestrian_collisions_are_the_collisions_overlapping_a_pedestrian():
    eps = [ep(False, 1.0, 5.0, collision=True, ped=-0.02, hit="pedestrian"),  # ran into a pedestrian
           ep(False, 1.0, 5.0, collision=True, ped=0.8, hit="box"),  # hit a box, pedestrians 0.8 m away
           ep(True, 5.0, 5.0, ped=0.05), ep(True, 5.0, 5.0, ped=2.0)]
    s = summarize_with_ci(eps)
    assert s["collision_rate"] == 0.5 and s["pedestrian_collision_rate"] == 0.25
    assert (s["collision_box_rate"], s["collision_static_rate"]) == (0.25, 0.0)  # the three add up
    lo, hi = s["pedestrian_collision_rate_ci"]
    assert lo < 0.25 < hi
    no_peds = summarize_with_ci([ep(False, 1.0, 5.0, collision=True)])
    assert math.isnan(no_peds["pedestrian_collision_rate"])


def test_every_policy_meets_the_same_episodes_and_none_of_training():
    import torch

    from bevnav.envs import make_vec_env
    from bevnav.evaluate import run_episodes

    forward = lambda obs: torch.tensor([[1.0, 0.0]]).repeat(len(obs["goal"]), 1)
    g = torch.Generator().manual_seed(0)
    wander = lambda obs: torch.rand(len(obs["goal"]), 2, generator=g) * 2 - 1
    spec = EnvSpec("square", max_steps=30)
    a = run_episodes(forward, spec, episodes=6, num_envs=2, seed=0)
    b = run_episodes(wander, spec, episodes=6, num_envs=2, seed=0)
    assert [e.steps for e in a] != [e.steps for e in b]  # the policies differ ...
    assert [e.goal for e in a] == [e.goal for e in b]  # ... the episodes do not
    assert [e.boxes for e in a] == [e.boxes for e in b]
    train_env = make_vec_env("square", num_envs=2, seed=0)  # a training run with seed 0
    train_env.reset()
    assert train_env.world.goal.tolist() != [a[0].goal, a[1].goal]


def test_recorded_frames_are_episode_0_as_evaluated():
    import torch

    from bevnav.evaluate import run_episodes

    frames = []
    turn = lambda obs: torch.tensor([[0.6, 0.4]]).repeat(len(obs["goal"]), 1)  # arcs: a few dozen steps
    eps = run_episodes(turn, EnvSpec("square", max_steps=40), episodes=4, num_envs=2, seed=3, frames=frames)
    assert len(frames) == eps[0].steps + 1  # the reset frame, then one per step of episode 0 only
    assert frames[0].ndim == 3 and frames[0].shape[2] == 3 and frames[0].dtype == np.uint8
    assert not np.array_equal(frames[0], frames[-1])


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory):
    from bevnav.train import train
    from bevnav.runs import make_config

    out = tmp_path_factory.mktemp("run")
    cfg = make_config("sac-b", "cpu", world="square", steps=40, warmup=40, num_envs=2, eval_every=10**9,
                      checkpoint_every=10**9, save_buffer=False, buffer_size=500, out=str(out),
                      sac_overrides={"hidden_dim": 16})
    train(cfg, progress=False)
    return out / "policy.pt"


def test_eval_is_deterministic_for_the_same_checkpoint_and_seed(tiny_policy, tmp_path, capsys):
    runs = []
    for i in range(2):
        assert main(["eval", str(tiny_policy), "--episodes", "4", "--num-envs", "2", "--max-steps", "30",
                     "--json", str(tmp_path / f"e{i}.json")]) == 0
        runs.append(json.loads((tmp_path / f"e{i}.json").read_text()))
    assert runs[0]["metrics"] == runs[1]["metrics"] and runs[0]["episodes"] == runs[1]["episodes"]
    assert len(runs[0]["episodes"]) == 4
    assert runs[0]["code"] == code_version()  # the version a bit-for-bit rerun needs


def test_code_version_names_the_commit_of_a_checkout():
    import pathlib
    import subprocess

    import bevnav

    v = code_version.__wrapped__()  # asked now, not the version cached when this process loaded its code
    assert v.startswith(f"bevnav {bevnav.__version__}")
    root = pathlib.Path(bevnav.__file__).resolve().parent.parent
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True)
    if (root / ".git").exists() and head.returncode == 0:  # a checkout git can read: its commit
        assert v.split(" git ")[1].removesuffix("+dirty") == head.stdout.strip()[:12], v


def test_machines_csv_from_before_the_code_column_is_upgraded_in_place(tmp_path):
    import csv

    from bevnav.machine import MACHINE_FIELDS, log_machine

    old = "step,utc,cpu,cpu_capability,cpus,platform,torch\n0,2026-12-17T00:00:00+00:00,AMD EPYC,AVX2,2,Linux,2.13.0\n"
    (tmp_path / "machines.csv").write_text(old)
    log_machine(tmp_path, 5000)
    with open(tmp_path / "machines.csv", newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert tuple(reader.fieldnames) == MACHINE_FIELDS
    assert [r["step"] for r in rows] == ["0", "5000"]
    assert rows[0]["cpu"] == "AMD EPYC" and rows[0]["code"] == ""  # the old start: not recorded
    assert rows[1]["code"] == code_version()


def test_eval_bad_checkpoint_is_one_line_error(tmp_path, capsys):
    bad = tmp_path / "x.pt"
    bad.write_text("garbage")
    assert main(["eval", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a readable checkpoint" in err[0]


def test_scripted_goal_seeker_reaches_an_unobstructed_goal_and_is_refused_beside_a_checkpoint(tiny_policy, tmp_path,
                                                                                              capsys):
    from pathlib import Path

    world = Path(__file__).parent / "data" / "goal_ahead.toml"
    out = tmp_path / "gs.json"
    assert main(["eval", "--scripted", "--world", str(world), "--episodes", "3", "--num-envs", "3",
                 "--max-steps", "80", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["method"] == "goal-seeker" and report["metrics"]["sr"] == 1.0
    capsys.readouterr()
    assert main(["eval", str(tiny_policy), "--scripted"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exactly one of" in err[0]


def test_each_collision_says_what_it_hit_and_where_and_the_report_counts_the_unseen_ones():
    from bevnav.evaluate import SCRIPTED, evaluate_policy, planner_policy

    report, eps = evaluate_policy(planner_policy(SCRIPTED), EnvSpec("square", max_steps=200), episodes=10, num_envs=5)
    hits = [e for e in eps if e.collision]
    assert hits, "the goal-seeker ignores obstacles: some of its episodes end on one"
    assert all(e.collided_with in ("static", "box") and -180 <= e.collision_bearing <= 180 for e in hits)
    assert all(e.collided_with is None and e.collision_bearing is None for e in eps if not e.collision)
    m = report["metrics"]
    assert m["collision_static_rate"] + m["collision_box_rate"] == pytest.approx(m["collision_rate"])
    blind = sum(abs(e.collision_bearing) > 85.2 / 2 for e in hits) / len(eps)  # the D435's field of view
    assert m["collision_outside_fov_rate"] == pytest.approx(blind)
    body = sum(e.collision_body_clearance <= 0 for e in hits) / len(eps)  # the P3-DX rectangle touched
    assert m["collision_body_contact_rate"] == pytest.approx(body) and body <= m["collision_rate"]


def test_eval_reports_its_collision_model_and_the_footprint_counts_fewer_collisions():
    from bevnav.evaluate import SCRIPTED, evaluate_policy, planner_policy

    seeker, spec = planner_policy(SCRIPTED), EnvSpec("square", max_steps=200)
    disc, _ = evaluate_policy(seeker, spec, episodes=10, num_envs=5)
    rect, _ = evaluate_policy(seeker, spec.replace(collision="footprint"), episodes=10, num_envs=5)
    assert (disc["collision_model"], rect["collision_model"]) == ("disc", "footprint")
    # the P3-DX rectangle lies inside the 0.3 m disc, except 0.02 m of its rear corners: the same
    # episodes collide no more often with it (the goal-seeker drives straight into things)
    assert rect["metrics"]["collision_rate"] <= disc["metrics"]["collision_rate"]
    with pytest.raises(BevnavError, match="unknown collision model 'sphere'"):
        spec.replace(collision="sphere")


def test_a_pedestrian_collision_says_whether_and_when_the_policy_last_saw_that_pedestrian():
    from bevnav.evaluate import SCRIPTED, evaluate_policy, planner_policy

    # seed 3: two of the goal-seeker's ten episodes end on a pedestrian with the footprint
    spec = EnvSpec("lobby", pedestrians=20, max_steps=200, collision="footprint")
    report, eps = evaluate_policy(planner_policy(SCRIPTED), spec, episodes=10, num_envs=5, seed=3)
    hits = [e for e in eps if e.collided_with == "pedestrian"]
    assert hits
    for e in hits:
        assert isinstance(e.collision_pedestrian_seen, bool)
        since = e.collision_pedestrian_steps_since_seen
        # counted from the contact: 1 = the observation the colliding action came from, at most
        # the episode's first observation; none when never seen
        assert (1 <= since <= e.steps) if e.collision_pedestrian_seen else since is None
    # the goal-seeker drives at what is ahead: a pedestrian it ran into head on was in its last view
    assert any(e.collision_pedestrian_steps_since_seen == 1 for e in hits if abs(e.collision_bearing) < 30)
    assert all(e.collision_pedestrian_seen is None for e in eps if e.collided_with != "pedestrian")
    unseen = sum(e.collision_pedestrian_seen is False for e in hits) / len(eps)
    assert report["metrics"]["collision_pedestrian_unseen_rate"] == pytest.approx(unseen)
    assert all("collision_pedestrian_seen" in d for d in report["episodes"])


def test_motion_metrics_of_known_paths():
    from bevnav.analysis.social import motion_metrics

    straight = [(0.1 * t, 0.0) for t in range(30)]  # 1 m/s along x, dt 0.1
    m = motion_metrics(straight, 0.1)
    assert m["acceleration"] == pytest.approx(0.0, abs=1e-9) and m["jerk"] == pytest.approx(0.0, abs=1e-9)
    assert m["path_irregularity"] == pytest.approx(0.0) and m["stopped_share"] == 0.0
    # 1 m along x, a stop of 5 steps, then 1 m along y: one 90 deg turn over 2 m of path
    corner = [(0.1 * t, 0.0) for t in range(11)] + [(1.0, 0.0)] * 5 + [(1.0, 0.1 * t) for t in range(1, 11)]
    m = motion_metrics(corner, 0.1)
    assert m["path_irregularity"] == pytest.approx((math.pi / 2) / 2.0, rel=1e-6)
    assert m["stopped_share"] == pytest.approx(5 / 25)
    assert m["acceleration"] > 0 and m["jerk"] > m["acceleration"]
    assert math.isnan(motion_metrics([(0.0, 0.0)], 0.1)["acceleration"])  # too short for a difference


def test_reports_carry_proxemics_where_pedestrians_walk_and_motion_everywhere():
    from bevnav.analysis.social import PROXEMIC_ZONES
    from bevnav.evaluate import evaluate_policy, planner_policy

    seeker = planner_policy("goal-seeker")
    report, eps = evaluate_policy(seeker, EnvSpec("lobby", pedestrians=20, max_steps=120), episodes=4, num_envs=2)
    for e in eps:
        shares = [e.proxemics[f"{z}_share"] for z in PROXEMIC_ZONES]
        assert all(0.0 <= x <= 1.0 for x in shares) and sum(shares) <= 1.0 + 1e-9
        assert min(e.proxemics["intimate_entries"], e.proxemics["personal_entries"]) >= 0
        if e.min_pedestrian_distance < PROXEMIC_ZONES["personal"][1]:  # it came that close: it entered the zone
            assert e.proxemics["personal_entries"] >= 1
    m = report["metrics"]
    assert 0.0 <= m["proxemic_social_share"] <= 1.0 and m["stopped_share"] >= 0.0
    alone, eps0 = evaluate_policy(seeker, EnvSpec("square", max_steps=60), episodes=2, num_envs=2)
    assert all(e.proxemics is None for e in eps0) and alone["metrics"]["proxemic_social_share"] is None
    assert alone["metrics"]["acceleration"] is not None


def test_time_to_collision_of_known_encounters_and_who_closed_the_gap():
    from bevnav.analysis.social import gap_closer, time_to_collision

    # head on: 5 m apart, closing at 2 m/s, radii summing to 0.65 m -> (5 - 0.65) / 2 s
    assert time_to_collision([5.0, 0.0], [-2.0, 0.0], 0.65) == pytest.approx(4.35 / 2)
    assert time_to_collision([5.0, 0.0], [2.0, 0.0], 0.65) == math.inf  # moving apart
    assert time_to_collision([5.0, 2.0], [-1.0, 0.0], 0.65) == math.inf  # passing 2 m wide
    assert time_to_collision([0.3, 0.0], [1.0, 0.0], 0.65) == 0.0  # overlapping already
    # a crossing: the other disc 3 m ahead and 3 m left, walking right at 1 m/s, the robot at 1 m/s ahead
    t = time_to_collision([3.0, 3.0], [-1.0, -1.0], 0.65)  # relative velocity: theirs minus ours
    assert t == pytest.approx((3 * math.sqrt(2) - 0.65) / math.sqrt(2))
    batch = time_to_collision(np.array([[[5.0, 0.0], [5.0, 2.0]]]), np.array([[[-2.0, 0.0], [-1.0, 0.0]]]), 0.65)
    assert batch.shape == (1, 2) and batch[0, 0] == pytest.approx(2.175) and batch[0, 1] == math.inf
    assert gap_closer([1.0, 0.0], [1.0, 0.0], [0.0, 0.0]) == "robot"
    assert gap_closer([1.0, 0.0], [0.2, 0.0], [-1.0, 0.0]) == "pedestrian"


def test_crowd_reports_carry_the_minimum_time_to_collision_and_who_closed_the_gap():
    from bevnav.evaluate import SCRIPTED, evaluate_policy, planner_policy

    spec = EnvSpec("lobby", pedestrians=20, max_steps=200, collision="footprint")
    report, eps = evaluate_policy(planner_policy(SCRIPTED), spec, episodes=10, num_envs=5, seed=3)
    ttc = [e.proxemics["min_ttc"] for e in eps]
    assert all(t >= 0.0 for t in ttc) and any(math.isfinite(t) for t in ttc)
    hits = [e for e in eps if e.collided_with == "pedestrian"]
    assert hits and all(e.collision_closed_by in ("robot", "pedestrian") for e in hits)
    assert all(e.collision_closed_by is None for e in eps if e.collided_with != "pedestrian")
    m = report["metrics"]
    assert m["min_ttc"] == pytest.approx(min(ttc))
    assert m["robot_closed_gap_rate"] + m["pedestrian_closed_gap_rate"] == pytest.approx(len(hits) / len(eps))
