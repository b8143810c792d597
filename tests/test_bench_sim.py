"""``bevnav bench sim --quick``: a smoke run of the simulator benchmark (not a measurement)."""

import argparse
import json

from bevnav.bench import sim


def test_quick_sim_bench_times_each_case_with_each_collision_model():
    parser = argparse.ArgumentParser()
    sim.add_arguments(parser)
    result = json.loads(json.dumps(sim.run(parser.parse_args(["--quick", "--no-crowd", "--envs", "1", "4"]))))
    rows = result["env"]
    assert {r["collision"] for r in rows} == {"disc", "footprint"}
    assert {(r["world"], r["num_envs"], r["driver"]) for r in rows if r["collision"] == "footprint"} == \
        {(w, n, d) for w, _ in sim.CASES for n in (1, 4) for d in ("random", "spin")}
    assert all(r["steps_per_s"] > 0 for r in rows)
