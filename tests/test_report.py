"""Learning-curve plots from run directories' CSV logs."""

import numpy as np

from bevnav.report import _eval_episodes, plot_curves


def test_plot_curves_draws_eval_sr_with_wilson_bands_and_skips_missing_logs(tmp_path):
    run = tmp_path / "run-a"
    run.mkdir()
    (run / "config.toml").write_text("eval_episodes = 20\n")
    (run / "eval.csv").write_text("step,sr,reward\n10000,0.1,-50\n20000,0.45,10\n")
    (run / "train.csv").write_text("step,return,length,success,collision,timeout\n" +
                                   "".join(f"{i * 100},1.0,10,{i % 2},{1 - i % 2},0\n" for i in range(30)))
    empty = tmp_path / "run-b"  # no logs yet: skipped, not an error
    empty.mkdir()
    out = plot_curves([run, empty], tmp_path / "curves.png", title="t")
    assert out.stat().st_size > 10_000
    assert _eval_episodes(run) == 20 and _eval_episodes(empty) is None


def test_seed_curve_averages_the_runs_that_reached_each_step(tmp_path):
    from bevnav.report import seed_curve

    for name, rows in (("a", "10,0.2\n20,0.4\n30,0.9\n"), ("b", "10,0.6\n20,0.8\n")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "eval.csv").write_text("step,sr\n" + rows)
    steps, mean, lo, hi, count = seed_curve([tmp_path / "a", tmp_path / "b", tmp_path / "missing"])
    assert steps.tolist() == [10, 20, 30] and count.tolist() == [2, 2, 1]
    assert np.allclose(mean, [0.4, 0.6, 0.9]) and np.allclose(lo, [0.2, 0.4, 0.9]) and np.allclose(hi, [0.6, 0.8, 0.9])
