"""``bevnav bench learner --quick``: a smoke run of the learner benchmark (not a measurement; ~15 s)."""

import argparse
import importlib.util
import json

from bevnav.bench import learner


def test_quick_learner_bench_times_every_method_and_reports_targets():
    parser = argparse.ArgumentParser()
    learner.add_arguments(parser)
    have_sb3 = importlib.util.find_spec("stable_baselines3") is not None
    args = parser.parse_args(["--quick", "--threads", "1"] + ([] if have_sb3 else ["--no-sb3"]))
    result = json.loads(json.dumps(learner.run(args)))  # JSON-serialisable as written

    rows = {r["case"]: r for r in result["methods"] if r["preset"] == "cpu"}
    assert set(learner.METHODS) <= set(rows) and rows["sac-p-allpoints"]["method"] == "sac-p"
    assert rows["sac-b-allpoints"]["method"] == "sac-b" and result["targets"]["cpu.sac_b_over_sac_b_allpoints"] > 0
    assert rows["bevnav-allpoints"]["method"] == "bevnav" and result["targets"]["cpu.bevnav_over_bevnav_allpoints"] > 0
    assert rows["sac-b-lnmodules"]["method"] == "sac-b" and result["targets"]["cpu.sac_b_over_sac_b_lnmodules"] > 0
    assert result["targets"]["cpu.bevnav_over_bevnav_lnmodules"] > 0
    assert rows["bevnav-aux32"]["method"] == "bevnav" and rows["bevnav-aux32"]["overrides"]["aux_rows"] == 32
    assert rows["sac-b"]["pool"] == rows["bevnav"]["pool"] == "flatten"  # the training recipe's pooling
    assert rows["sac-p"]["pool"] is None
    for r in rows.values():
        assert r["update_ms"] > 0 and r["sample_ms"] > 0 and r["act1_ms"] > 0 and r["update_gflop"] > 0
    # bevnav's update adds SCL's second view and TCL's target pass to sac-b's encoder passes
    assert rows["bevnav"]["update_gflop"] > 1.2 * rows["sac-b"]["update_gflop"]
    assert rows["bevnav-n3"]["update_gflop"] < rows["bevnav"]["update_gflop"]  # TCL reuses the TD target's pass
    assert result["targets"]["cpu.bevnav_over_sac_b"] > 0 and result["targets"]["cpu.sac_p_over_sac_p_allpoints"] > 0
    assert isinstance(result["targets"]["cpu.bevnav_over_sac_b_ok"], bool)
    if have_sb3:
        assert result["sb3"]["train_ms_per_step"] > 0
        assert result["sb3"]["share_features_extractor"] == result["sb3"]["sb3_default_share_features_extractor"]
        assert isinstance(result["targets"]["cpu.sac_b_over_sb3_ok"], bool)
