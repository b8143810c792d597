"""A policy over a set of worlds, one episode each: the BARN benchmark
(``bevnav eval POLICY --benchmark barn --worlds 0-199``) and held-out procedural worlds
(``--benchmark proc:clutter --worlds 0-99``: worlds ``proc:clutter:1000000`` to ``1000099``).

BARN, as the challenge runs it: per world the challenge's start and goal (:mod:`bevnav.sim.barn`),
its 100 s limit (1,000 steps of 0.1 s), success as our env defines it (the goal within 0.2 m);
the report adds the mean BARN score (``success * t_opt / clip(t, 2 t_opt, 8 t_opt)``, ``t_opt`` =
the reference path at 2 m/s; at most 0.5) with a bootstrap interval. A procedural world plays
its first episode of episode seed 0 (the clutter family's is fixed, as BARN's; the others draw
start and goal) within 500 steps. Both report SR, collision and timeout rates with Wilson
intervals and every world's outcome; in worlds with ``[[room]]``s (the rooms family) also SR over
the worlds whose goal lies in another room than the start (``sr_other_room``). The robot is ours, not the challenge's Jackal: the P3-DX
(collision by its footprint unless asked otherwise) with the policy's sensor.
"""

from __future__ import annotations

import numpy as np
import torch

from bevnav.analysis.stats import bootstrap_interval, wilson_interval
from bevnav.errors import BevnavError
from bevnav.evaluate import json_safe, open_any_policy, run_episodes
from bevnav.rl.acting import agent_policy
from bevnav.runs import resolve_device
from bevnav.sim.barn import barn_data, barn_ids, barn_score, reference_path_length
from bevnav.sim.procedural import FAMILIES, HELD_OUT, MIXES
from bevnav.sim.scenario import load_scenario

BARN_STEPS = 1000  # the challenge's 100 s at our 0.1 s control period
PROC_STEPS = 500  # a procedural world's limit (Tables 1-2's)
WORLD_BATCH = 10  # worlds played at once (play_worlds)
#: the world sets ``--benchmark`` takes: BARN's, and each procedural family's held-out worlds
BENCHMARKS = ("barn", *(f"proc:{f}" for f in FAMILIES + tuple(MIXES)))


def parse_ids(spec: str) -> list[int]:
    """``"0-199"``, ``"3,17,40-49"`` -> ids; a malformed spec is a one-line error."""
    ids: list[int] = []
    for part in spec.split(","):
        lo, dash, hi = part.strip().partition("-")
        if not lo.isdigit() or (dash and not hi.isdigit()):
            raise BevnavError(f"--worlds {spec}: expected ids and ranges like 0-199 or 3,17,40-49")
        ids += list(range(int(lo), int(hi) + 1)) if dash else [int(lo)]
    return ids


def parse_worlds(spec: str) -> list[int]:
    """BARN world ids (:func:`parse_ids`); an unshipped one is a one-line error."""
    ids = parse_ids(spec)
    shipped = set(barn_ids())
    missing = [i for i in ids if i not in shipped]
    if missing:
        raise BevnavError(f"--worlds {spec}: BARN world {missing[0]} is not shipped "
                          f"(0-{max(shipped)} are; 200-299 are the challenge's held-out worlds)")
    return ids


def play_once(policy, spec, device="cpu", deterministic: bool = True):
    """``policy`` plays one episode of ``spec`` (episode seed 0, one env): its
    :class:`~bevnav.evaluate.EpisodeResult`, the outcome a world set scores per world."""
    with torch.inference_mode():
        return run_episodes(agent_policy(policy.agent, deterministic), spec, episodes=1, seed=0, num_envs=1,
                            frame_stack=policy.frame_stack, device=resolve_device(device))[0]


def play_worlds(policy, spec, worlds: list[str], device="cpu", deterministic: bool = True,
                batch: int = WORLD_BATCH, progress: bool = False) -> list:
    """:func:`play_once` in each of ``worlds`` (``spec`` otherwise), ``batch`` worlds at a time in
    one vector env (an env that finishes its world takes the next): the same episodes, the policy
    and the simulator run once per step for all."""
    if spec.pedestrians or batch == 1:  # a batch of worlds shares one crowd: none, or one world at a time
        if progress:
            from tqdm import tqdm

            worlds = tqdm(worlds, desc="worlds", unit="world", leave=False)
        return [play_once(policy, spec.replace(world=w), device, deterministic) for w in worlds]
    with torch.inference_mode():
        return run_episodes(agent_policy(policy.agent, deterministic), spec, seed=0, num_envs=batch,
                            frame_stack=policy.frame_stack, device=resolve_device(device), worlds=worlds,
                            progress=progress)


def other_room(world: str, start, goal) -> bool | None:
    """Whether ``goal`` lies in another ``[[room]]`` of ``world`` than ``start`` (or in none);
    None for a world without rooms."""
    sc = load_scenario(world)
    return None if not len(sc.rooms) else sc.room_of(*start) != sc.room_of(*goal)


#: a timed-out episode that spent more than this share of its steps stopped (slower than
#: :data:`bevnav.robot.body.STOPPED_SPEED`) is a stall, one that kept moving wandered
STALL_SHARE = 0.5


def _goal_distance(e) -> float:
    """How far from its goal an episode ended (m, the robot's centre)."""
    return float(np.hypot(*(np.asarray(e.trajectory[-1][:2]) - np.asarray(e.goal[:2]))))


def timeouts(rows: list[dict]) -> dict:
    """How the timed-out worlds ended: the share that stalled (:data:`STALL_SHARE`) and the
    median distance left to the goal; empty when none timed out."""
    out = [r for r in rows if r["timeout"]]
    if not out:
        return {}
    return {"timeout_stalled_share": sum(r["stopped_share"] > STALL_SHARE for r in out) / len(out),
            "timeout_goal_distance_median": float(np.median([r["goal_distance"] for r in out]))}


def evaluate_worlds(source, benchmark: str, ids: list[int], collision: str = "footprint", device="cpu",
                    progress: bool = False, subgoals: float | None = None, batch: int = WORLD_BATCH,
                    deterministic: bool = True, max_steps: int | None = None) -> dict:
    """``source`` (a policy file or a planner's name) on world ``i`` of ``benchmark``
    (:data:`BENCHMARKS`) for each ``i`` in ``ids``; a JSON-ready report (the module docstring).
    ``subgoals``: :attr:`~bevnav.task.EnvSpec.subgoals` (None: the policy's own). ``batch``
    worlds play at once (:func:`play_worlds`). ``deterministic=False`` samples the policy's
    actions (torch's generator seeded 0 first, so a rerun samples the same). ``max_steps``: the
    episode limit (None: :data:`BARN_STEPS` for BARN, :data:`PROC_STEPS` for procedural worlds)."""
    if benchmark not in BENCHMARKS:
        raise BevnavError(f"--benchmark {benchmark}: choose from {', '.join(BENCHMARKS)}")
    barn = benchmark == "barn"
    policy = open_any_policy(source, device=device)
    if not deterministic:
        torch.manual_seed(0)
    name = (lambda i: f"barn:{i}") if barn else (lambda i: f"{benchmark}:{HELD_OUT + i}")
    max_steps = max_steps or (BARN_STEPS if barn else PROC_STEPS)
    spec = policy.env.for_evaluation(world=name(ids[0]), max_steps=max_steps,
                                     collision=collision, **({} if subgoals is None else {"subgoals": subgoals}))
    rows = []
    for i, e in zip(ids, play_worlds(policy, spec, [name(i) for i in ids], device, deterministic, batch, progress)):
        row = {"world": i if barn else name(i), "success": e.success, "collision": e.collision,
               "timeout": e.timeout, "time_s": round(e.time, 2), "path_length": round(e.path_length, 2),
               "collided_with": e.collided_with, "goal_distance": round(_goal_distance(e), 2),
               "stopped_share": round(e.motion["stopped_share"], 3)}
        if barn:
            row.update(reference_path_length=round(reference_path_length(i), 2),
                       score=round(barn_score(e.success, e.time, i), 4))
        elif (elsewhere := other_room(name(i), e.trajectory[0], e.goal)) is not None:
            row["other_room"] = elsewhere
        rows.append(row)
    n = len(rows)
    count = lambda k: sum(r[k] for r in rows)
    metrics = {f"{k}_rate" if k != "success" else "sr": count(k) / n for k in ("success", "collision", "timeout")}
    metrics.update({f"{k}_ci": wilson_interval(count(c), n)
                    for k, c in (("sr", "success"), ("collision_rate", "collision"), ("timeout_rate", "timeout"))})
    out = {"benchmark": benchmark, "checkpoint": str(source), "method": policy.method, "sensor": policy.env.sensor,
           "collision_model": collision, "subgoals": spec.subgoals, "deterministic": deterministic,
           "worlds": ids, "num_worlds": n,
           "max_steps": max_steps,
           "robot": "ours: P3-DX (disc 0.3 m or footprint 0.44 x 0.38 m), not the challenge's Jackal"}
    metrics.update(timeouts(rows))
    apart = [r["success"] for r in rows if r.get("other_room")]
    if apart:
        metrics.update(other_room_worlds=len(apart), sr_other_room=sum(apart) / len(apart),
                       sr_other_room_ci=wilson_interval(sum(apart), len(apart)))
    if barn:
        scores = [r["score"] for r in rows]
        metrics.update(score=sum(scores) / n, score_ci=bootstrap_interval(scores))
        out["score_rule"] = barn_data()["score"]
    else:
        out["held_out_seeds"] = f"{benchmark}:{HELD_OUT + min(ids)} .. {benchmark}:{HELD_OUT + max(ids)}"
    return json_safe({**out, "metrics": metrics, "per_world": rows})
