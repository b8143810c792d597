"""Sequence-aware replay buffer for vector envs.

Rows are stored per env stream, one row per env per vector step: the observation the action
was applied to, the action, the reward and the termination flags. With Gymnasium's
``next_step`` autoreset, the step after an episode ends only resets that env; its row holds
the episode's final observation and is marked ``is_transition = False``. So the observation
that follows row ``t`` is always row ``t + 1`` of the same stream, and a sample

    (o_t, a_t, r_t, term_t, trunc_t, o_{t+1}; a_t .. a_{t+K-1}, o_{t+K})

is valid when rows t .. t+K-1 are transitions of one episode and row t+K belongs to it too.
No sample crosses an episode end. With ``n_step = n > 1`` the SAC transition becomes
``(o_t, a_t, sum_{j<m} gamma^j r_{t+j}, term_{t+m-1}, o_{t+m})`` with ``m <= n`` steps, cut
short where the episode ends (terminated or truncated) or the buffer's newest row is reached,
and ``discount = gamma^m`` for the bootstrap. Points are stored as float16 (6 KB per 1024-point cloud).
"""

from __future__ import annotations

import os
import pathlib
import tempfile

import numpy as np
import torch


def _float_tensor(x: np.ndarray, device) -> torch.Tensor:
    """A gathered (fresh) array as a float32 tensor on ``device``. torch converts float16 about
    10x faster than numpy's ``astype`` here (64 clouds: 0.05 ms against 0.6); the same values."""
    return torch.from_numpy(x).to(device=device, dtype=torch.float32)


def stored_shapes(obs_shapes: dict, depth_encoder: bool) -> dict:
    """The observation entries (name -> shape) a method's replay keeps: the state entries and the
    encoder's input, the cloud or (``depth_encoder``) the depth image, never both."""
    drop = "points" if depth_encoder else "depth"
    return {k: s for k, s in obs_shapes.items() if k != drop}


class ReplayBuffer:
    """Ring buffer of ``capacity`` rows in all, split evenly over ``num_envs`` streams.

    Args:
        obs_shapes: name -> shape of each observation entry (e.g. ``{"points": (1024, 3), "goal": (2,)}``).
        obs_dtypes: name -> numpy dtype used for storage (default float32; ``points`` float16).
        action_dim: size of an action.
    """

    def __init__(self, capacity: int, num_envs: int, obs_shapes: dict[str, tuple[int, ...]], action_dim: int,
                 obs_dtypes: dict[str, np.dtype] | None = None):
        if capacity < num_envs * 2:
            raise ValueError(f"capacity: need at least 2 rows per env ({num_envs * 2}), got {capacity}")
        self.num_envs = num_envs
        self.rows = capacity // num_envs  # rows per stream
        self.capacity = self.rows * num_envs
        dtypes = {"points": np.float16, "depth": np.float16}
        dtypes.update(obs_dtypes or {})
        R, E = self.rows, num_envs
        self.obs = {k: np.zeros((R, E, *s), dtype=dtypes.get(k, np.float32)) for k, s in obs_shapes.items()}
        self.action = np.zeros((R, E, action_dim), np.float32)
        self.reward = np.zeros((R, E), np.float32)
        self.terminated = np.zeros((R, E), bool)
        self.truncated = np.zeros((R, E), bool)
        self.is_transition = np.zeros((R, E), bool)
        self.episode = np.full((R, E), -1, np.int64)
        self.pos = 0  # next row to write
        self.count = 0  # rows written per stream, capped at R
        self._next_episode = np.arange(E, dtype=np.int64)  # episode id of each env's current episode
        self._episode_counter = E

    # ----------------------------------------------------------------------------------
    @property
    def nbytes(self) -> int:
        arrays = list(self.obs.values()) + [self.action, self.reward, self.terminated, self.truncated,
                                            self.is_transition, self.episode]
        return int(sum(a.nbytes for a in arrays))

    def __len__(self) -> int:
        return self.count * self.num_envs

    def add(self, obs: dict[str, np.ndarray], action: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
            truncated: np.ndarray, is_transition: np.ndarray) -> None:
        """Store one vector step. ``is_transition[e]`` is False when env e was only reset this
        step (``obs[e]`` is then the final observation of its episode)."""
        p = self.pos
        for k, buf in self.obs.items():
            buf[p] = obs[k]
        self.action[p] = action
        self.reward[p] = reward
        self.terminated[p] = terminated
        self.truncated[p] = truncated
        self.is_transition[p] = is_transition
        self.episode[p] = self._next_episode
        # an env that was reset this step starts a new episode at the next row
        reset = ~np.asarray(is_transition, bool)
        n = int(reset.sum())
        if n:
            self._next_episode[reset] = self._episode_counter + np.arange(n)
            self._episode_counter += n
        self.pos = (p + 1) % self.rows
        self.count = min(self.count + 1, self.rows)

    # ----------------------------------------------------------------------------------
    def _n_step(self, t: np.ndarray, e: np.ndarray, n: int, gamma: float):
        """Discounted reward sums over up to ``n`` steps from transitions ``(t, e)``; returns
        ``(reward (B,), last row (B,), steps m (B,))``. Step k is added while step k - 1 did not
        end the episode and row t + k is a transition whose successor is written."""
        R = self.rows
        reward = self.reward[t, e].astype(np.float64)
        m = np.ones(len(t), np.int64)
        last = t.copy()
        going = np.ones(len(t), bool)
        oldest = (self.pos - self.count) % R
        for k in range(1, n):
            tk = (t + k) % R
            going &= ~(self.terminated[last, e] | self.truncated[last, e])
            going &= (((tk - oldest) % R) + 1 < self.count) & self.is_transition[tk, e]
            going &= self.episode[tk, e] == self.episode[t, e]
            reward += np.where(going, gamma ** k * self.reward[tk, e], 0.0)
            last = np.where(going, tk, last)
            m += going
        return reward.astype(np.float32), last, m

    def _valid(self, t: np.ndarray, e: np.ndarray, horizon: int) -> np.ndarray:
        """Rows t..t+horizon-1 are transitions of one episode and row t+horizon is in it too."""
        R = self.rows
        # age of row t counted from the oldest row; a sample needs rows up to t + horizon written
        oldest = (self.pos - self.count) % R
        age = (t - oldest) % R
        ok = age + horizon < self.count
        ep = self.episode[t, e]
        for k in range(horizon + 1):
            tk = (t + k) % R
            ok &= self.episode[tk, e] == ep
            if k < horizon:
                ok &= self.is_transition[tk, e]
        return ok

    def sample_indices(self, batch_size: int, horizon: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """(t, e) of ``batch_size`` valid sample starts for a sequence of ``horizon`` steps."""
        if self.count < horizon + 1:
            raise ValueError(f"buffer holds {self.count} rows per env, need {horizon + 1} to sample")
        ts, es, got = [], [], 0
        for _ in range(1000):
            n = max(2 * (batch_size - got), 16)
            oldest = (self.pos - self.count) % self.rows
            t = (oldest + rng.integers(0, self.count, n)) % self.rows
            e = rng.integers(0, self.num_envs, n)
            ok = self._valid(t, e, horizon)
            ts.append(t[ok])
            es.append(e[ok])
            got += int(ok.sum())
            if got >= batch_size:
                break
        else:
            raise ValueError("replay buffer: no valid sequences (episodes shorter than the horizon?)")
        return np.concatenate(ts)[:batch_size], np.concatenate(es)[:batch_size]

    def sample(self, batch_size: int, horizon: int = 0, rng: np.random.Generator | None = None,
               device: torch.device | str = "cpu", frame_stack: dict[str, int] | None = None,
               sequence: bool = False, n_step: int = 1, gamma: float = 0.99,
               entries: tuple[str, ...] | None = None) -> dict:
        """A batch of transitions plus, for ``horizon = K >= 1``, sequences for the auxiliary losses
        (``horizon = 0``: transitions only).

        Every transition is equally likely, terminal ones included (the critic must see them).
        With ``horizon = K >= 1`` the batch also has ``seq_mask`` (B,): the rows whose sample
        reaches K steps ahead inside its episode, and for those rows (in batch order)
        ``actions`` (M, K, A) = a_t .. a_{t+K-1} and ``future_obs`` = o_{t+K}; ``sequence=True``
        adds ``sequence_obs``: o_t .. o_{t+K-1} as (M, K, ...). Returns torch tensors:
        ``obs`` and ``next_obs`` (dicts), ``action`` (B, A), ``reward``, ``terminated``,
        ``truncated`` (B,). ``frame_stack={"depth": 3}`` stacks each image entry with its
        predecessors in the episode (repeating the first frame at episode starts).
        ``n_step > 1``: n-step returns (module docstring); ``reward`` is then the discounted sum,
        ``next_obs`` the observation m steps on, and ``discount`` (B,) is ``gamma^m``.
        ``entries``: the observation entries to gather (default all; e.g. the stored latents
        without the clouds once the encoder is frozen).
        """
        rng = rng if rng is not None else np.random.default_rng()
        t, e = self.sample_indices(batch_size, 1, rng)
        R = self.rows
        stack = frame_stack or {}

        def obs_at(rows, envs):
            return self.gather(rows, envs, device, stack, entries)

        reward, last, m = self._n_step(t, e, n_step, gamma)
        batch = {
            "obs": obs_at(t, e),
            "next_obs": obs_at((t + m) % R, e),
            "action": torch.as_tensor(self.action[t, e], device=device),
            "reward": torch.as_tensor(reward, device=device),
            "terminated": torch.as_tensor(self.terminated[last, e].astype(np.float32), device=device),
            "truncated": torch.as_tensor(self.truncated[last, e].astype(np.float32), device=device),
        }
        if n_step > 1:
            batch["discount"] = torch.as_tensor((gamma ** m).astype(np.float32), device=device)
        if horizon > 0:
            ok = self._valid(t, e, horizon)
            ts, es = t[ok], e[ok]
            batch["seq_mask"] = torch.as_tensor(ok, device=device)
            seq = (ts[:, None] + np.arange(horizon)[None]) % R
            batch["actions"] = torch.as_tensor(self.action[seq, es[:, None]], device=device)
            batch["future_obs"] = obs_at((ts + horizon) % R, es)
            if sequence:
                batch["sequence_obs"] = self._sequence_obs(ts, es, seq, stack, device)
        return batch

    def gather(self, rows: np.ndarray, envs: np.ndarray, device="cpu", frame_stack: dict[str, int] | None = None,
               entries: tuple[str, ...] | None = None) -> dict[str, torch.Tensor]:
        """The observations at ``(rows, envs)`` as float32 tensors (the ``entries`` named, default
        all), image entries named in ``frame_stack`` stacked with their predecessors."""
        stack = frame_stack or {}
        out = {}
        for k in entries or self.obs:
            buf, n = self.obs[k], stack.get(k, 0)
            x = buf[self._stack_rows(rows, envs, n), envs[:, None]] if n > 1 else buf[rows, envs]
            out[k] = _float_tensor(x, device)
        return out

    def add_entry(self, name: str, shape: tuple[int, ...], dtype=np.float32) -> np.ndarray:
        """A new observation entry (zeros) in every row, e.g. the latents of a frozen encoder;
        :meth:`add` then needs it in every observation. Returns its ``(rows, envs, *shape)`` array."""
        if name in self.obs:
            raise ValueError(f"replay buffer: entry {name!r} exists")
        self.obs[name] = np.zeros((self.rows, self.num_envs, *shape), dtype)
        return self.obs[name]

    def resized(self, capacity: int, drop: tuple[str, ...] = ()) -> "ReplayBuffer":
        """A buffer of ``capacity`` rows holding this one's rows, oldest first, without the
        observation entries in ``drop`` (the newest rows where fewer fit); the next row it writes
        follows the newest. Once the encoder is frozen its inputs are dead weight: 10 KiB a row
        with past clouds against 0.2 KiB for a latent, so the same memory holds 50x the history."""
        kept = {k: v for k, v in self.obs.items() if k not in drop}
        out = ReplayBuffer(capacity, self.num_envs, {k: v.shape[2:] for k, v in kept.items()}, self.action.shape[2],
                           {k: v.dtype for k, v in kept.items()})
        order = (self.pos - self.count + np.arange(self.count)) % self.rows  # oldest first
        order = order[max(0, len(order) - out.rows):]
        n = len(order)
        for k, v in kept.items():
            out.obs[k][:n] = v[order]
        for name in ("action", "reward", "terminated", "truncated", "is_transition", "episode"):
            getattr(out, name)[:n] = getattr(self, name)[order]
        out.pos, out.count = n % out.rows, n
        out._next_episode[...], out._episode_counter = self._next_episode, self._episode_counter
        return out

    @classmethod
    def from_file(cls, path: str | os.PathLike) -> "ReplayBuffer":
        """The buffer :meth:`save` wrote to ``path``, with the rows and entries the file holds
        (e.g. one :meth:`resized` after the freeze)."""
        with np.load(path) as z:
            R, E = z["reward"].shape
            entries = {n[len("obs/"):]: (z[n].shape[2:], z[n].dtype) for n in z.files if n.startswith("obs/")}
            action_dim = z["action"].shape[2]
        buf = cls(R * E, E, {k: s for k, (s, _) in entries.items()}, action_dim, {k: d for k, (_, d) in entries.items()})
        buf.load(path)
        return buf

    def written_rows(self) -> np.ndarray:
        """Indices of the rows written so far (every row once the ring has wrapped)."""
        return np.arange(self.count)

    def _stack_rows(self, rows: np.ndarray, envs: np.ndarray, n: int) -> np.ndarray:
        """(B, n) rows of the ``n`` frames that end at ``rows``, oldest first: row r - j where it
        is written and in r's episode, else the episode's first row still held (repeated)."""
        R, oldest = self.rows, self.pos - self.count
        episode = self.episode[rows, envs]
        out = [rows]
        prev = rows
        for _ in range(n - 1):
            cand = (prev - 1) % R
            same = (self.episode[cand, envs] == episode) & (((cand - oldest) % R) < self.count)
            prev = np.where(same, cand, prev)
            out.insert(0, prev)
        return np.stack(out, axis=1)

    def _sequence_obs(self, ts: np.ndarray, es: np.ndarray, rows: np.ndarray, stack: dict, device) -> dict:
        """o_t .. o_{t+horizon-1} of valid sequences (their ``rows`` (M, horizon): t .. t+horizon-1)
        as (M, horizon, ...) tensors. A stacked entry gathers each of the horizon + n - 1 frames
        once and takes the n-frame stacks as windows of them: the steps' stacks overlap (each
        frame is in n of them), and a valid sequence lies in one episode, so step k's stack is
        frames k .. k + n - 1 of the run (the episode-start repeats of :meth:`_stack_rows` fall
        on its first frames only)."""
        out = {}
        for k, buf in self.obs.items():
            n = stack.get(k, 0)
            if n > 1:  # (M, n - 1) frames before t, then the sequence's own rows
                run = np.concatenate([self._stack_rows(ts, es, n)[:, :-1], rows], axis=1)
                frames = _float_tensor(buf[run, es[:, None]], device)
                out[k] = frames.unfold(1, n, 1).movedim(-1, 2)  # (M, horizon, n, ...) view of the run
            else:
                out[k] = _float_tensor(buf[rows, es[:, None]], device)
        return out

    # ----------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write the buffer atomically (npz next to ``path``, then rename)."""
        path = pathlib.Path(path)
        arrays = {f"obs/{k}": v for k, v in self.obs.items()}
        arrays.update(action=self.action, reward=self.reward, terminated=self.terminated, truncated=self.truncated,
                      is_transition=self.is_transition, episode=self.episode,
                      meta=np.array([self.pos, self.count, self._episode_counter], np.int64),
                      next_episode=self._next_episode)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
        os.close(fd)
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    def load(self, path: str | os.PathLike) -> None:
        """Restore a buffer written by :meth:`save` (same capacity, envs and shapes); entries the
        file holds beyond this buffer's (:meth:`add_entry`) are added."""
        with np.load(path) as z:
            for k in self.obs:
                if f"obs/{k}" not in z or z[f"obs/{k}"].shape != self.obs[k].shape:
                    raise ValueError(f"{path}: replay buffer does not match (obs/{k})")
                self.obs[k][...] = z[f"obs/{k}"]
            for name in z.files:  # entries added during the run (add_entry: a frozen encoder's latents)
                k = name[len("obs/"):]
                if name.startswith("obs/") and k not in self.obs:
                    self.obs[k] = np.array(z[name])
            for name in ("action", "reward", "terminated", "truncated", "is_transition", "episode"):
                getattr(self, name)[...] = z[name]
            self.pos, self.count, self._episode_counter = (int(x) for x in z["meta"])
            self._next_episode[...] = z["next_episode"]
