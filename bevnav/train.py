"""Training loop: vector env -> replay buffer -> SAC updates, with evaluation, logs and checkpoints.

Each iteration first runs the due gradient updates, then steps all N envs once. A checkpoint
is taken between iterations (before the updates), so a resumed run's first update sees the
same agent, optimiser, replay buffer and RNG state as the uninterrupted run would.

Files in ``--out``: ``config.toml`` (everything needed to rerun), ``checkpoint.pt`` (latest,
atomic), ``replay.npz`` (with ``--save-buffer``), ``policy.pt`` (encoder + actor for
evaluation and deployment), ``policies/step_NNNNNNN.pt`` (the same, kept at every evaluation
unless ``keep_policies`` is off: ~2 MB each with the cpu preset, so a later 100-episode
evaluation can compare runs at equal steps or re-check the step a 20-episode evaluation
liked), ``train.csv`` / ``eval.csv`` / ``losses.csv``, ``machines.csv`` (the CPU of each start or
resume: ``losses.csv``'s rates are that machine's) and TensorBoard events under ``tb/``; their
formats and readers live in :mod:`bevnav.runs`. With ``time_budget_s`` a run ends after that many
seconds of training (:class:`TrainClock`: evaluations excluded), and ``eval_every_s`` adds
evaluations at wall-clock marks (``bevnav bench learning``).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import pathlib
import signal
import threading
import time

import numpy as np
import torch

from bevnav.atomic import atomic_write_text
from bevnav.errors import BevnavError
from bevnav.evaluate import FrameStack, agent_policy, obs_to_torch, run_episodes, summarize
from bevnav.machine import log_machine
from bevnav.rl.replay import ReplayBuffer, stored_shapes
from bevnav.rl.sac import SACAgent
from bevnav.robot.body import robot_config
from bevnav.runlock import run_lock
from bevnav.runs import (TrainConfig, export_policy, history_kwargs, load_agent_state, load_checkpoint,
                         policy_snapshot_path, read_config, resolve_device, save_checkpoint, set_np_rng_state,
                         write_config)


def reward_config(cfg: TrainConfig):
    from bevnav.envs.core import RewardConfig

    return RewardConfig(velocity_weight=cfg.velocity_weight, progress_weight=cfg.progress_weight)


# ------------------------------------------------------------------------------------------
class CSVLog:
    """Appends rows to a CSV file, writing the header once."""

    def __init__(self, path: pathlib.Path, fields: list[str]):
        self.path, self.fields = path, fields
        if path.exists() and path.stat().st_size:  # a resumed run keeps its file's columns (older code wrote fewer)
            with path.open(newline="") as f:
                self.fields = next(csv.reader(f))
        else:
            with path.open("w", newline="") as f:
                csv.writer(f).writerow(fields)

    def write(self, row: dict) -> None:
        with self.path.open("a", newline="") as f:
            csv.writer(f).writerow([row.get(k, "") for k in self.fields])

    def drop_after(self, step: int) -> int:
        """Remove the rows logged after ``step`` (a resumed run repeats them); returns how many."""
        return drop_rows_after(self.path, step)


def drop_rows_after(path: pathlib.Path, step: int) -> int:
    """Remove the rows of a step-first CSV log (train.csv, eval.csv, losses.csv) after ``step``,
    atomically; returns how many (0 for a missing file)."""
    if not path.exists():
        return 0
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    keep = rows[:1] + [r for r in rows[1:] if r and float(r[0]) <= step]
    if len(keep) == len(rows):
        return 0
    text = io.StringIO(newline="")
    csv.writer(text).writerows(keep)
    atomic_write_text(path, text.getvalue())
    return len(rows) - len(keep)


def loss_fields() -> list[str]:
    """Columns of losses.csv: one ``<name>_loss`` per registered auxiliary loss."""
    from bevnav.rl.aux_losses import AUX_LOSSES

    return (["step", "updates", "critic_loss", "actor_loss", "alpha", "entropy", "q"]
            + [f"{name}_loss" for name in AUX_LOSSES] + ["env_steps_per_s", "updates_per_s", "lr"]
            + [f"{phase}_share" for phase in PHASES])


#: the parts of a training iteration whose share of the interval's wall-clock losses.csv logs:
#: replay sampling and gradient updates, the policy's forward pass, the envs' step (what an
#: actor-learner split could overlap), and the replay insert
PHASES = ("update", "act", "env", "store")


#: ``wall_time``: seconds since the start, evaluations included; ``train_s``: seconds of training
#: (evaluations excluded, summed over resumes: what ``eval_every_s`` and ``time_budget_s`` count);
#: ``eval_s``: this evaluation's own seconds
EVAL_FIELDS = ["step", "sr", "velocity", "spl", "reward", "collision_rate", "timeout_rate", "time_to_goal",
               "wall_time", "train_s", "eval_s"]
TRAIN_FIELDS = ["step", "return", "length", "success", "collision", "timeout"]


# ------------------------------------------------------------------------------------------
def train(cfg: TrainConfig, resume: bool = False, progress: bool = True, reraise_interrupt: bool = False,
          overwrite: bool = False) -> dict:
    """Run (or continue) a training run; returns the last evaluation metrics.

    Ctrl-C (SIGINT, main thread) ends the run cleanly: the current iteration finishes and the
    checkpoint is written. Then it returns, or with ``reraise_interrupt`` raises
    ``KeyboardInterrupt`` (for callers that must stop too, as ``bevnav reproduce --serial``).
    Another process training ``cfg.out`` at the same time is a :class:`~bevnav.runlock.RunLocked`
    error (:func:`bevnav.runlock.run_lock`), and so is a new run (``resume=False``) into a
    directory that holds a trained one (:data:`TRAINED_FILES`), unless ``overwrite`` (``bevnav
    reproduce`` restarting a run of the same configuration that lost its checkpoint).
    """
    out = pathlib.Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    with run_lock(out):
        if not (resume or overwrite):
            refuse_trained(out)
        return _train(cfg, out, resume, progress, reraise_interrupt)


#: what a run directory holds once it has trained: a new run there would overwrite it
TRAINED_FILES = ("checkpoint.pt", "policy.pt", "done.json")


def refuse_trained(out: pathlib.Path) -> None:
    """:class:`BevnavError` when ``out`` already holds a trained run (one line: which, how far,
    what to do); a directory with only the logs of a run that never reached its first
    checkpoint has nothing to lose."""
    found = [name for name in TRAINED_FILES if (out / name).exists()]
    if not found:
        return
    try:
        old = read_config(out)
        what = f"a {old.method} run"
    except BevnavError:
        what = "a run"
    done = out / "done.json"
    step = json.loads(done.read_text()).get("step") if done.exists() else None
    where = f" (done at step {step})" if step is not None else " (part done)"
    raise BevnavError(f"{out}: already holds {what}{where}; continue it with --resume {out}, "
                      "or train into another --out (nothing was overwritten)")


def _train(cfg: TrainConfig, out: pathlib.Path, resume: bool, progress: bool, reraise_interrupt: bool) -> dict:
    from bevnav.envs import make_vec_env

    device = resolve_device(cfg.device)
    if cfg.threads:
        set_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    depth = cfg.sac.encoder == "depth"
    envs = make_vec_env(cfg.world, pedestrians=cfg.pedestrians, num_envs=cfg.num_envs, max_steps=cfg.max_steps,
                        sensor=cfg.sensor, robot=robot_config(cfg.collision), seed=cfg.seed, depth_image=depth,
                        reward=reward_config(cfg), **history_kwargs(cfg))
    agent = SACAgent(cfg.sac, device=device)
    obs, _ = envs.reset()
    shapes = stored_shapes({k: v.shape[1:] for k, v in obs.items()}, depth)
    buffer = ReplayBuffer(cfg.buffer_size, cfg.num_envs, shapes, 2)
    step, updates = 0, 0
    train_s0 = 0.0  # training seconds (evaluations excluded) of the run's earlier starts
    refill_until = 0  # no updates before this step (the warm-up; a refill after resuming without replay)
    ckpt_path = out / "checkpoint.pt"
    if resume:
        ckpt = load_checkpoint(ckpt_path)
        load_agent_state(agent, ckpt["model"], ckpt_path)
        for k, o in agent.optimizers.items():
            o.load_state_dict(ckpt["optimizers"][k])
        agent.set_lr(int(ckpt["updates"]))
        set_np_rng_state(rng, ckpt["rng"]["numpy"])
        torch.set_rng_state(ckpt["rng"]["torch"])
        step, updates = int(ckpt["step"]), int(ckpt["updates"])
        train_s0 = float(ckpt.get("extra", {}).get("train_s", 0.0))
        if (out / "replay.npz").exists():
            buffer.load(out / "replay.npz")
        else:  # e.g. a checkpoint copied to a new machine without its (large) replay buffer
            refill_until = step + cfg.warmup
            print(f"bevnav train: {out}: no replay.npz; refilling the replay with {cfg.warmup} env steps "
                  f"of the current policy before updating again", flush=True)
        # fresh episodes for the envs, seeded from the run's seed and step
        obs, _ = envs.reset(seed=cfg.seed + 1000 * (step // max(1, cfg.num_envs) + 1))
    write_config(cfg, out)  # on resume too: --steps may have been extended
    log_machine(out, step)  # the rates this start logs are this machine's
    print(f"bevnav train: {cfg.method} on {cfg.world} ({cfg.pedestrians} pedestrians), preset {cfg.preset}, "
          f"device {device}, {cfg.num_envs} envs; replay buffer {buffer.capacity} rows = "
          f"{buffer.nbytes / 2**20:.0f} MiB; {sum(p.numel() for p in agent.parameters()) / 1e6:.2f} M parameters"
          + (f"; resuming at step {step}" if resume else ""), flush=True)

    loss_log = CSVLog(out / "losses.csv", loss_fields())
    eval_log = CSVLog(out / "eval.csv", EVAL_FIELDS)
    train_log = CSVLog(out / "train.csv", TRAIN_FIELDS)
    if resume:  # rows logged after the checkpoint will be logged again
        for log in (loss_log, eval_log, train_log):
            log.drop_after(step)
    writer = _tensorboard(out / "tb")
    fs = {"depth": cfg.sac.frame_stack} if depth and cfg.sac.frame_stack > 1 else None
    stack = FrameStack(cfg.sac.frame_stack) if fs else None
    E = cfg.num_envs
    resetting = np.zeros(E, bool)
    first_obs = np.ones(E, bool)
    ep_ret, ep_len = np.zeros(E), np.zeros(E, np.int64)
    last_eval: dict = {}
    recent_success: list[float] = []
    update_debt = 0.0
    next_ckpt, next_eval, next_log = (next_mark(step, every) for every in
                                      (cfg.checkpoint_every, cfg.eval_every, cfg.log_every))
    t_start, t_log, s_log, u_log = time.time(), time.time(), step, updates
    clock = TrainClock(train_s0)
    next_eval_s = next_mark(clock.train_s(), cfg.eval_every_s) if cfg.eval_every_s else math.inf
    info_acc: dict[str, list[float]] = {}
    phase_s = dict.fromkeys(PHASES, 0.0)  # seconds of each phase in the current logging interval
    stop = {"now": False}

    def _sigint(signum, frame):  # finish the iteration, checkpoint, exit cleanly
        stop["now"] = True

    main_thread = threading.current_thread() is threading.main_thread()  # signals: main thread only
    old_handler = signal.signal(signal.SIGINT, _sigint) if main_thread else None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.steps, initial=step, unit="step", dynamic_ncols=True, desc=cfg.method)

    def checkpoint():
        save_checkpoint(ckpt_path, agent, cfg, step, updates, rng, extra={"train_s": clock.train_s()})
        if cfg.save_buffer:
            buffer.save(out / "replay.npz")
        export_policy(out / "policy.pt", agent, cfg, step, last_eval)

    budget_spent = False
    ratio, sample_kw = update_plan(cfg, agent.frozen, buffer)  # changes once: at the freeze
    try:
        while step < cfg.steps and not stop["now"] and not budget_spent:
            if cfg.freeze_encoder_at and step >= cfg.freeze_encoder_at and not agent.frozen:
                freeze_encoder(agent, buffer, device, fs)
                ratio, sample_kw = update_plan(cfg, agent.frozen, buffer)
                print(f"bevnav train: encoder frozen at step {step}; actor and critic train on stored latents",
                      flush=True)
            # ---- 1. gradient updates due (the checkpoint boundary is just before these) ----
            if step >= max(cfg.warmup, refill_until) and len(buffer) > sample_kw["batch_size"]:
                update_debt += ratio * E
                t_phase = time.perf_counter()
                while update_debt >= 1.0:
                    batch = buffer.sample(rng=rng, device=device, frame_stack=fs, n_step=cfg.sac.n_step,
                                          gamma=cfg.sac.gamma, **sample_kw)
                    info = agent.update(batch, updates)
                    updates += 1
                    update_debt -= 1.0
                    for k, v in info.items():
                        info_acc.setdefault(k, []).append(v)
                phase_s["update"] += time.perf_counter() - t_phase
            # ---- 2. act and step every env ----
            t_phase = time.perf_counter()
            # (next_step autoreset: an env that ended last step is only reset by this one)
            if step < cfg.warmup:
                actions = rng.uniform(-1.0, 1.0, (E, 2))
            elif agent.frozen:  # the replay keeps the latent the policy acted on
                actions, latent = agent.act(obs_to_torch(obs, device, stack, first_obs), return_latent=True)
                obs, actions = {**obs, "latent": latent.cpu().numpy()}, actions.cpu().numpy()
            else:
                actions = agent.act(obs_to_torch(obs, device, stack, first_obs)).cpu().numpy()
            t_env = time.perf_counter()
            next_obs, reward, term, trunc, info = envs.step(actions)
            t_store = time.perf_counter()
            first_obs = resetting  # next_obs opens an episode for the envs reset by this step
            buffer.add(obs, actions, reward, term, trunc, ~resetting)
            phase_s["act"] += t_env - t_phase
            phase_s["env"] += t_store - t_env
            phase_s["store"] += time.perf_counter() - t_store
            ep_ret = np.where(resetting, 0.0, ep_ret + reward)
            ep_len = np.where(resetting, 0, ep_len + 1)
            for e in np.flatnonzero(term | trunc):
                train_log.write({"step": step, "return": round(float(ep_ret[e]), 3), "length": int(ep_len[e]),
                                 "success": int(info["is_success"][e]), "collision": int(info["collision"][e]),
                                 "timeout": int(info["timeout"][e])})
                recent_success = (recent_success + [float(info["is_success"][e])])[-100:]
                if writer:
                    writer.add_scalar("train/return", ep_ret[e], step)
            resetting = term | trunc
            obs = next_obs
            step += E
            if bar:
                bar.update(E)
            # ---- 3. logs, evaluation, checkpoints ----
            if step >= next_log:
                next_log += cfg.log_every
                now = time.time()
                row = {k: float(np.mean(v)) for k, v in info_acc.items()}
                row.update(step=step, updates=updates, env_steps_per_s=(step - s_log) / (now - t_log),
                           updates_per_s=(updates - u_log) / (now - t_log), lr=agent.critic_opt.param_groups[0]["lr"],
                           **{f"{k}_share": v / (now - t_log) for k, v in phase_s.items()})
                loss_log.write({k: (round(v, 5) if isinstance(v, float) else v) for k, v in row.items()})
                if writer:
                    for k, v in row.items():
                        if k != "step":
                            writer.add_scalar(f"loss/{k}" if k.endswith("loss") else f"train/{k}", v, step)
                t_log, s_log, u_log, info_acc = now, step, updates, {}
                phase_s = dict.fromkeys(PHASES, 0.0)
                if bar:
                    bar.set_postfix(sr_train=f"{np.mean(recent_success):.2f}" if recent_success else "-",
                                    sr_eval=f"{last_eval['sr']:.2f}" if last_eval else "-",
                                    ups=f"{row['updates_per_s']:.1f}")
            train_s = clock.train_s()
            if step >= next_eval or train_s >= next_eval_s:
                next_eval = next_mark(step, cfg.eval_every) if step >= next_eval else next_eval
                next_eval_s = next_mark(train_s, cfg.eval_every_s) if train_s >= next_eval_s else next_eval_s
                with clock.excluded() as took:
                    last_eval = evaluate_agent(agent, cfg, device, seed=cfg.eval_seed)
                last_eval.update(wall_time=round(time.time() - t_start, 1), train_s=round(train_s, 1),
                                 eval_s=round(took["s"], 1))
                eval_log.write({"step": step, **{k: _round(v) for k, v in last_eval.items()}})
                if cfg.keep_policies:
                    export_policy(policy_snapshot_path(out, step), agent, cfg, step, last_eval)
                if writer:
                    for k, v in last_eval.items():
                        writer.add_scalar(f"eval/{k}", v, step)
            if step >= next_ckpt:
                next_ckpt += cfg.checkpoint_every
                checkpoint()
            # the clock read before the evaluation decides, so the mark at the budget's end is
            # always evaluated (a checkpoint written since may have pushed the clock past it)
            budget_spent = bool(cfg.time_budget_s) and train_s >= cfg.time_budget_s
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, old_handler)
        if bar:
            bar.close()
        checkpoint()
        envs.close()
        if writer:
            writer.close()
    if stop["now"]:
        print(f"bevnav train: interrupted at step {step}; checkpoint written to {ckpt_path} "
              f"(continue with --resume {out})")
        if reraise_interrupt:
            raise KeyboardInterrupt
    elif step >= cfg.steps or budget_spent:  # the step or time budget is spent: finished (bevnav reproduce reads it)
        atomic_write_text(out / "done.json", json.dumps({"step": step, "updates": updates,
                                                          "train_s": round(clock.train_s(), 1)}) + "\n")
    return last_eval


def set_threads(n: int) -> None:
    """Use ``n`` threads for torch and for numba's parallel kernels (the ray cast of 4+ envs).

    Both must be capped: numba's parallel kernels run on the OpenMP pool torch loaded, and with
    their default of one thread per core a run capped at one torch thread still kept a second
    thread spinning at OpenMP barriers. Two such runs on the 2-core machine made 6.7 and 13 env
    steps/s (bevnav, drq-b) instead of 25-28 and 30-34 (docs/learning_speed.md, "Two runs at once").
    """
    import numba

    torch.set_num_threads(n)
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))


def next_mark(x: float, every: float) -> float:
    """The first multiple of ``every`` after ``x`` (the next log, evaluation or checkpoint)."""
    return (x // every + 1) * every


class TrainClock:
    """Seconds of training: wall-clock since the start plus ``offset`` (earlier starts), less the
    spans run inside :meth:`excluded` (evaluations), so a wall-clock budget or evaluation mark
    measures learning, not the cost of measuring it."""

    def __init__(self, offset: float = 0.0):
        self.t0, self.offset, self.paused = time.perf_counter(), offset, 0.0

    def train_s(self) -> float:
        return self.offset + time.perf_counter() - self.t0 - self.paused

    @contextlib.contextmanager
    def excluded(self):
        """Time the block apart: ``with clock.excluded() as took: ...``, then ``took["s"]``."""
        took, t = {"s": 0.0}, time.perf_counter()
        try:
            yield took
        finally:
            took["s"] = time.perf_counter() - t
            self.paused += took["s"]


def update_plan(cfg: TrainConfig, frozen: bool, buffer: ReplayBuffer) -> tuple[float, dict]:
    """Updates per env step and the replay-sample arguments: the method's, or once the encoder
    is frozen (SEER) the stored latents' (no clouds or images, no sequences: the auxiliary
    losses train only the encoder)."""
    if frozen:
        latents = tuple(k for k in buffer.obs if k not in ("points", "depth"))
        return cfg.frozen_updates_per_step, {"batch_size": cfg.frozen_batch_size, "horizon": 0, "entries": latents}
    return cfg.updates_per_step, {"batch_size": cfg.sac.batch_size, "horizon": cfg.sac.horizon,
                                  "sequence": "mlr" in cfg.sac.aux}


@torch.no_grad()
def freeze_encoder(agent: SACAgent, buffer: ReplayBuffer, device, frame_stack: dict | None = None,
                   chunk: int = 256) -> None:
    """Freeze the agent's encoder (:meth:`~bevnav.rl.sac.SACAgent.freeze_encoder`) and give every
    written replay row its observation's latent (a replay saved after the freeze has them)."""
    agent.freeze_encoder()
    if "latent" in buffer.obs:
        return
    store = buffer.add_entry("latent", (agent.cfg.feature_dim,))
    rows, envs = (a.ravel() for a in np.meshgrid(buffer.written_rows(), np.arange(buffer.num_envs), indexing="ij"))
    for i in range(0, len(rows), chunk):
        r, e = rows[i:i + chunk], envs[i:i + chunk]
        obs = buffer.gather(r, e, device, frame_stack, entries=(agent.encoder.modality,))  # the encoder's input only
        store[r, e] = agent.encoder(obs).cpu().numpy()


def evaluate_agent(agent: SACAgent, cfg: TrainConfig, device, episodes: int | None = None, seed: int = 10_000) -> dict:
    """Deterministic-policy evaluation on a fixed episode set (default seed 10000, unseen in training)."""
    agent.eval()
    eps = run_episodes(agent_policy(agent), world=cfg.world, pedestrians=cfg.pedestrians,
                       episodes=episodes or cfg.eval_episodes, seed=seed, num_envs=10, max_steps=cfg.max_steps,
                       depth_image=cfg.sac.encoder == "depth", frame_stack=cfg.sac.frame_stack, device=device,
                       reward=reward_config(cfg), sensor=cfg.sensor, robot=robot_config(cfg.collision),
                       **history_kwargs(cfg))
    agent.train()
    return summarize(eps)


def _round(v):
    return round(v, 4) if isinstance(v, float) and math.isfinite(v) else v


def _tensorboard(path: pathlib.Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional: CSV logs are always written
        return None
    return SummaryWriter(str(path))
