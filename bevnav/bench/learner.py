"""Learner benchmark: the cost of one SAC update per method and preset, beside Stable-Baselines3.

* ``methods``: for every method (sac-p, sac-b, drq-b, curl-b, bevnav, dmcl) and preset (``cpu``,
  ``paper``), ``update_ms`` = one ``SACAgent.update`` at batch 64, the median over pairs of
  consecutive updates (the actor, temperature and targets step every 2nd update, so a pair is
  one full cycle); ``update_ms_actor`` / ``update_ms_critic`` split the pair;
  ``sample_ms`` = one ``ReplayBuffer.sample`` as the trainer calls it; ``step_ms`` = both;
  ``act1_ms`` = ``SACAgent.act`` on one observation (1 thread, what the robot runs).
* ``sb3``: Stable-Baselines3's SAC with the same BEV encoder (``SparseDenseBEV`` + the same
  50-d head) as a features extractor, the same 256-256 MLPs, batch 64, SB3's defaults
  otherwise; ``model.train(gradient_steps=2, batch_size=64)`` per gradient step (sampling from
  its replay buffer included), beside our ``sac-b`` sample + update, same threads, same run.
* ``sac-p-allpoints``: ``sac-p`` with PointNet's autograd through every point instead of only
  the points that hold a max (``PointNetEncoder.grad_max_points_only = False``, the reference);
  ``sac-b-allpoints`` / ``bevnav-allpoints``: the same for the BEV encoder's pillar net
  (``PillarFeatureNet``).
* ``sac-b-lnmodules`` / ``bevnav-lnmodules``: the pillar net's passes without autograd through
  ``nn.Linear``, ``nn.LayerNorm`` and ``ReLU`` instead of its folded path
  (``PillarFeatureNet.fold_norm_without_grad = False``, the reference).
* ``bevnav-aux32``: ``bevnav`` with ``--aux-rows 32``; ``sac-b-n3`` / ``bevnav-n3``: both with
  ``--n-step 3`` (= K, so TCL takes s_{t+K} from the TD target's target-encoder pass).
* ``profile``: where a ``bevnav`` update spends its extra time over ``sac-b`` (the second SCL
  view through the encoder, the TCL target encoder), and what batching the two views / the two
  target-encoder inputs into one call would cost.

Replay data is real: random-action steps in Square-World (4 envs) in a sequence-aware buffer,
as the trainer stores them. Cases are timed round-robin (``--rounds`` passes), so a burst of
load from another process spreads over all of them. The agents are fresh (untrained); the
cost of an update does not depend on the weights, only on the clouds.
Run: ``bevnav bench learner --json benchmarks/results/learner.json`` (``--quick``: smoke run).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
import torch

from bevnav.bench.sb3 import SB3Case
from bevnav.machine import loadavg, machine_info
from bevnav.rl.methods import SCALES

METHODS = ("sac-p", "sac-b", "drq-b", "curl-b", "bevnav", "dmcl")
TARGET_BEVNAV_OVER_SACB = 1.5  # a bevnav update (SCL + TCL) costs at most 1.5 sac-b updates
TARGET_SACB_OVER_SB3 = 1.0  # our sac-b update is faster than SB3's SAC with the same encoder


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="few updates, cpu preset only (a smoke run)")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--presets", nargs="+", default=None, choices=list(SCALES),
                        help="default: cpu paper (cpu only with --quick)")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--reps", type=int, default=30, help="timed updates per method, cpu preset (default 30)")
    parser.add_argument("--paper-reps", type=int, default=6, help="timed updates per method, paper preset (default 6)")
    parser.add_argument("--warmup", type=int, default=5, help="untimed updates first (rounded up to even)")
    parser.add_argument("--rounds", type=int, default=3, help="round-robin passes over the cases")
    parser.add_argument("--env-steps", type=int, default=300, help="random-action vector steps to fill the replay")
    parser.add_argument("--num-envs", type=int, default=4)
    parser.add_argument("--threads", type=int, default=None,
                        help="torch threads for every case (default: torch's; use 1 on a loaded machine: "
                             "2 threads on 2 busy cores measured 3-25x slower)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--no-sb3", action="store_true", help="skip the Stable-Baselines3 comparison")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pool", choices=("max", "flatten"), default="flatten",
                        help="BEV latent pooling of the bev methods (default flatten, the training recipe; "
                             "max is the paper's eq. 2)")


# ------------------------------------------------------------------------------------------
def fill_buffers(env_steps: int, num_envs: int, seed: int, depth: bool):
    """Replay buffers (points; depth, for the depth encoder) filled with random-action Square-World steps,
    exactly as :func:`bevnav.train.train` stores them."""
    from bevnav.envs import make_vec_env
    from bevnav.rl.replay import ReplayBuffer, stored_shapes

    rng = np.random.default_rng(seed)
    envs = make_vec_env("square", num_envs=num_envs, seed=seed, depth_image=depth)
    obs, _ = envs.reset()
    shapes = {k: v.shape[1:] for k, v in obs.items()}
    capacity = max(env_steps, 2) * num_envs
    buffers = {"points": ReplayBuffer(capacity, num_envs, stored_shapes(shapes, False), 2)}
    if depth:
        buffers["depth"] = ReplayBuffer(capacity, num_envs, stored_shapes(shapes, True), 2)
    resetting = np.zeros(num_envs, bool)
    episodes = 0
    for _ in range(env_steps):
        actions = rng.uniform(-1.0, 1.0, (num_envs, 2))
        next_obs, reward, term, trunc, _ = envs.step(actions)
        for b in buffers.values():
            b.add(obs, actions, reward, term, trunc, ~resetting)
        resetting = term | trunc
        episodes += int(resetting.sum())
        obs = next_obs
    envs.close()
    return buffers, episodes


def _sampler(cfg, buffers, batch: int, rng, device):
    buf = buffers["depth" if cfg.encoder == "depth" else "points"]
    fs = {"depth": cfg.frame_stack} if cfg.encoder == "depth" and cfg.frame_stack > 1 else None
    return lambda: buf.sample(batch, cfg.horizon, rng, device, fs, sequence="mlr" in cfg.aux,
                              n_step=cfg.n_step, gamma=cfg.gamma)


class _Case:
    """One method at one preset: its agent, its sampler and the timings collected so far."""

    def __init__(self, method: str, preset: str, buffers, batch: int, seed: int, device, **overrides):
        from bevnav.rl.methods import method_config
        from bevnav.rl.sac import SACAgent

        torch.manual_seed(seed)
        self.method, self.preset, self.overrides = method, preset, overrides
        self.cfg = method_config(method, preset, **overrides)
        self.agent = SACAgent(self.cfg, device=device)
        self.sample = _sampler(self.cfg, buffers, batch, np.random.default_rng(seed), device)
        self.step = 0
        self.times = {"sample": [], "update": [], "actor": [], "critic": []}  # per pair, ms

    def run_pairs(self, pairs: int, timed: bool = True) -> None:
        for _ in range(pairs):
            sample_ms, update_ms = [], []
            for _ in range(2):  # step even: critic + actor + targets; odd: critic only
                t0 = time.perf_counter()
                batch = self.sample()
                t1 = time.perf_counter()
                self.agent.update(batch, self.step)
                t2 = time.perf_counter()
                self.step += 1
                sample_ms.append(1e3 * (t1 - t0))
                update_ms.append(1e3 * (t2 - t1))
            if timed:
                self.times["sample"].append(sum(sample_ms) / 2)
                self.times["update"].append(sum(update_ms) / 2)
                self.times["actor"].append(update_ms[0])
                self.times["critic"].append(update_ms[1])

    def gflop(self) -> float:
        """GFLOP of one update, the mean of a pair (actor and targets step every 2nd), as
        ``torch.utils.flop_counter`` counts them: matrix products and convolutions, forward and
        backward; the numba pillar and rulebook kernels are not counted (they do no GEMM)."""
        from torch.utils.flop_counter import FlopCounterMode

        total = 0
        for _ in range(2):
            batch = self.sample()
            with FlopCounterMode(display=False) as counter:
                self.agent.update(batch, self.step)
            self.step += 1
            total += counter.get_total_flops()
        return round(total / 2e9, 3)

    def act_ms(self, reps: int) -> float:
        obs = {k: v[:1] for k, v in self.sample()["obs"].items()}
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return _median_ms(lambda: self.agent.act(obs, deterministic=True), reps, 3)
        finally:
            torch.set_num_threads(threads)

    def row(self, act_reps: int) -> dict:
        med = lambda k: round(statistics.median(self.times[k]), 2)
        return {"method": self.method, "preset": self.preset, "overrides": self.overrides, "encoder": self.cfg.encoder,
                "aux": list(self.cfg.aux), "augment_critic": self.cfg.augment_critic,
                "pool": self.cfg.pool if self.cfg.encoder == "bev" else None,
                "params": sum(p.numel() for p in self.agent.parameters() if p.requires_grad),
                "update_gflop": self.gflop(),
                "update_ms": med("update"), "update_ms_actor": med("actor"), "update_ms_critic": med("critic"),
                "sample_ms": med("sample"), "step_ms": round(med("update") + med("sample"), 2),
                "act1_ms": self.act_ms(act_reps), "pairs": len(self.times["update"])}


def _log(msg: str, t0: float) -> None:
    print(f"bench learner [{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)


def _median_ms(fn, reps: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(1e3 * (time.perf_counter() - t))
    return round(statistics.median(times), 3)


# ------------------------------------------------------------------------------------------
def _profile(case: _Case, reps: int) -> dict:
    """The pieces a bevnav update adds to a sac-b update, each timed alone on a real batch."""
    agent, batch = case.agent, case.sample()
    enc, tgt, shift = agent.encoder, agent.encoder_target, case.cfg.shift
    obs, nxt, fut = batch["obs"], batch["next_obs"], batch["future_obs"]
    cat = lambda a, b: {k: torch.cat([a[k], b[k]]) for k in a}

    def fwd_bwd(o):
        enc.zero_grad(set_to_none=True)
        enc(o, shift=shift).sum().backward()

    def no_grad(module, o):
        with torch.no_grad():
            module(o)

    out = {
        "preset": case.preset,
        "encoder_fwd_bwd_ms": _median_ms(lambda: fwd_bwd(obs), reps),  # SCL view 2 (what it adds)
        "encoder_fwd_bwd_2b_ms": _median_ms(lambda: fwd_bwd(cat(obs, obs)), reps),  # both views in one call
        "target_encoder_fwd_ms": _median_ms(lambda: no_grad(tgt, fut), reps),  # TCL s_{t+K}
        "target_encoder_fwd_2b_ms": _median_ms(lambda: no_grad(tgt, cat(nxt, fut)), reps),  # with the TD target's
        "online_encoder_fwd_nograd_ms": _median_ms(lambda: no_grad(enc, nxt), reps),  # TD target's a' ~ pi(s')
    }
    enc.zero_grad(set_to_none=True)
    return out


def run(args: argparse.Namespace) -> dict:
    threads_before = torch.get_num_threads()
    try:
        return _run(args)
    finally:
        torch.set_num_threads(threads_before)


def _run(args: argparse.Namespace) -> dict:
    from bevnav.perception import resolve_backend

    load_before = loadavg()
    device = torch.device(args.device)
    if args.threads:
        torch.set_num_threads(args.threads)
    threads = torch.get_num_threads()
    presets = args.presets or (["cpu"] if args.quick else ["cpu", "paper"])
    reps = {"cpu": 2 if args.quick else args.reps, "paper": 2 if args.quick else args.paper_reps}
    warm_pairs = {"cpu": 1 if args.quick else max(1, (args.warmup + 1) // 2), "paper": 1}
    rounds = 1 if args.quick else max(1, args.rounds)
    env_steps = 40 if args.quick else args.env_steps
    act_reps, prof_reps = (5, 2) if args.quick else (50, 5)
    methods = list(args.methods)
    with_sb3 = not args.no_sb3 and "cpu" in presets

    t0 = time.perf_counter()
    buffers, episodes = fill_buffers(env_steps, args.num_envs, args.seed, depth="dmcl" in methods)
    fill_s = time.perf_counter() - t0
    _log(f"replay filled: {env_steps} x {args.num_envs} steps, {episodes} episodes ended", t0)

    cases, sb3 = _build_cases(args, presets, methods, buffers, device, with_sb3, env_steps)
    torch.set_num_threads(threads)
    _log(f"{len(cases)} agents and {len(sb3)} SB3 models built, {threads} torch threads", t0)

    _time_cases(cases, sb3, warm_pairs, reps, rounds, t0)
    by_case = {key: {"case": key[0], **c.row(act_reps)} for key, c in cases.items()}
    rows = list(by_case.values())
    profile = {p: _profile(cases["bevnav", p], prof_reps if p == "cpu" else min(prof_reps, 3))
               for p in presets if ("bevnav", p) in cases}
    _log("act latency and profile done", t0)

    targets, sb3_out = _targets(by_case, presets, sb3)

    return {
        "benchmark": "learner",
        "machine": machine_info(torch_threads=threads, device=str(device),
                                stable_baselines3=sb3_out["version"] if sb3_out else None,
                                loadavg_1min_before_after=[load_before, loadavg()]),
        "settings": {"batch": args.batch, "quick": args.quick, "presets": presets, "updates": reps,
                     "warmup_updates": {p: 2 * n for p, n in warm_pairs.items()}, "rounds": rounds, "world": "square",
                     "num_envs": args.num_envs, "env_steps": env_steps, "episodes_in_replay": episodes,
                     "fill_s": round(fill_s, 1), "bev_backend": resolve_backend("auto", device),
                     "act_threads": 1, "seed": args.seed, "pool": args.pool,
                     "update_ms": "median over pairs of consecutive updates, per update (actor/targets every 2nd)"},
        "methods": rows,
        "sb3": sb3_out,
        "profile_bevnav": profile,
        "targets": targets,
    }


def _build_cases(args, presets, methods, buffers, device, with_sb3: bool, env_steps: int) -> tuple[dict, dict]:
    """The timed agents (per method and preset, and the reference cases with one fast path off)
    and the Stable-Baselines3 models."""
    from bevnav.perception import PointNetEncoder
    from bevnav.perception.pillars import PillarFeatureNet

    pool = {"pool": args.pool}  # SACConfig.pool; only the bev encoder reads it
    cases = {(m, p): _Case(m, p, buffers, args.batch, args.seed, device, **pool) for p in presets for m in methods}
    if "bevnav" in methods:
        for p in presets:  # bevnav with its auxiliary losses on half the batch (--aux-rows 32)
            cases["bevnav-aux32", p] = _Case("bevnav", p, buffers, args.batch, args.seed, device,
                                             aux_rows=args.batch // 2, **pool)
    # reference cases, each with one fast path of the encoders off: "allpoints", autograd through
    # every point (the max-points-only default of PointNet, sac-p, and of the BEV encoder's pillar
    # net, every BEV method); "lnmodules", the pillar net's passes without autograd through
    # nn.Linear/LayerNorm/ReLU (its folded path, PillarFeatureNet.fold_norm_without_grad)
    references = (("sac-p", "allpoints", PointNetEncoder, "grad_max_points_only"),
                  ("sac-b", "allpoints", PillarFeatureNet, "grad_max_points_only"),
                  ("bevnav", "allpoints", PillarFeatureNet, "grad_max_points_only"),
                  ("sac-b", "lnmodules", PillarFeatureNet, "fold_norm_without_grad"),
                  ("bevnav", "lnmodules", PillarFeatureNet, "fold_norm_without_grad"))
    for m, name, net, flag in references:
        if m in methods:
            for p in presets:
                cases[f"{m}-{name}", p] = c = _Case(m, p, buffers, args.batch, args.seed, device, **pool)
                for module in c.agent.modules():
                    if isinstance(module, net):
                        setattr(module, flag, False)
    if "bevnav" in methods and "sac-b" in methods:
        for p in presets:  # both with 3-step returns (--n-step 3 = K: TCL reuses the TD target's pass)
            for m in ("sac-b", "bevnav"):
                cases[f"{m}-n3", p] = _Case(m, p, buffers, args.batch, args.seed, device, n_step=3, **pool)
    sb3 = {}
    if with_sb3:
        sb3["default"] = SB3Case(max(4 * args.batch, env_steps), args.batch, args.seed, device, pool=args.pool)
        if not args.quick:  # the other setting of share_features_extractor, for reference
            sb3["shared"] = SB3Case(max(4 * args.batch, env_steps), args.batch, args.seed, device,
                                     share=not sb3["default"].share, pool=args.pool)
    return cases, sb3


def _time_cases(cases: dict, sb3: dict, warm_pairs: dict, reps: dict, rounds: int, t0: float) -> None:
    """Warm every case up, then time them in interleaved rounds (a load change on a shared
    machine hits all alike)."""
    for (m, p), c in cases.items():
        c.run_pairs(warm_pairs[p], timed=False)
    for c in sb3.values():
        c.run_pairs(warm_pairs["cpu"], timed=False)
    _log("warm-up done", t0)
    for r in range(rounds):
        for (m, p), c in cases.items():
            total = max(1, reps[p] // 2)  # pairs over all rounds
            c.run_pairs(total // rounds + (1 if r < total % rounds else 0))
        for c in sb3.values():
            total = max(1, reps["cpu"] // 2)
            c.run_pairs(total // rounds + (1 if r < total % rounds else 0))
        _log(f"round {r + 1}/{rounds} done", t0)


def _targets(by_case: dict, presets, sb3: dict) -> tuple[dict, dict | None]:
    """The ratios the targets are about (bevnav over sac-b, each fast path's gain, ours over
    SB3), and SB3's row beside ours."""
    def get(method, preset, key="update_ms"):
        row = by_case.get((method, preset))
        return None if row is None else row[key]

    def ratio(a, b):
        return None if a is None or b is None else round(a / b, 3)

    targets = {"bevnav_over_sac_b_target": TARGET_BEVNAV_OVER_SACB}
    for p in presets:
        r = ratio(get("bevnav", p), get("sac-b", p))
        targets[f"{p}.bevnav_over_sac_b"] = r
        targets[f"{p}.bevnav_over_sac_b_step"] = ratio(get("bevnav", p, "step_ms"), get("sac-b", p, "step_ms"))
        targets[f"{p}.bevnav_over_sac_b_ok"] = None if r is None else r <= TARGET_BEVNAV_OVER_SACB
        r = ratio(get("bevnav-aux32", p), get("sac-b", p))
        targets[f"{p}.bevnav_aux_rows_half_over_sac_b"] = r
        targets[f"{p}.bevnav_aux_rows_half_over_sac_b_ok"] = None if r is None else r <= TARGET_BEVNAV_OVER_SACB
        r = ratio(get("bevnav-n3", p), get("sac-b-n3", p))
        targets[f"{p}.bevnav_n3_over_sac_b_n3"] = r
        targets[f"{p}.bevnav_n3_over_sac_b_n3_ok"] = None if r is None else r <= TARGET_BEVNAV_OVER_SACB
        targets[f"{p}.sac_p_over_sac_p_allpoints"] = ratio(get("sac-p", p), get("sac-p-allpoints", p))
        targets[f"{p}.sac_b_over_sac_b_allpoints"] = ratio(get("sac-b", p), get("sac-b-allpoints", p))
        targets[f"{p}.bevnav_over_bevnav_allpoints"] = ratio(get("bevnav", p), get("bevnav-allpoints", p))
        targets[f"{p}.sac_b_over_sac_b_lnmodules"] = ratio(get("sac-b", p), get("sac-b-lnmodules", p))
        targets[f"{p}.bevnav_over_bevnav_lnmodules"] = ratio(get("bevnav", p), get("bevnav-lnmodules", p))
    sb3_out = None
    if sb3:
        d = sb3["default"].row()
        s = sb3["shared"].row() if "shared" in sb3 else None
        ours_step, ours_update = get("sac-b", "cpu", "step_ms"), get("sac-b", "cpu")
        sb3_out = dict(d, ours_sac_b_step_ms=ours_step, ours_sac_b_update_ms=ours_update, other_share_setting=s and {
            k: s[k] for k in ("share_features_extractor", "encoders", "train_ms_per_step", "params")})
        r = ratio(ours_step, d["train_ms_per_step"])
        targets["cpu.sac_b_over_sb3"] = r  # ours: sample + update; SB3's train() samples too
        targets["cpu.sac_b_update_only_over_sb3"] = ratio(ours_update, d["train_ms_per_step"])
        if s:
            targets["cpu.sac_b_over_sb3_other_share_setting"] = ratio(ours_step, s["train_ms_per_step"])
        targets["sac_b_over_sb3_target"] = TARGET_SACB_OVER_SB3
        targets["cpu.sac_b_over_sb3_ok"] = None if r is None else r < TARGET_SACB_OVER_SB3
    return targets, sb3_out
