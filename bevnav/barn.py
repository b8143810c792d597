"""The BARN benchmark: a policy over a range of BARN worlds, one fixed episode each, as the
challenge runs it (``bevnav eval POLICY --benchmark barn --worlds 0-199``).

Per world: the challenge's start and goal (:mod:`bevnav.sim.barn`), its 100 s limit (1,000
steps of 0.1 s), success as our env defines it (the goal within 0.2 m). The report gives SR,
collision and timeout rates with Wilson intervals, and the mean BARN score (``success * t_opt /
clip(t, 2 t_opt, 8 t_opt)``, ``t_opt`` = the reference path at 2 m/s; at most 0.5) with a
bootstrap interval, and every world's outcome. The robot is ours, not the challenge's Jackal:
the P3-DX (collision by its footprint unless asked otherwise) with the policy's sensor.
"""

from __future__ import annotations

from bevnav.analysis.stats import bootstrap_interval, wilson_interval
from bevnav.evaluate import evaluate_policy, json_safe, open_any_policy
from bevnav.sim.barn import barn_data, barn_ids, barn_score, reference_path_length

BARN_STEPS = 1000  # the challenge's 100 s at our 0.1 s control period


def parse_worlds(spec: str) -> list[int]:
    """``"0-199"``, ``"3,17,40-49"`` -> world ids; a bad or unshipped id is a one-line error."""
    from bevnav.errors import BevnavError

    ids: list[int] = []
    for part in spec.split(","):
        lo, dash, hi = part.strip().partition("-")
        if not lo.isdigit() or (dash and not hi.isdigit()):
            raise BevnavError(f"--worlds {spec}: expected ids and ranges like 0-199 or 3,17,40-49")
        ids += list(range(int(lo), int(hi) + 1)) if dash else [int(lo)]
    shipped = set(barn_ids())
    missing = [i for i in ids if i not in shipped]
    if missing:
        raise BevnavError(f"--worlds {spec}: BARN world {missing[0]} is not shipped "
                          f"(0-{max(shipped)} are; 200-299 are the challenge's held-out worlds)")
    return ids


def evaluate_barn(checkpoint, worlds: list[int], collision: str = "footprint", device="cpu",
                  progress: bool = False) -> dict:
    """``checkpoint`` (a policy file or ``"goal-seeker"``) on each BARN world in ``worlds``; a
    JSON-ready report (see the module docstring)."""
    policy = open_any_policy(checkpoint, device=device)
    rows = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(worlds), desc="barn", unit="world", leave=False)
    for w in worlds:
        spec = policy.env.for_evaluation(world=f"barn:{w}", max_steps=BARN_STEPS, collision=collision)
        report, eps = evaluate_policy(policy, spec, episodes=1, seed=0, num_envs=1, device=device)
        e = eps[0]
        rows.append({"world": w, "success": e.success, "collision": e.collision, "timeout": e.timeout,
                     "time_s": round(e.time, 2), "path_length": round(e.path_length, 2),
                     "reference_path_length": round(reference_path_length(w), 2),
                     "score": round(barn_score(e.success, e.time, w), 4), "collided_with": e.collided_with})
        if bar:
            bar.update(1)
    if bar:
        bar.close()
    n = len(rows)
    count = lambda k: sum(r[k] for r in rows)
    scores = [r["score"] for r in rows]
    metrics = {"sr": count("success") / n, "sr_ci": wilson_interval(count("success"), n),
               "collision_rate": count("collision") / n, "collision_rate_ci": wilson_interval(count("collision"), n),
               "timeout_rate": count("timeout") / n, "timeout_rate_ci": wilson_interval(count("timeout"), n),
               "score": sum(scores) / n, "score_ci": bootstrap_interval(scores)}
    return json_safe({
        "benchmark": "barn", "checkpoint": str(checkpoint), "method": policy.method, "sensor": policy.env.sensor,
        "collision_model": collision, "worlds": worlds, "num_worlds": n, "max_steps": BARN_STEPS,
        "robot": "ours: P3-DX (disc 0.3 m or footprint 0.44 x 0.38 m), not the challenge's Jackal",
        "score_rule": barn_data()["score"], "metrics": metrics, "per_world": rows,
    })
