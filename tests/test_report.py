"""Learning-curve plots from run directories' CSV logs."""

import warnings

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
    assert out.stat().st_size > 4_000  # a drawn figure (a palette PNG: analysis.figures.save_png)
    from PIL import Image

    from bevnav.analysis.figures import PNG_COLOURS

    with Image.open(out) as image:  # a palette PNG: a quarter of the bytes of matplotlib's RGBA
        assert image.mode == "P" and len(image.getcolors()) <= PNG_COLOURS
    assert _eval_episodes(run) == 20 and _eval_episodes(empty) is None


def test_seed_curve_averages_the_runs_that_reached_each_step(tmp_path):
    from bevnav.report import seed_curve

    for name, rows in (("a", "10,0.2\n20,0.4\n30,0.9\n"), ("b", "10,0.6\n20,0.8\n")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "eval.csv").write_text("step,sr\n" + rows)
    steps, mean, lo, hi, count = seed_curve([tmp_path / "a", tmp_path / "b", tmp_path / "missing"])
    assert steps.tolist() == [10, 20, 30] and count.tolist() == [2, 2, 1]
    assert np.allclose(mean, [0.4, 0.6, 0.9]) and np.allclose(lo, [0.2, 0.4, 0.9]) and np.allclose(hi, [0.6, 0.8, 0.9])


def test_curve_summary_reads_the_curves_at_steps_and_their_areas_only_for_whole_runs(tmp_path):
    from bevnav.report import curve_summary

    whole, half = tmp_path / "whole", tmp_path / "half"
    for run, last in ((whole, 40), (half, 20)):
        run.mkdir()
        (run / "eval.csv").write_text("step,sr\n" + "".join(f"{s}000,{s / 100}\n" for s in range(10, last + 1, 10)))
        (run / "train.csv").write_text("step,success\n" + "".join(f"{s}000,{s % 2}\n" for s in range(1, last + 2)))
    w = curve_summary(whole, at=(20_000, 41_000, 60_000), budget=40_000)
    assert w["sr_at"] == {20_000: 0.2, 41_000: 0.4, 60_000: w["sr_at"][60_000]}  # 40k is within 5 % of 41k
    assert np.isnan(w["sr_at"][60_000])
    assert w["mean_eval_sr"] == np.mean([0.1, 0.2, 0.3, 0.4])
    assert w["train_success"] == 20 / 40  # the training episodes that ended by 40k, not the one at 41k
    h = curve_summary(half, at=(20_000,), budget=40_000)
    assert h["sr_at"] == {20_000: 0.2} and np.isnan(h["mean_eval_sr"]) and np.isnan(h["train_success"])
    assert np.isnan(curve_summary(tmp_path / "missing", at=(20_000,), budget=40_000)["sr_at"][20_000])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "mean of empty slice" when the budget precedes every evaluation
        early = curve_summary(whole, at=(5,), budget=5)
    assert np.isnan(early["mean_eval_sr"])


def test_results_figure_bars_are_seed_means_with_seed_dots_paper_diamonds_and_floor_lines(tmp_path):
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PathCollection

    from bevnav.report import plot_results, results_figure

    nan = float("nan")
    groups = {"square": [{"method": "sac-b", "values": {"sr": [0.7, 0.9]}, "paper": {"sr": 0.88}},
                         {"method": "bevnav", "values": {"sr": [0.6, nan, 0.8]}, "paper": {"sr": 0.95}}],
              "lobby": [{"method": "bevnav", "values": {"sr": [nan]}, "paper": {"sr": 0.94}}]}  # nothing yet
    fig = results_figure(groups, {"square": {"sr": 0.4}}, metrics=("sr",))
    ax = fig.axes[0]
    bars = sorted((round(p.get_x() + p.get_width() / 2, 3), round(p.get_height(), 3)) for p in ax.patches)
    assert [h for _, h in bars] == [0.8, 0.7]  # sac-b, bevnav (NaN seeds left out); the lobby has no bar
    points = [c for c in ax.collections if isinstance(c, PathCollection)]
    dots = [c.get_offsets() for c in points if c.get_sizes()[0] == 12]
    assert sorted(float(y) for d in dots for y in d[:, 1]) == [0.6, 0.7, 0.8, 0.9]
    diamonds = [c.get_offsets()[0, 1] for c in points if c.get_sizes()[0] == 30]
    assert sorted(diamonds) == [0.88, 0.94, 0.95]  # the paper's numbers, the unmeasured lobby too
    floor = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(floor) == 1 and floor[0].get_segments()[0][0][1] == 0.4
    assert [t.get_text() for t in ax.get_xticklabels()] == ["square", "lobby"]
    plt.close(fig)
    out = plot_results(groups, {}, tmp_path / "r.png")
    assert out.stat().st_size > 4_000  # a drawn figure (a palette PNG: analysis.figures.save_png)
