"""Policy evaluation on a fixed set of episodes: the paper's metrics (SR, velocity, SPL, reward).

Episodes run in a vector env of ``num_envs`` worlds seeded ``seed + i``; env i plays episodes
i, i + num_envs, ... so the episode set depends only on (world, pedestrians, seed, num_envs,
episodes), never on the policy's speed. Metrics (paper section IV, Anderson et al. 2018):

* SR: fraction of episodes that reach the goal;
* velocity: mean linear velocity over successful episodes (path length / time);
* SPL: (1/N) sum_i S_i L_i / max(P_i, L_i), with L_i the planner's shortest path;
* reward: mean episode return.

Beyond the paper, each episode records its closest approaches and, at a collision, what was hit
(wall or object, random box, pedestrian), at which bearing, how close the P3-DX rectangle was
and, for a pedestrian, whether (and how many steps before) an observation the policy acted on
showed that pedestrian in its cloud: a contact the camera never saw coming, or one it forgot.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch

from bevnav.analysis.social import ProxemicCounter, gap_closer, motion_metrics, social_metrics, time_to_collision
from bevnav.analysis.stats import bootstrap_interval, wilson_interval
from bevnav.deploy.policy import GoalSeeker, planners
from bevnav.envs import make_vec_env
from bevnav.machine import code_version, eval_code
from bevnav.rl.acting import FrameStack, agent_policy, obs_to_torch
from bevnav.robot.sensors import get_sensor
from bevnav.runs import Policy, open_policy, resolve_device
from bevnav.sim.scenario import load_scenario
from bevnav.task import EnvSpec

code_version()  # read the commit and the evaluation code now, as this process loads its code, not at the first report
eval_code()


@dataclass
class EpisodeResult:
    success: bool
    collision: bool
    timeout: bool
    ret: float
    steps: int
    time: float
    path_length: float
    optimal_path_length: float
    min_obstacle_distance: float
    min_pedestrian_distance: float
    trajectory: list
    boxes: list | None = None  # the episode's random boxes (cx, cy, yaw, hx, hy, z0, z1)
    goal: list | None = None  # (x, y) in the world frame
    collided_with: str | None = None  # "static", "box" or "pedestrian" (see _collision)
    collision_bearing: float | None = None  # degrees from the heading to the contact (BatchedWorld.contact_bearing)
    collision_body_clearance: float | None = None  # the P3-DX rectangle's clearance then (m; < 0: it touched)
    # at a pedestrian collision: whether any observation the policy acted on in the episode had
    # the pedestrian it hit in its cloud (BatchedWorld.pedestrians_in_cloud), and how many
    # steps before the contact the last such one came (1: the observation of the last action)
    collision_pedestrian_seen: bool | None = None
    collision_pedestrian_steps_since_seen: int | None = None
    #: at a pedestrian collision: "robot" when the robot moved toward the pedestrian at least as
    #: fast as the pedestrian toward it (it drove into them), "pedestrian" otherwise
    collision_closed_by: str | None = None
    #: with pedestrians: steps the nearest one was in each proxemic zone, and entries into the
    #: intimate and personal zones (:data:`PROXEMIC_ZONES`)
    proxemics: dict | None = None
    motion: dict | None = None  # the robot's own motion: :func:`motion_metrics`


def spl(episodes: list[EpisodeResult]) -> float:
    """Success weighted by path length: failures add 0, a path shorter than L_i counts as 1."""
    if not episodes:
        return float("nan")
    return float(np.mean([e.success * e.optimal_path_length / max(e.path_length, e.optimal_path_length)
                          for e in episodes]))


def summarize(episodes: list[EpisodeResult]) -> dict:
    """The paper's metrics plus collision/timeout rates and time to goal."""
    n = len(episodes)
    succ = [e for e in episodes if e.success]
    return {
        "episodes": n,
        "sr": sum(e.success for e in episodes) / n if n else float("nan"),
        "velocity": float(np.mean([e.path_length / e.time for e in succ])) if succ else float("nan"),
        "spl": spl(episodes),
        "reward": float(np.mean([e.ret for e in episodes])) if n else float("nan"),
        "collision_rate": sum(e.collision for e in episodes) / n if n else float("nan"),
        "timeout_rate": sum(e.timeout for e in episodes) / n if n else float("nan"),
        "time_to_goal": float(np.mean([e.time for e in succ])) if succ else float("nan"),
        # what the collisions hit, as fractions of all episodes (with pedestrian_collision_rate,
        # from summarize_with_ci, they add up to collision_rate)
        "collision_static_rate": sum(e.collided_with == "static" for e in episodes) / n if n else float("nan"),
        "collision_box_rate": sum(e.collided_with == "box" for e in episodes) / n if n else float("nan"),
        # collisions in which the P3-DX rectangle itself touched (with the disc: the rest came
        # only within the disc)
        "collision_body_contact_rate": sum(e.collision_body_clearance is not None and e.collision_body_clearance <= 0
                                           for e in episodes) / n if n else float("nan"),
    }


def _collision(world, e: int, min_pedestrian_distance: float) -> tuple[str, float, float]:
    """What env ``e``'s collision hit, at which bearing, and the P3-DX rectangle's clearance then
    (the env is reset only at the next step, so its robot still touches it). A pedestrian when
    the footprint overlaps one (``pedestrian_collision_rate``'s rule), else the nearest obstacle's
    kind (:meth:`BatchedWorld.nearest_obstacle`)."""
    kind, bearing = world.nearest_obstacle(e)
    return ("pedestrian" if min_pedestrian_distance < 0.0 else kind), bearing, world.rectangle_clearance(e)


def _pedestrian_seen(world, e: int, last_seen: np.ndarray, obs_index: int) -> dict:
    """Whether env ``e``'s policy had the pedestrian its robot hit in an observation it acted
    on (``last_seen``: per pedestrian, the index of the last observation showing it, -1 for
    none; ``obs_index``: the index of the contact's own observation)."""
    seen_at = int(last_seen[world.nearest_pedestrian(e)])
    return {"collision_pedestrian_seen": seen_at >= 0,
            "collision_pedestrian_steps_since_seen": int(obs_index) - seen_at if seen_at >= 0 else None}


def _robot_velocity(world) -> np.ndarray:
    """(E, 2) each robot's velocity in the world frame (its last commanded v along its heading)."""
    return world.vel[:, :1] * np.stack([np.cos(world.pose[:, 2]), np.sin(world.pose[:, 2])], 1)


def _ttc(world) -> np.ndarray:
    """(E,) the time-to-collision of each robot's disc with its pedestrians', the soonest."""
    rel_pos = world.crowd.pos - world.pose[:, None, :2]
    rel_vel = world.crowd.vel - _robot_velocity(world)[:, None]
    return time_to_collision(rel_pos, rel_vel, world.robot.radius + world.pedestrian_radius).min(1)


def _hit(world, e: int, min_pedestrian_distance: float, last_seen: np.ndarray, obs_index: int) -> dict:
    """What env ``e``'s collision hit, where, and for a pedestrian whether (and when) the policy
    had seen it: :class:`EpisodeResult`'s collision fields."""
    hit = dict(zip(("collided_with", "collision_bearing", "collision_body_clearance"),
                   _collision(world, e, min_pedestrian_distance)))
    if hit["collided_with"] == "pedestrian":
        hit.update(_pedestrian_seen(world, e, last_seen, obs_index))
        j = world.nearest_pedestrian(e)
        hit["collision_closed_by"] = gap_closer(world.crowd.pos[e, j] - world.pose[e, :2], _robot_velocity(world)[e],
                                                world.crowd.vel[e, j])
    return hit


#: Version of what an episode set ``(world, pedestrians, episodes, seed, num_envs)`` contains.
#: 2: env i's k-th episode is fixed by the seed alone (sensor noise has its own stream), so
#: every policy meets the same episodes, and the envs' seeds are hashed from (seed, i) so no
#: set repeats a training env's episodes (training seeds env i with ``seed + i``). 1 (before
#: 2026-12-14): episodes after each env's first depended on the policy's earlier episode
#: lengths. Reports carry it; caches compare it.
EPISODE_SET_VERSION = 2
_EVAL_STREAM = 0xE7A1  # namespaces evaluation env seeds away from training's small integers


def episode_env_seeds(seed: int, num_envs: int) -> list[int]:
    """The seeds of the ``num_envs`` envs that play episode set ``seed`` (64-bit hashes of
    ``(seed, i)``, disjoint from the ``seed + i`` a training run gives its envs)."""
    return [int(np.random.SeedSequence((_EVAL_STREAM, seed, i)).generate_state(1, np.uint64)[0] >> 1)
            for i in range(num_envs)]


class _Assignments:
    """Which episode each env of :func:`run_episodes` plays, and the envs' seeds. An episode set:
    env e plays episodes e, e + E, e + 2E, ..., seeded by :func:`episode_env_seeds`. A world
    set: every env is seeded as the one env of the episode set, env e starts in ``worlds[e]``,
    and an env that finishes its world is given the next one not yet handed out (its scenario
    set and its generators reseeded, so each world plays the episode it plays alone), which
    keeps every env busy."""

    def __init__(self, env, episodes: int, worlds: list[str] | None, seed: int):
        self.env, self.episodes, self.worlds = env, episodes, worlds
        E = env.num_envs
        self.playing: list[int | None] = list(range(E))  # None: this env is done
        self.handed = E
        if worlds is None:
            self.seeds = episode_env_seeds(seed, E)
        else:
            self.seeds = episode_env_seeds(seed, 1) * E
            for e in range(1, E):  # env 0 was made in worlds[0]
                env.world.set_scenario(e, load_scenario(worlds[e]))

    def next(self, e: int) -> None:
        """Env ``e`` finished its episode: give it the next one, or none."""
        if self.worlds is None:
            j = self.playing[e] + self.env.num_envs
        else:
            j, self.handed = self.handed, self.handed + 1
            if j < self.episodes:
                self.env.world.set_scenario(e, load_scenario(self.worlds[j]))
                self.env.reseed_env(e, self.seeds[e])
        self.playing[e] = j if j < self.episodes else None


def _result(env, e: int, info: dict, ret: float, min_obs: float, min_ped: float, proxemics, hit: dict) -> EpisodeResult:
    """Env ``e``'s record of the episode that ended this step, with what the loop tracked over it."""
    return EpisodeResult(
        success=bool(info["is_success"][e]), collision=bool(info["collision"][e]),
        timeout=bool(info["timeout"][e]), ret=ret, steps=int(env.core.steps[e]),
        time=float(info["time"][e]), path_length=float(info["path_length"][e]),
        optimal_path_length=float(info["optimal_path_length"][e]), min_obstacle_distance=min_obs,
        min_pedestrian_distance=min_ped, trajectory=list(env.core.trajectories[e]), proxemics=proxemics,
        motion=motion_metrics(env.core.trajectories[e], env.world.robot.dt),
        boxes=env.world.random_boxes(e).tolist(), goal=env.world.goal[e].tolist(), **hit)


def run_episodes(policy, spec: EnvSpec, episodes: int = 20, seed: int = 0, num_envs: int = 10, frame_stack: int = 1,
                 device="cpu", progress: bool = False, frames: list | None = None,
                 worlds: list[str] | None = None) -> list[EpisodeResult]:
    """Play ``episodes`` episodes of the task ``spec`` with ``policy(obs_torch) -> actions (E, 2)``;
    returns them in order.

    The set is ``episodes`` split over ``num_envs`` envs seeded by :func:`episode_env_seeds`:
    episode j is env ``j % num_envs``'s ``j // num_envs``-th, the same for every policy.
    ``frame_stack``: depth frames the policy stacks. ``frames``: a list that receives the
    rendered frames of episode 0 as it is played (the very rollout the results describe,
    batched with the other envs). ``worlds``: one episode in each of these worlds instead (world
    sets; ``spec.world`` is ignored, no pedestrians), ``num_envs`` at a time, episode i the one
    of ``seed`` that a single env plays in ``worlds[i]``."""
    if worlds is not None:
        episodes = len(worlds)
    num_envs = max(1, min(num_envs, episodes))
    env = make_vec_env(spec if worlds is None else spec.replace(world=worlds[0]), num_envs=num_envs)
    plan = _Assignments(env, episodes, worlds, seed)
    results: list[EpisodeResult | None] = [None] * episodes
    obs, info = env.reset(seed=plan.seeds)
    recording = frames is not None
    if recording:
        frames.append(env.render_env(0))
    stack = FrameStack(frame_stack) if frame_stack > 1 else None
    new_ep = np.ones(num_envs, bool)
    ret = np.zeros(num_envs)
    min_obs = np.full(num_envs, np.inf)
    min_ped = np.full(num_envs, np.inf)
    resetting = np.zeros(num_envs, bool)
    # per env and pedestrian: the index (in the episode) of the last observation whose cloud
    # showed it, -1 for none yet; obs_index counts the episode's observations (0 at the reset)
    P = env.world.num_pedestrians
    n_now = env.world.sensor.cfg.num_points  # the current cloud (past clouds follow it with a history)
    last_seen = np.where(env.world.pedestrians_in_cloud(obs["points"][:, :n_now]), 0, -1)
    obs_index = np.zeros(num_envs, np.int64)
    zones = ProxemicCounter(num_envs)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, desc="eval", unit="ep", leave=False)
    while any(j is not None for j in plan.playing):
        actions = policy(obs_to_torch(obs, device, stack, new_ep)).cpu().numpy()
        obs, r, term, trunc, info = env.step(actions)
        # next_step autoreset: an env that ended last step was only reset by this one
        new_ep = resetting
        ret = np.where(resetting, 0.0, ret + r)
        min_obs = np.where(resetting, np.inf, np.minimum(min_obs, info["min_obstacle_distance"]))
        min_ped = np.where(resetting, np.inf, np.minimum(min_ped, info["min_pedestrian_distance"]))
        obs_index = np.where(resetting, 0, obs_index + 1)
        last_seen[resetting] = -1
        if P:  # this step's nearest pedestrian and time-to-collision, for the social metrics
            zones.step(info["min_pedestrian_distance"], resetting, _ttc(env.world))
        for e in np.flatnonzero(term | trunc):
            if plan.playing[e] is not None:
                hit = _hit(env.world, e, min_ped[e], last_seen[e], obs_index[e]) if info["collision"][e] else {}
                results[plan.playing[e]] = _result(env, e, info, float(ret[e]), float(min_obs[e]), float(min_ped[e]),
                                                   zones.record(e, int(env.core.steps[e])) if P else None, hit)
                plan.next(e)
                if bar:
                    bar.update(1)
        if P:  # after the episodes' records: a contact's own observation is never acted on
            last_seen = np.where(env.world.pedestrians_in_cloud(obs["points"][:, :n_now]), obs_index[:, None], last_seen)
        if recording:
            frames.append(env.render_env(0))
            recording = not (term[0] or trunc[0])  # episode 0 is env 0's first
        resetting = term | trunc
    if bar:
        bar.close()
    env.close()
    return results


def episode_dicts(episodes: list[EpisodeResult], with_trajectory: bool = False) -> list[dict]:
    out = []
    for e in episodes:
        d = asdict(e)
        if not with_trajectory:
            d.pop("trajectory")
            d.pop("boxes")
        out.append(json_safe(d))
    return out


def summarize_with_ci(episodes: list[EpisodeResult], seed: int = 0) -> dict:
    """:func:`summarize` plus 95% intervals (``<metric>_ci``) and pedestrian distances."""
    out = summarize(episodes)
    n = len(episodes)
    succ = [e for e in episodes if e.success]
    out["sr_ci"] = wilson_interval(len(succ), n)
    out["collision_rate_ci"] = wilson_interval(sum(e.collision for e in episodes), n)
    out["velocity_ci"] = bootstrap_interval([e.path_length / e.time for e in succ], seed=seed)
    spl_terms = [e.success * e.optimal_path_length / max(e.path_length, e.optimal_path_length) for e in episodes]
    out["spl_ci"] = bootstrap_interval(spl_terms, seed=seed)
    out["reward_ci"] = bootstrap_interval([e.ret for e in episodes], seed=seed)
    out["time_to_goal_ci"] = bootstrap_interval([e.time for e in succ], seed=seed)
    ped = [e.min_pedestrian_distance for e in episodes if np.isfinite(e.min_pedestrian_distance)]
    out["min_pedestrian_distance"] = float(np.min(ped)) if ped else float("nan")
    out["mean_min_pedestrian_distance"] = float(np.mean(ped)) if ped else float("nan")
    # episodes that ended on a pedestrian: a collision with the footprint overlapping one
    # (an overlap always ends the episode, so the episode's minimum is the final step's)
    hit = sum(e.collision and e.min_pedestrian_distance < 0.0 for e in episodes)
    out["pedestrian_collision_rate"] = hit / n if ped and n else float("nan")
    out["pedestrian_collision_rate_ci"] = wilson_interval(hit, n) if ped else (float("nan"), float("nan"))
    out.update(social_metrics(episodes))
    return out


# ------------------------------------------------------------------------------------------
# One call from a policy file to the metrics JSON (used by `bevnav eval` and `bevnav reproduce`)
# ------------------------------------------------------------------------------------------
def json_safe(v):
    """JSON-safe copy: NaN/inf -> None, tuples -> lists, recursively."""
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


SCRIPTED = GoalSeeker.name  # "goal-seeker": the name planner_policy takes (and reports as the method) for it
#: planners that need no training, by the name :func:`planner_policy` takes: the goal-seeker
#: (turns to the goal, ignores the cloud: a floor for SR, whatever it reaches had nothing in
#: the way) and the DWA local planner on the same cloud (the classical baseline)
PLANNERS = planners()


class PlannerAgent:
    """A planner of :data:`PLANNERS` (``planner(points, goal, prev_action) -> action``, as on
    the robot) behind the agent interface: one call per env of the batch."""

    step = 0

    def __init__(self, planner):
        self.planner = planner

    def act(self, obs: dict, deterministic: bool = True):
        points, goals, prev = (obs[k].cpu().numpy() for k in ("points", "goal", "prev_action"))
        actions = [self.planner(p, g, a) for p, g, a in zip(points, goals, prev)]
        return torch.as_tensor(np.stack(actions), dtype=torch.float32)


def planner_policy(name: str, world="square") -> Policy:
    """The planner ``name`` of :data:`PLANNERS` as a :class:`~bevnav.runs.Policy` (``world``: the
    world it is evaluated in by default)."""
    return Policy(PlannerAgent(PLANNERS[name]()), name, EnvSpec(world=world), source=name)


def open_any_policy(source, device="cpu", world="square") -> Policy:
    """A planner's name (:data:`PLANNERS`) or a policy file (:func:`bevnav.runs.open_policy`)."""
    if str(source) in PLANNERS:
        return planner_policy(str(source), world)
    return open_policy(source, device=resolve_device(device))


def evaluate_policy(policy: Policy, spec: EnvSpec | None = None, episodes: int = 100, seed: int = 0,
                    num_envs: int = 10, deterministic: bool = True, device="cpu", progress: bool = False,
                    frames: list | None = None) -> tuple[dict, list[EpisodeResult]]:
    """Run ``policy`` on the fixed episode set ``(spec, episodes, seed, num_envs)`` and return
    ``(report, episodes)``.

    ``spec=None``: the policy's training task as evaluation poses it
    (:meth:`~bevnav.task.EnvSpec.for_evaluation`: its world, sensor, collision model and past
    clouds; the paper's reward, no pedestrians, 500 steps). ``report`` is JSON-ready:
    checkpoint, method, world, training step, the set's definition, ``metrics``
    (:func:`summarize_with_ci`) and ``episodes`` (one dict per episode). ``frames``: see
    :func:`run_episodes`.
    """
    device = resolve_device(device)  # "auto" -> cuda or cpu; cuda without CUDA: one line
    spec = spec or policy.env.for_evaluation()
    with torch.inference_mode():
        eps = run_episodes(agent_policy(policy.agent, deterministic=deterministic), spec, episodes=episodes, seed=seed,
                           num_envs=num_envs, frame_stack=policy.frame_stack, device=device, progress=progress,
                           frames=frames)
    metrics = summarize_with_ci(eps, seed=seed)
    # collisions whose contact lay outside the sensor's horizontal field of view at that step
    half_fov = math.degrees(get_sensor(spec.sensor).hfov) / 2
    blind = sum(e.collision_bearing is not None and abs(e.collision_bearing) > half_fov for e in eps)
    metrics["collision_outside_fov_rate"] = blind / len(eps) if eps else float("nan")
    # pedestrian collisions whose pedestrian no observation the policy acted on had shown
    unseen = sum(e.collision_pedestrian_seen is False for e in eps)
    metrics["collision_pedestrian_unseen_rate"] = unseen / len(eps) if eps else float("nan")
    report = {"checkpoint": policy.source, "method": policy.method, "world": str(spec.world),
              "pedestrians": spec.pedestrians, "sensor": spec.sensor, "collision_model": spec.collision,
              "policy_step": policy.agent.step, "episodes_seed": seed, "episode_set_version": EPISODE_SET_VERSION,
              "num_envs": num_envs, "num_episodes": episodes, "max_steps": spec.max_steps,
              **({"subgoals": spec.subgoals} if spec.subgoals else {}), "deterministic": deterministic, "code": code_version(), "eval_code": eval_code(),
              "torch": torch.__version__, "metrics": json_safe(metrics),
              "episodes": episode_dicts(eps)}
    return report, eps
