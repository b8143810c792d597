"""``bevnav bench train --quick``: a smoke run of the training-throughput benchmark (not a measurement)."""

import argparse
import json

import pytest

from bevnav.bench import train as bench_train
from bevnav.cli import UserError


def test_quick_train_bench_reports_rates_after_the_warmup_with_the_reproduce_recipe():
    parser = argparse.ArgumentParser()
    bench_train.add_arguments(parser)
    result = json.loads(json.dumps(bench_train.run(parser.parse_args(["--quick", "--methods", "sac-b", "bevnav"]))))
    rows = {r["method"]: r for r in result["methods"]}
    # the figures say which CPU made them (runs on two machines of the same size differed 1.7x)
    assert result["machine"]["cpu"] and result["machine"]["cpu_capability"] and result["machine"]["cpus"] >= 1
    assert set(rows) == {"sac-b", "bevnav"} and rows["bevnav"]["aux"] == ["scl", "tcl"]
    for r in rows.values():
        assert r["env_steps_per_s"] > 0 and r["intervals"] >= 1
        # 0.5 updates per env step, once the warm-up is over
        assert abs(r["updates_per_s"] / r["env_steps_per_s"] - 0.5) < 0.05


def test_quick_train_bench_times_past_clouds_beside_none_and_skips_them_for_depth_methods():
    parser = argparse.ArgumentParser()
    bench_train.add_arguments(parser)
    args = parser.parse_args(["--quick", "--methods", "sac-b", "dmcl", "--cloud-history", "0", "2",
                              "--history-stride", "3"])
    rows = [(r["method"], r["cloud_history"], r["history_stride"]) for r in bench_train.run(args)["methods"]]
    assert rows == [("sac-b", 0, None), ("sac-b", 2, 3), ("dmcl", 0, None)]


def test_train_bench_checks_every_run_config_before_the_first_trains_and_names_the_flag():
    parser = argparse.ArgumentParser()
    bench_train.add_arguments(parser)
    for argv, message in ((["--cloud-history", "0", "-1"], "--cloud-history: must be >= 0, got -1"),
                          (["--cloud-history", "0", "3", "--history-stride", "0"], "--history-stride: must be >= 1"),
                          (["--steps", "0"], "--steps: must be >= 1, got 0")):
        # the bad value belongs to a later run (or to all): no run trains first (this would take minutes)
        with pytest.raises(UserError, match=message):
            bench_train.run(parser.parse_args(["--methods", "sac-b", "bevnav", *argv]))
