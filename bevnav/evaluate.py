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

from bevnav.analysis.stats import bootstrap_interval, wilson_interval
from bevnav.deploy.policy import GoalSeeker, planners
from bevnav.machine import code_version, eval_code
from bevnav.robot.body import wrap_angle
from bevnav.runs import history_kwargs, load_policy, resolve_device
from bevnav.sim.sensors import get_sensor
from bevnav.sim.world import robot_config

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
    #: with pedestrians: steps the nearest one was in each proxemic zone, and entries into the
    #: intimate and personal zones (:data:`PROXEMIC_ZONES`)
    proxemics: dict | None = None
    motion: dict | None = None  # the robot's own motion: :func:`motion_metrics`


#: Hall's proxemic zones (Hall 1966, as social navigation benchmarks score them: Francis et al.
#: 2023, SocNavBench), on the free distance between the robot's body and the nearest
#: pedestrian's: intimate < 0.45 m, personal 0.45-1.2 m, social 1.2-3.6 m
PROXEMIC_ZONES = {"intimate": (0.0, 0.45), "personal": (0.45, 1.2), "social": (1.2, 3.6)}
STOPPED_SPEED = 0.05  # m/s: slower than this counts as stopped


def motion_metrics(trajectory, dt: float) -> dict:
    """The robot's motion from its positions every ``dt`` s: mean |acceleration| (m/s^2) and
    |jerk| (m/s^3) of the position's finite differences, path irregularity (rad/m: the turning of
    the direction of travel per metre, SocNavBench's), and the share of steps slower than
    :data:`STOPPED_SPEED`. NaN where the episode is too short for a difference."""
    p = np.asarray(trajectory, np.float64).reshape(-1, 2)
    vel = np.diff(p, axis=0) / dt
    acc = np.diff(vel, axis=0) / dt
    jerk = np.diff(acc, axis=0) / dt
    speed = np.hypot(*vel.T) if len(vel) else np.zeros(0)
    moving = vel[speed > STOPPED_SPEED]
    heading = np.arctan2(moving[:, 1], moving[:, 0])
    turns = np.abs(wrap_angle(np.diff(heading)))
    length = float(speed.sum() * dt)
    mean_norm = lambda x: float(np.mean(np.hypot(*x.T))) if len(x) else float("nan")
    return {"acceleration": mean_norm(acc), "jerk": mean_norm(jerk),
            "path_irregularity": float(turns.sum() / length) if length > 0.1 else float("nan"),
            "stopped_share": float(np.mean(speed < STOPPED_SPEED)) if len(speed) else float("nan")}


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


class FrameStack:
    """Keeps the last ``n`` depth frames of each env for acting (the replay buffer rebuilds the
    same stacks from its rows); the first frame of an episode is repeated."""

    def __init__(self, n: int):
        self.n = n
        self.frames = None

    def __call__(self, depth: np.ndarray, new_episode: np.ndarray) -> np.ndarray:
        if self.frames is None:
            self.frames = np.repeat(depth[:, None], self.n, axis=1)
        else:
            self.frames = np.concatenate([self.frames[:, 1:], depth[:, None]], axis=1)
            self.frames[new_episode] = np.repeat(depth[new_episode][:, None], self.n, axis=1)
        return self.frames


def obs_to_torch(obs: dict, device, stack: FrameStack | None = None, new_episode=None) -> dict:
    out = {k: torch.as_tensor(np.asarray(v, np.float32), device=device) for k, v in obs.items()}
    if stack is not None and "depth" in obs:
        out["depth"] = torch.as_tensor(stack(obs["depth"], new_episode).astype(np.float32), device=device)
    return out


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


def run_episodes(policy, world="square", pedestrians: int = 0, episodes: int = 20, seed: int = 0,
                 num_envs: int = 10, max_steps: int = 500, depth_image: bool = False, frame_stack: int = 1,
                 device="cpu", progress: bool = False, sensor="d435", reward=None,
                 frames: list | None = None, robot=None, history=None) -> list[EpisodeResult]:
    """Play ``episodes`` episodes with ``policy(obs_torch) -> actions (E, 2)``; returns them in order.

    The set is ``episodes`` split over ``num_envs`` envs seeded by :func:`episode_env_seeds`:
    episode j is env ``j % num_envs``'s ``j // num_envs``-th, the same for every policy.
    ``frames``: a list that receives the rendered frames of episode 0 as it is played (the
    very rollout the results describe, batched with the other envs). ``history``: the env's past
    clouds (:class:`bevnav.robot.history.HistoryConfig`), as the policy was trained with."""
    from bevnav.envs import make_vec_env

    num_envs = max(1, min(num_envs, episodes))
    kw = {"reward": reward} if reward is not None else {}
    if robot is not None:  # a bevnav.sim.world.RobotConfig (the collision model)
        kw["robot"] = robot
    env = make_vec_env(world, pedestrians=pedestrians, num_envs=num_envs, max_steps=max_steps,
                       depth_image=depth_image, sensor=sensor, history=history, **kw)
    share = [len(range(i, episodes, num_envs)) for i in range(num_envs)]
    done_eps: list[list[EpisodeResult]] = [[] for _ in range(num_envs)]
    obs, info = env.reset(seed=episode_env_seeds(seed, num_envs))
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
    zone_steps = np.zeros((num_envs, len(PROXEMIC_ZONES)), np.int64)  # steps the nearest pedestrian was in each zone
    entries = np.zeros((num_envs, 2), np.int64)  # entries into the intimate and the personal zone (or closer)
    was_inside = np.zeros((num_envs, 2), bool)
    dt = env.world.robot.dt
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, desc="eval", unit="ep", leave=False)
    while any(len(d) < s for d, s in zip(done_eps, share)):
        actions = policy(obs_to_torch(obs, device, stack, new_ep)).cpu().numpy()
        obs, r, term, trunc, info = env.step(actions)
        # next_step autoreset: an env that ended last step was only reset by this one
        new_ep = resetting
        ret = np.where(resetting, 0.0, ret + r)
        min_obs = np.where(resetting, np.inf, np.minimum(min_obs, info["min_obstacle_distance"]))
        min_ped = np.where(resetting, np.inf, np.minimum(min_ped, info["min_pedestrian_distance"]))
        obs_index = np.where(resetting, 0, obs_index + 1)
        last_seen[resetting] = -1
        zone_steps[resetting] = 0
        entries[resetting] = 0
        was_inside[resetting] = False
        if P:  # this step's nearest pedestrian, for the proxemic metrics
            d = info["min_pedestrian_distance"][:, None]  # (E, 1)
            live = ~resetting[:, None]  # a reset's step opens the next episode: not this one's
            lo, hi = np.array(list(PROXEMIC_ZONES.values())).T  # (zones,) each
            zone_steps += live & (d >= lo) & (d < hi)
            inside = live & (d < hi[:2])  # inside the intimate, the personal zone (or closer)
            entries += inside & ~was_inside
            was_inside = inside
        for e in np.flatnonzero(term | trunc):
            if len(done_eps[e]) < share[e]:
                hit = {}  # what a collision hit, where, and for a pedestrian whether it was seen
                if info["collision"][e]:
                    hit = dict(zip(("collided_with", "collision_bearing", "collision_body_clearance"),
                                   _collision(env.world, e, min_ped[e])))
                    if hit["collided_with"] == "pedestrian":
                        hit.update(_pedestrian_seen(env.world, e, last_seen[e], obs_index[e]))
                done_eps[e].append(EpisodeResult(
                    success=bool(info["is_success"][e]), collision=bool(info["collision"][e]),
                    timeout=bool(info["timeout"][e]), ret=float(ret[e]), steps=int(env.core.steps[e]),
                    time=float(info["time"][e]), path_length=float(info["path_length"][e]),
                    optimal_path_length=float(info["optimal_path_length"][e]),
                    min_obstacle_distance=float(min_obs[e]), min_pedestrian_distance=float(min_ped[e]),
                    trajectory=list(env.core.trajectories[e]),
                    proxemics=_proxemics(zone_steps[e], entries[e], int(env.core.steps[e])) if P else None,
                    motion=motion_metrics(env.core.trajectories[e], dt),
                    boxes=env.world.boxes[e, env.world.num_static_boxes:].tolist(),
                    goal=env.world.goal[e].tolist(), **hit))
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
    # episode j was played by env j % num_envs as its (j // num_envs)-th episode
    return [done_eps[j % num_envs][j // num_envs] for j in range(episodes)]


def _proxemics(zone_steps: np.ndarray, entries: np.ndarray, steps: int) -> dict:
    """One episode's proxemic record: each zone's share of its steps, and zone entries."""
    out = {f"{z}_share": float(k) / max(steps, 1) for z, k in zip(PROXEMIC_ZONES, zone_steps)}
    out.update(intimate_entries=int(entries[0]), personal_entries=int(entries[1]))
    return out


def agent_policy(agent, deterministic: bool = True):
    def policy(obs):
        return agent.act(obs, deterministic=deterministic)
    return policy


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


def social_metrics(episodes: list[EpisodeResult]) -> dict:
    """Means over the episodes of the proxemic shares and zone entries (with pedestrians), the
    robot's acceleration, jerk, path irregularity and stopped share, and the path-length ratio
    (path / planner's shortest path) of the successful episodes. Definitions and sources:
    docs/reference.md, "Social-navigation metrics"."""
    mean = lambda xs: float(np.nanmean(xs)) if len(xs) and not np.all(np.isnan(xs)) else float("nan")
    out = {}
    prox = [e.proxemics for e in episodes if e.proxemics]
    for key in ([f"{z}_share" for z in PROXEMIC_ZONES] + ["intimate_entries", "personal_entries"]):
        out[f"proxemic_{key}"] = mean(np.array([p[key] for p in prox], np.float64))
    motion = [e.motion for e in episodes if e.motion]
    for key in ("acceleration", "jerk", "path_irregularity", "stopped_share"):
        out[key] = mean(np.array([m[key] for m in motion], np.float64))
    ratio = [e.path_length / e.optimal_path_length for e in episodes if e.success and e.optimal_path_length > 0]
    out["path_length_ratio"] = mean(np.array(ratio, np.float64))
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


SCRIPTED = GoalSeeker.name  # "goal-seeker": what evaluate_policy takes (and reports as the method) for it
#: planners that need no training, by the name evaluate_policy takes in place of a checkpoint:
#: the goal-seeker (turns to the goal, ignores the cloud: a floor for SR, whatever it reaches had
#: nothing in the way) and the DWA local planner on the same cloud (the classical baseline)
PLANNERS = planners()


class PlannerAgent:
    """A planner of :data:`PLANNERS` (``planner(points, goal, prev_action) -> action``, as on
    the robot) behind the agent interface: one call per env of the batch."""

    step = 0

    def __init__(self, planner):
        self.planner = planner

    def act(self, obs: dict, deterministic: bool = True):
        import torch

        points, goals, prev = (obs[k].cpu().numpy() for k in ("points", "goal", "prev_action"))
        actions = [self.planner(p, g, a) for p, g, a in zip(points, goals, prev)]
        return torch.as_tensor(np.stack(actions), dtype=torch.float32)


def scripted_config(world: str = "square", method: str = SCRIPTED):
    """A minimal stand-in for a run's config: what evaluation reads from it."""
    from types import SimpleNamespace

    return SimpleNamespace(method=method, world=world, sensor="d435",
                           sac=SimpleNamespace(encoder="scripted", frame_stack=1))


def evaluate_policy(checkpoint, world=None, pedestrians: int = 0, episodes: int = 100, seed: int = 0,
                    num_envs: int = 10, max_steps: int = 500, deterministic: bool = True, device="cpu",
                    progress: bool = False, frames: list | None = None, collision: str | None = None):
    """Run a trained policy on the fixed episode set ``(world, pedestrians, episodes, seed,
    num_envs)`` and return ``(report, episodes, agent, cfg)``.

    ``checkpoint`` a name of :data:`PLANNERS` (``"goal-seeker"``, ``"dwa"``) evaluates that planner instead of a
    trained policy.
    ``report`` is JSON-ready: checkpoint, method, world, training step, the set's definition,
    ``metrics`` (:func:`summarize_with_ci`) and ``episodes`` (one dict per episode).
    ``world=None`` evaluates in the training world, ``collision=None`` with the training
    collision model (``"disc"`` or ``"footprint"``, :data:`bevnav.sim.world.COLLISION_MODELS`).
    ``frames``: see :func:`run_episodes`.
    """
    device = resolve_device(device)  # "auto" -> cuda or cpu; cuda without CUDA: one line
    if str(checkpoint) in PLANNERS:
        agent, cfg = PlannerAgent(PLANNERS[str(checkpoint)]()), scripted_config(world or "square", str(checkpoint))
    else:
        agent, cfg = load_policy(checkpoint, device=device)
    world = world or cfg.world
    collision = collision or getattr(cfg, "collision", "disc")  # default: the model it was trained with
    with torch.inference_mode():
        eps = run_episodes(agent_policy(agent, deterministic=deterministic), world=world, pedestrians=pedestrians,
                           episodes=episodes, seed=seed, num_envs=num_envs, max_steps=max_steps,
                           depth_image=cfg.sac.encoder == "depth", frame_stack=cfg.sac.frame_stack, device=device,
                           progress=progress, frames=frames, sensor=cfg.sensor, robot=robot_config(collision),
                           **history_kwargs(cfg))
    metrics = summarize_with_ci(eps, seed=seed)
    # collisions whose contact lay outside the sensor's horizontal field of view at that step
    half_fov = math.degrees(get_sensor(cfg.sensor).hfov) / 2
    blind = sum(e.collision_bearing is not None and abs(e.collision_bearing) > half_fov for e in eps)
    metrics["collision_outside_fov_rate"] = blind / len(eps) if eps else float("nan")
    # pedestrian collisions whose pedestrian no observation the policy acted on had shown
    unseen = sum(e.collision_pedestrian_seen is False for e in eps)
    metrics["collision_pedestrian_unseen_rate"] = unseen / len(eps) if eps else float("nan")
    report = {"checkpoint": str(checkpoint), "method": cfg.method, "world": str(world), "pedestrians": pedestrians,
              "sensor": cfg.sensor, "collision_model": collision,
              "policy_step": agent.step, "episodes_seed": seed, "episode_set_version": EPISODE_SET_VERSION,
              "num_envs": num_envs, "num_episodes": episodes, "max_steps": max_steps,
              "deterministic": deterministic, "code": code_version(), "eval_code": eval_code(),
              "torch": torch.__version__, "metrics": json_safe(metrics),
              "episodes": episode_dicts(eps)}
    return report, eps, agent, cfg
