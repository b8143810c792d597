"""Policy evaluation on a fixed set of episodes: the paper's metrics (SR, velocity, SPL, reward).

Episodes run in a vector env of ``num_envs`` worlds seeded ``seed + i``; env i plays episodes
i, i + num_envs, ... so the episode set depends only on (world, pedestrians, seed, num_envs,
episodes), never on the policy's speed. Metrics (paper section IV, Anderson et al. 2018):

* SR: fraction of episodes that reach the goal;
* velocity: mean linear velocity over successful episodes (path length / time);
* SPL: (1/N) sum_i S_i L_i / max(P_i, L_i), with L_i the planner's shortest path;
* reward: mean episode return.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch


@dataclass
class Episode:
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


def spl(episodes: list[Episode]) -> float:
    """Success weighted by path length: failures add 0, a path shorter than L_i counts as 1."""
    if not episodes:
        return float("nan")
    return float(np.mean([e.success * e.optimal_path_length / max(e.path_length, e.optimal_path_length)
                          for e in episodes]))


def summarize(episodes: list[Episode]) -> dict:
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
    }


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


def run_episodes(policy, world="square", pedestrians: int = 0, episodes: int = 20, seed: int = 0,
                 num_envs: int = 10, max_steps: int = 500, depth_image: bool = False, frame_stack: int = 1,
                 device="cpu", progress: bool = False, sensor="d435", reward=None) -> list[Episode]:
    """Play ``episodes`` episodes with ``policy(obs_torch) -> actions (E, 2)``; returns them in order."""
    from bevnav.envs import make_vec_env

    num_envs = max(1, min(num_envs, episodes))
    kw = {"reward": reward} if reward is not None else {}
    env = make_vec_env(world, pedestrians=pedestrians, num_envs=num_envs, max_steps=max_steps, seed=seed,
                       depth_image=depth_image, sensor=sensor, **kw)
    share = [len(range(i, episodes, num_envs)) for i in range(num_envs)]
    done_eps: list[list[Episode]] = [[] for _ in range(num_envs)]
    obs, info = env.reset()
    stack = FrameStack(frame_stack) if frame_stack > 1 else None
    new_ep = np.ones(num_envs, bool)
    ret = np.zeros(num_envs)
    min_obs = np.full(num_envs, np.inf)
    min_ped = np.full(num_envs, np.inf)
    resetting = np.zeros(num_envs, bool)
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
        for e in np.flatnonzero(term | trunc):
            if len(done_eps[e]) < share[e]:
                done_eps[e].append(Episode(
                    success=bool(info["is_success"][e]), collision=bool(info["collision"][e]),
                    timeout=bool(info["timeout"][e]), ret=float(ret[e]), steps=int(env.core.steps[e]),
                    time=float(info["time"][e]), path_length=float(info["path_length"][e]),
                    optimal_path_length=float(info["optimal_path_length"][e]),
                    min_obstacle_distance=float(min_obs[e]), min_pedestrian_distance=float(min_ped[e]),
                    trajectory=list(env.core.trajectories[e])))
                if bar:
                    bar.update(1)
        resetting = term | trunc
    if bar:
        bar.close()
    env.close()
    # episode j was played by env j % num_envs as its (j // num_envs)-th episode
    return [done_eps[j % num_envs][j // num_envs] for j in range(episodes)]


def agent_policy(agent, deterministic: bool = True):
    def policy(obs):
        return agent.act(obs, deterministic=deterministic)
    return policy


def episode_dicts(episodes: list[Episode], with_trajectory: bool = False) -> list[dict]:
    out = []
    for e in episodes:
        d = asdict(e)
        if not with_trajectory:
            d.pop("trajectory")
        d = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}
        out.append(d)
    return out
