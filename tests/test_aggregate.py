"""Aggregates over settings and seeds (bevnav/analysis/aggregate.py) and their summary table."""

import json
import math

import numpy as np
import pytest

from bevnav.analysis.aggregate import (aggregate, format_estimate, interval_estimate, iqm,
                                       probability_of_improvement)


def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm(np.arange(1.0, 9.0)) == 4.5  # 1..8: cut 2 at each end, mean of 3, 4, 5, 6
    assert iqm(np.array([0.0, 0.5, 0.6, 100.0])) == 0.55  # one wild value at each end is dropped
    assert iqm(np.array([[1.0, 2.0, 3.0, 10.0], [0.0, 0.0, 1.0, 1.0]]), axis=1).tolist() == [2.5, 0.5]


def test_the_bootstrap_redraws_runs_within_each_setting():
    # two settings of different difficulty: a pooled redraw could take both runs from one, a
    # stratified one never does, so the pooled mean cannot move while each setting's runs agree
    point, lo, hi = interval_estimate([[0.2, 0.2], [0.8, 0.8]], lambda a: a.mean(axis=1))
    assert point == lo == hi == pytest.approx(0.5)
    point, lo, hi = interval_estimate([[0.2, 0.4], [0.8, 0.6]], lambda a: a.mean(axis=1))
    assert point == pytest.approx(0.5) and lo < point < hi
    assert 0.3 <= lo and hi <= 0.7  # the extremes: both settings' low runs, or both high
    again = interval_estimate([[0.2, 0.4], [0.8, 0.6]], lambda a: a.mean(axis=1))
    assert again == (point, lo, hi)  # a fixed generator: the same report every time


def test_one_run_in_a_setting_gives_no_interval_rather_than_a_false_one():
    point, lo, hi = interval_estimate([[0.7], [0.5, 0.9]], lambda a: a.mean(axis=1))
    assert point == pytest.approx(0.7) and math.isnan(lo) and math.isnan(hi)
    assert format_estimate((point, lo, hi)) == "0.70"
    assert math.isnan(probability_of_improvement([[0.7, 0.8]], [[0.6]])[1])


def test_probability_of_improvement_counts_pairs_of_runs_ties_half_and_averages_settings():
    # setting 1: 0.8 beats 0.6 and 0.4, 0.6 ties 0.6 and beats 0.4: (1 + 1 + 0.5 + 1) / 4
    # setting 2: every run of X below every run of Y: 0
    p, lo, hi = probability_of_improvement([[0.8, 0.6], [0.1, 0.2]], [[0.6, 0.4], [0.5, 0.6]])
    assert p == pytest.approx((0.875 + 0.0) / 2) and lo <= p <= hi
    assert probability_of_improvement([[0.3, 0.5]], [[0.3, 0.5]])[0] == 0.5
    x, y = [[0.9, 0.1, 0.4]], [[0.2, 0.5]]
    assert probability_of_improvement(x, y)[0] + probability_of_improvement(y, x)[0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="2 settings for X but 1 for Y"):
        probability_of_improvement([[0.1], [0.2]], [[0.1]])
    with pytest.raises(ValueError, match="at least one run"):
        interval_estimate([[0.1], []], lambda a: a.mean(axis=1))


def test_aggregate_compares_every_configuration_with_the_reference():
    out = {a.label: a for a in aggregate({"bevnav": [[0.8, 0.9], [0.7, 0.6]], "sac-b": [[0.5, 0.6], [0.4, 0.5]]},
                                         "bevnav")}
    assert out["bevnav"].improvement is None and out["bevnav"].runs == 4 and out["bevnav"].seeds == (2, 2)
    assert out["sac-b"].improvement[0] == 1.0  # every bevnav run above every sac-b run, in both settings
    assert out["sac-b"].mean[0] == pytest.approx(0.5)
    assert all(a.improvement is None for a in aggregate({"sac-b": [[0.5, 0.6]]}, "bevnav"))


def test_the_summary_aggregates_each_configuration_seen_in_every_setting(tmp_path):
    from bevnav.reproduce.cache import eval_paths
    from bevnav.reproduce.config import ReproduceConfig
    from bevnav.reproduce.summary import aggregate_lines
    from bevnav.reproduce.tables import Row, Table

    settings = (("square", 0), ("lobby", 5))
    srs = {"bevnav": [[0.8, 0.6], [0.7, 0.5]], "sac-b": [[0.6, 0.4], [0.1, 0.2]], "dmcl": [[0.9], [0.3]],
           "curl-b": [[0.5, 0.5], []]}  # curl-b: never evaluated in the lobby
    rows = []
    for method, per_setting in srs.items():
        for (world, peds), values in zip(settings, per_setting):
            rows.append(Row(method, world, peds, {}))
            for seed, sr in enumerate(values):
                path, _ = eval_paths(tmp_path / f"{method}-s{seed}", world, peds)
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps({"metrics": {"sr": sr}}))
    rc = ReproduceConfig(seeds=2, out=str(tmp_path))
    lines = aggregate_lines([Table("table1", "Table 1", rows)], rc)
    by_method = {line.split(" | ")[1]: line for line in lines[2:]}
    assert list(by_method) == ["bevnav", "sac-b", "dmcl"]  # the reference first; curl-b not in every setting
    cells = [c.strip() for c in by_method["bevnav"].strip("|").split("|")]
    assert cells[:3] == ["Tables 1-2 (2 settings)", "bevnav", "2 x 2"]
    assert cells[3].startswith("0.65 [")  # IQM of 0.8, 0.6, 0.7, 0.5: the mean of 0.6 and 0.7
    assert cells[4] == cells[5] == cells[6] == "–"  # no footprint evaluations; no P(bevnav > bevnav)
    sac_b = [c.strip() for c in by_method["sac-b"].strip("|").split("|")]
    assert sac_b[5].startswith(f"{(0.875 + 1.0) / 2:.2f} [")
    dmcl = [c.strip() for c in by_method["dmcl"].strip("|").split("|")]
    assert dmcl[2:4] == ["1 x 2", "0.60"]  # one seed: the IQM of 0.9 and 0.3 with no interval


def test_the_aggregate_figure_draws_configurations_with_and_without_intervals(tmp_path):
    from bevnav.report import plot_aggregates

    aggs = aggregate({"bevnav": [[0.8, 0.9], [0.7, 0.6]], "dmcl": [[0.5], [0.4]]}, "bevnav")
    out = plot_aggregates({"Tables 1-2, disc": aggs, "Table 3, disc": aggs[:1]}, tmp_path / "a" / "aggregate.png")
    assert out.stat().st_size > 4_000 and out.read_bytes()[:4] == b"\x89PNG"
