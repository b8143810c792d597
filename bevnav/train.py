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

import json
import math
import pathlib
import signal
import threading
import time

import numpy as np
import torch

from bevnav.atomic import atomic_write_text
from bevnav.envs import make_vec_env
from bevnav.errors import BevnavError
from bevnav.evaluate import run_episodes, summarize
from bevnav.init_from import init_from_policy, learned_on_differences
from bevnav.machine import log_machine
from bevnav.rl.acting import FrameStack, agent_policy, obs_to_torch
from bevnav.rl.replay import ReplayBuffer, stored_shapes
from bevnav.rl.sac import SACAgent
from bevnav.runlock import run_lock
from bevnav.runlog import (EVAL_FIELDS, PHASES, TRAIN_FIELDS, CSVLog, TrainClock, loss_fields, next_mark, round_log,
                           tensorboard_writer)
from bevnav.runs import (TrainConfig, export_policy, load_agent_state, load_checkpoint,
                         policy_snapshot_path, read_config, resolve_device, save_checkpoint,
                         set_np_rng_state, write_config)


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
    loop = TrainLoop(cfg, out, resume, progress)
    stopped = loop.run()
    if stopped:
        print(f"bevnav train: interrupted at step {loop.step}; checkpoint written to {loop.ckpt_path} "
              f"(continue with --resume {out})")
        if reraise_interrupt:
            raise KeyboardInterrupt
    elif loop.step >= cfg.steps or loop.budget_spent:  # finished (bevnav reproduce reads it)
        atomic_write_text(out / "done.json", json.dumps({"step": loop.step, "updates": loop.updates,
                                                          "train_s": round(loop.clock.train_s(), 1)}) + "\n")
    return loop.last_eval


class TrainLoop:
    """One run's state and its iteration. :meth:`run` repeats, until the step or time budget is
    spent or Ctrl-C: :meth:`update` (the gradient updates due), :meth:`collect` (act and step
    every env, store the transitions), :meth:`log`, :meth:`evaluate` and :meth:`checkpoint`."""

    def __init__(self, cfg: TrainConfig, out: pathlib.Path, resume: bool, progress: bool):
        self.cfg, self.out = cfg, out
        self.device = resolve_device(cfg.device)
        if cfg.threads:
            set_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        self.envs = make_vec_env(cfg.env, num_envs=cfg.num_envs, seed=cfg.seed)
        self.agent = SACAgent(cfg.sac, device=self.device)
        self.obs, _ = self.envs.reset()
        depth = cfg.env.depth_image
        self.buffer = ReplayBuffer(cfg.buffer_size, cfg.num_envs,
                                   stored_shapes({k: v.shape[1:] for k, v in self.obs.items()}, depth), 2)
        self.step, self.updates = 0, 0
        self.refill_until = 0  # no updates before this step (the warm-up; a refill after resuming without replay)
        self.hold_actor_until = cfg.init_hold if cfg.init_from else 0  # critic-only updates before this step
        self.ckpt_path = out / "checkpoint.pt"
        train_s0 = self._restore() if resume else 0.0  # training seconds of the run's earlier starts
        if cfg.init_from and not resume:
            print(f"bevnav train: encoder and actor from {init_from_policy(self.agent, cfg)}; the critic trains "
                  f"alone for {cfg.init_hold} env steps", flush=True)
            for what in learned_on_differences(cfg):
                print(f"bevnav train: note: this run's {what} differs from what the policy learned on", flush=True)
        write_config(cfg, out)  # on resume too: --steps may have been extended
        log_machine(out, self.step)  # the rates this start logs are this machine's
        print(f"bevnav train: {cfg.method} on {cfg.env.world} ({cfg.env.pedestrians} pedestrians), preset "
              f"{cfg.preset}, device {self.device}, {cfg.num_envs} envs; replay buffer {self.buffer.capacity} rows = "
              f"{self.buffer.nbytes / 2**20:.0f} MiB; {sum(p.numel() for p in self.agent.parameters()) / 1e6:.2f} M "
              "parameters" + (f"; resuming at step {self.step}" if resume else ""), flush=True)
        self.loss_log = CSVLog(out / "losses.csv", loss_fields())
        self.eval_log = CSVLog(out / "eval.csv", EVAL_FIELDS)
        self.train_log = CSVLog(out / "train.csv", TRAIN_FIELDS)
        if resume:  # rows logged after the checkpoint will be logged again
            for log in (self.loss_log, self.eval_log, self.train_log):
                log.drop_after(self.step)
        self.writer = tensorboard_writer(out / "tb")
        self.fs = {"depth": cfg.sac.frame_stack} if depth and cfg.sac.frame_stack > 1 else None
        self.stack = FrameStack(cfg.sac.frame_stack) if self.fs else None
        E = cfg.num_envs
        self.resetting, self.first_obs = np.zeros(E, bool), np.ones(E, bool)
        self.ep_ret, self.ep_len = np.zeros(E), np.zeros(E, np.int64)
        self.last_eval: dict = {}
        self.recent_success: list[float] = []
        self.update_debt = 0.0
        self.next_ckpt, self.next_eval, self.next_log = (next_mark(self.step, every) for every in
                                                         (cfg.checkpoint_every, cfg.eval_every, cfg.log_every))
        self.t_start = time.time()
        self.t_log, self.s_log, self.u_log = time.time(), self.step, self.updates
        self.clock = TrainClock(train_s0)
        self.next_eval_s = next_mark(self.clock.train_s(), cfg.eval_every_s) if cfg.eval_every_s else math.inf
        self.info_acc: dict[str, list[float]] = {}
        self.phase_s = dict.fromkeys(PHASES, 0.0)  # seconds of each phase in the current logging interval
        self.budget_spent = False
        self.bar = None
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(total=cfg.steps, initial=self.step, unit="step", dynamic_ncols=True, desc=cfg.method)

    def _restore(self) -> float:
        """Load the checkpoint (agent, optimisers, RNGs, counters, replay); returns its training seconds."""
        cfg, out, agent = self.cfg, self.out, self.agent
        ckpt = load_checkpoint(self.ckpt_path)
        load_agent_state(agent, ckpt["model"], self.ckpt_path)
        for k, o in agent.optimizers.items():
            o.load_state_dict(ckpt["optimizers"][k])
        agent.set_lr(int(ckpt["updates"]))
        set_np_rng_state(self.rng, ckpt["rng"]["numpy"])
        torch.set_rng_state(ckpt["rng"]["torch"])
        self.step, self.updates = int(ckpt["step"]), int(ckpt["updates"])
        replay = out / "replay.npz"
        if replay.exists() and cfg.frozen_buffer_size and self.step > cfg.freeze_encoder_at > 0:
            self.buffer = ReplayBuffer.from_file(replay)  # latents only, as the freeze left it
        elif replay.exists():
            self.buffer.load(replay)
        else:  # e.g. a checkpoint copied to a new machine without its (large) replay buffer
            self.refill_until = self.step + cfg.warmup
            print(f"bevnav train: {out}: no replay.npz; refilling the replay with {cfg.warmup} env steps "
                  f"of the current policy before updating again", flush=True)
        # fresh episodes for the envs, seeded from the run's seed and step
        self.obs, _ = self.envs.reset(seed=cfg.seed + 1000 * (self.step // max(1, cfg.num_envs) + 1))
        return float(ckpt.get("extra", {}).get("train_s", 0.0))

    def run(self) -> bool:
        """Train to the end of the budget; True when Ctrl-C stopped it (the iteration finishes and
        the checkpoint is written first)."""
        cfg = self.cfg
        stop = {"now": False}

        def _sigint(signum, frame):
            stop["now"] = True

        main_thread = threading.current_thread() is threading.main_thread()  # signals: main thread only
        old_handler = signal.signal(signal.SIGINT, _sigint) if main_thread else None
        self.ratio, self.sample_kw = update_plan(cfg, self.agent.frozen, self.buffer)  # changes once: at the freeze
        try:
            while self.step < cfg.steps and not stop["now"] and not self.budget_spent:
                if cfg.freeze_encoder_at and self.step >= cfg.freeze_encoder_at and not self.agent.frozen:
                    self.freeze()
                self.update()  # (the checkpoint boundary is just before these)
                self.collect()
                if self.step >= self.next_log:
                    self.log()
                train_s = self.clock.train_s()
                if self.step >= self.next_eval or train_s >= self.next_eval_s:
                    self.evaluate(train_s)
                if self.step >= self.next_ckpt:
                    self.next_ckpt += cfg.checkpoint_every
                    self.checkpoint()
                # the clock read before the evaluation decides, so the mark at the budget's end is
                # always evaluated (a checkpoint written since may have pushed the clock past it)
                self.budget_spent = bool(cfg.time_budget_s) and train_s >= cfg.time_budget_s
        finally:
            if main_thread:
                signal.signal(signal.SIGINT, old_handler)
            self.close()
        return stop["now"]

    def freeze(self) -> None:
        """SEER: freeze the encoder, store every replay row's latent, switch to the frozen update plan."""
        freeze_encoder(self.agent, self.buffer, self.device, self.fs)
        if self.cfg.frozen_buffer_size and self.agent.encoder.modality in self.buffer.obs:
            self.buffer = self.buffer.resized(self.cfg.frozen_buffer_size, drop=("points", "depth"))
        self.ratio, self.sample_kw = update_plan(self.cfg, self.agent.frozen, self.buffer)
        print(f"bevnav train: encoder frozen at step {self.step}; actor and critic train on stored latents",
              flush=True)

    def update(self) -> None:
        """The gradient updates this iteration owes (``ratio`` per env step, all envs together)."""
        cfg = self.cfg
        if self.step < max(cfg.warmup, self.refill_until) or len(self.buffer) <= self.sample_kw["batch_size"]:
            return
        self.update_debt += self.ratio * cfg.num_envs
        t_phase = time.perf_counter()
        while self.update_debt >= 1.0:
            batch = self.buffer.sample(rng=self.rng, device=self.device, frame_stack=self.fs, n_step=cfg.sac.n_step,
                                       gamma=cfg.sac.gamma, **self.sample_kw)
            info = self.agent.update(batch, self.updates, train_actor=self.step >= self.hold_actor_until)
            self.updates += 1
            self.update_debt -= 1.0
            for k, v in info.items():
                self.info_acc.setdefault(k, []).append(v)
        self.phase_s["update"] += time.perf_counter() - t_phase

    def collect(self) -> None:
        """Act (random actions in the warm-up), step every env once, store the transitions and
        log the episodes that ended."""
        cfg, agent, E = self.cfg, self.agent, self.cfg.num_envs
        t_phase = time.perf_counter()
        # (next_step autoreset: an env that ended last step is only reset by this one)
        obs = self.obs
        if self.step < cfg.warmup and not cfg.init_from:  # a fine-tuned run's warm-up acts with its policy
            actions = self.rng.uniform(-1.0, 1.0, (E, 2))
        elif agent.frozen:  # the replay keeps the latent the policy acted on
            actions, latent = agent.act(obs_to_torch(obs, self.device, self.stack, self.first_obs), return_latent=True)
            obs, actions = {**obs, "latent": latent.cpu().numpy()}, actions.cpu().numpy()
        else:
            actions = agent.act(obs_to_torch(obs, self.device, self.stack, self.first_obs)).cpu().numpy()
        t_env = time.perf_counter()
        next_obs, reward, term, trunc, info = self.envs.step(actions)
        t_store = time.perf_counter()
        self.first_obs = self.resetting  # next_obs opens an episode for the envs reset by this step
        self.buffer.add(obs, actions, reward, term, trunc, ~self.resetting)
        self.phase_s["act"] += t_env - t_phase
        self.phase_s["env"] += t_store - t_env
        self.phase_s["store"] += time.perf_counter() - t_store
        self.ep_ret = np.where(self.resetting, 0.0, self.ep_ret + reward)
        self.ep_len = np.where(self.resetting, 0, self.ep_len + 1)
        for e in np.flatnonzero(term | trunc):
            self.train_log.write({"step": self.step, "return": round(float(self.ep_ret[e]), 3),
                                  "length": int(self.ep_len[e]), "success": int(info["is_success"][e]),
                                  "collision": int(info["collision"][e]), "timeout": int(info["timeout"][e])})
            self.recent_success = (self.recent_success + [float(info["is_success"][e])])[-100:]
            if self.writer:
                self.writer.add_scalar("train/return", self.ep_ret[e], self.step)
        self.resetting = term | trunc
        self.obs = next_obs
        self.step += E
        if self.bar:
            self.bar.update(E)

    def log(self) -> None:
        """A losses.csv row: the interval's mean losses, rates and phase shares."""
        self.next_log += self.cfg.log_every
        now = time.time()
        dt = now - self.t_log
        row = {k: float(np.mean(v)) for k, v in self.info_acc.items()}
        row.update(step=self.step, updates=self.updates, env_steps_per_s=(self.step - self.s_log) / dt,
                   updates_per_s=(self.updates - self.u_log) / dt, lr=self.agent.critic_opt.param_groups[0]["lr"],
                   **{f"{k}_share": v / dt for k, v in self.phase_s.items()})
        self.loss_log.write({k: (round(v, 5) if isinstance(v, float) else v) for k, v in row.items()})
        if self.writer:
            for k, v in row.items():
                if k != "step":
                    self.writer.add_scalar(f"loss/{k}" if k.endswith("loss") else f"train/{k}", v, self.step)
        self.t_log, self.s_log, self.u_log, self.info_acc = now, self.step, self.updates, {}
        self.phase_s = dict.fromkeys(PHASES, 0.0)
        if self.bar:
            recent, last = self.recent_success, self.last_eval
            self.bar.set_postfix(sr_train=f"{np.mean(recent):.2f}" if recent else "-",
                                 sr_eval=f"{last['sr']:.2f}" if last else "-", ups=f"{row['updates_per_s']:.1f}")

    def evaluate(self, train_s: float) -> None:
        """The deterministic policy on the training evaluation set (its time kept off the clock)."""
        cfg = self.cfg
        self.next_eval = next_mark(self.step, cfg.eval_every) if self.step >= self.next_eval else self.next_eval
        if train_s >= self.next_eval_s:
            self.next_eval_s = next_mark(train_s, cfg.eval_every_s)
        with self.clock.excluded() as took:
            self.last_eval = evaluate_agent(self.agent, cfg, self.device, seed=cfg.eval_seed)
        self.last_eval.update(wall_time=round(time.time() - self.t_start, 1), train_s=round(train_s, 1),
                              eval_s=round(took["s"], 1))
        self.eval_log.write({"step": self.step, **{k: round_log(v) for k, v in self.last_eval.items()}})
        if cfg.keep_policies:
            export_policy(policy_snapshot_path(self.out, self.step), self.agent, cfg, self.step, self.last_eval)
        if self.writer:
            for k, v in self.last_eval.items():
                self.writer.add_scalar(f"eval/{k}", v, self.step)

    def checkpoint(self) -> None:
        """checkpoint.pt (atomic), the replay (``save_buffer``) and policy.pt."""
        save_checkpoint(self.ckpt_path, self.agent, self.cfg, self.step, self.updates, self.rng,
                        extra={"train_s": self.clock.train_s()})
        if self.cfg.save_buffer:
            self.buffer.save(self.out / "replay.npz")
        export_policy(self.out / "policy.pt", self.agent, self.cfg, self.step, self.last_eval)

    def close(self) -> None:
        """The last checkpoint, then the progress bar, the envs and TensorBoard closed."""
        if self.bar:
            self.bar.close()
        self.checkpoint()
        self.envs.close()
        if self.writer:
            self.writer.close()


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
    eps = run_episodes(agent_policy(agent), cfg.env, episodes=episodes or cfg.eval_episodes, seed=seed, num_envs=10,
                       frame_stack=cfg.sac.frame_stack, device=device)
    agent.train()
    return summarize(eps)
