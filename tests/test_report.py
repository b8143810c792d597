"""Learning-curve plots from run directories' CSV logs."""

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
