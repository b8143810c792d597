"""Encoder benchmark: latency of every encoder, preset and sparse backend (JSON).

* ``fwd1_ms``: one cloud, forward, 1 CPU thread, inference mode (deployment on the robot).
* ``fwd64_ms`` / ``fb64_ms``: batch 64, forward / forward + backward (the learner), all threads.
* ``ratios``: the masked dense path against the gather-GEMM rulebook and spconv's forward,
  measured in the same run on the same clouds.
* ``sac_update_ms``: one SAC update at batch 64 around the encoder (critic + encoder step,
  target encoder and critic, actor and temperature steps; CURL-style 50-d head, official
  1024-1024 MLPs): what the ``cpu`` preset must keep under 100 ms.

Clouds are synthetic rooms (``bevnav.perception.synthetic``) with every point on a wall or a
box: the densest grids a 1024-point sensor gives, so the slowest for sparse convolution.
Figures are medians.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch import nn

from bevnav.machine import loadavg, machine_info

TARGET_FWD1_MS = 5.0
TARGET_CPU_SPEEDUP = 3.0
TARGET_SAC_MS = 100.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    parser.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch threads for the batch-64 figures (default: torch's)")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)


def _times_ms(fn, reps: int, warmup: int, sync) -> list[float]:
    for _ in range(warmup):
        fn()
    sync()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        sync()
        times.append(1e3 * (time.perf_counter() - t))
    return times


def _median_ms(fn, reps: int, warmup: int, sync) -> float:
    return round(statistics.median(_times_ms(fn, reps, warmup, sync)), 3)


def _cases(spconv: bool):
    """(encoder name, preset, backend or None)."""
    for preset in ("paper", "cpu"):
        for backend in ("dense", "rulebook") + (("spconv",) if spconv else ()):
            yield "bev", preset, backend
        yield "pointnet", preset, None
        yield "depth", preset, None


def _inputs(name: str, encoder, clouds: torch.Tensor, n: int) -> torch.Tensor:
    if name == "depth":
        from bevnav.perception.depth import crop_hw

        cfg = encoder.config
        g = torch.Generator().manual_seed(0)
        return torch.rand((n, cfg.frames, *crop_hw(cfg.image_size)), generator=g).to(clouds.device)
    return clouds[:n]


def _sac_update(encoder, obs, next_obs, reps, warmup, sync, hidden=1024, feature_dim=50):
    """Median ms of one SAC update (CURL/DrQ conventions) around ``encoder``."""
    device = obs.device
    B = obs.shape[0]
    head = lambda: nn.Sequential(nn.Linear(encoder.out_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())
    mlp = lambda i, o: nn.Sequential(nn.Linear(i, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, o))
    state_dim, act_dim = 4, 2
    critic = nn.ModuleDict({"head": head(), "q1": mlp(feature_dim + state_dim + act_dim, 1),
                            "q2": mlp(feature_dim + state_dim + act_dim, 1)}).to(device)
    actor = nn.ModuleDict({"head": head(), "pi": mlp(feature_dim + state_dim, 2 * act_dim)}).to(device)
    import copy

    target_encoder, target_critic = copy.deepcopy(encoder), copy.deepcopy(critic)
    opt_critic = torch.optim.Adam(list(encoder.parameters()) + list(critic.parameters()), lr=1e-3)
    opt_actor = torch.optim.Adam(actor.parameters(), lr=1e-3)
    log_alpha = torch.zeros((), device=device, requires_grad=True)
    opt_alpha = torch.optim.Adam([log_alpha], lr=1e-4)
    state, action = torch.rand(B, state_dim, device=device), torch.rand(B, act_dim, device=device)
    reward, not_done = torch.rand(B, 1, device=device), torch.ones(B, 1, device=device)

    def q(c, feat, s, a):
        x = torch.cat([c["head"](feat), s, a], 1)
        return c["q1"](x), c["q2"](x)

    def policy(feat, s):
        mu, log_std = actor["pi"](torch.cat([actor["head"](feat), s], 1)).chunk(2, 1)
        std = log_std.clamp(-10, 2).exp()
        u = mu + std * torch.randn_like(mu)
        a = torch.tanh(u)
        logp = (-0.5 * ((u - mu) / std) ** 2 - std.log()).sum(1, keepdim=True)
        return a, logp - torch.log(1 - a.pow(2) + 1e-6).sum(1, keepdim=True)

    def update():
        with torch.no_grad():  # target: y = r + gamma * (min Q' - alpha log pi)
            next_feat = target_encoder(next_obs)
            next_a, next_logp = policy(next_feat, state)
            tq1, tq2 = q(target_critic, next_feat, state, next_a)
            y = reward + 0.99 * not_done * (torch.min(tq1, tq2) - log_alpha.exp() * next_logp)
        feat = encoder(obs)  # the critic loss trains the encoder
        q1, q2 = q(critic, feat, state, action)
        opt_critic.zero_grad(set_to_none=True)
        ((q1 - y) ** 2 + (q2 - y) ** 2).mean().backward()
        opt_critic.step()
        a, logp = policy(feat.detach(), state)  # the actor gets detached features
        aq1, aq2 = q(critic, feat.detach(), state, a)
        opt_actor.zero_grad(set_to_none=True)
        (log_alpha.exp().detach() * logp - torch.min(aq1, aq2)).mean().backward()
        opt_actor.step()
        opt_alpha.zero_grad(set_to_none=True)
        (-log_alpha.exp() * (logp.detach() - 2.0)).mean().backward()
        opt_alpha.step()
        with torch.no_grad():  # EMA targets
            for net, tgt in ((encoder, target_encoder), (critic, target_critic)):
                for p, tp in zip(net.parameters(), tgt.parameters()):
                    tp.lerp_(p, 0.01)

    return _median_ms(update, reps, warmup, sync)


def run(args: argparse.Namespace) -> dict:
    from bevnav.perception import make_encoder, resolve_backend, spconv_available
    from bevnav.perception.synthetic import synthetic_batch

    load_before = loadavg()
    device = torch.device(args.device)
    sync = (lambda: torch.cuda.synchronize()) if device.type == "cuda" else (lambda: None)
    threads = args.threads or torch.get_num_threads()
    reps1, reps64 = (10, 2) if args.quick else (120, 12)
    warm1, warm64 = (3, 1) if args.quick else (5, 1)
    rounds = 1 if args.quick else 3
    torch.manual_seed(args.seed)
    clouds = torch.from_numpy(synthetic_batch(2 * args.batch, seed=args.seed, floor=False)).to(device)
    obs, next_obs = clouds[:args.batch], clouds[args.batch:]
    have_spconv = spconv_available()

    rows = _time_encoders(args, device, obs, threads, have_spconv, sync, rounds, (reps1, warm1), (reps64, warm64))

    def get(name, preset, backend, key):
        for r in rows:
            if (r["encoder"], r["preset"], r["backend"]) == (name, preset, backend):
                return r[key]
        return None

    def ratio(a, b):
        return None if a is None or b is None else round(a / b, 2)

    ratios = {}
    for preset in ("paper", "cpu"):
        for key in ("fwd1_ms", "fwd64_ms", "fb64_ms"):
            ratios[f"{preset}.{key}.dense_over_rulebook"] = ratio(
                get("bev", preset, "dense", key), get("bev", preset, "rulebook", key))
            if have_spconv and key != "fb64_ms":
                ratios[f"{preset}.{key}.dense_over_spconv"] = ratio(
                    get("bev", preset, "dense", key), get("bev", preset, "spconv", key))

    auto = resolve_backend("auto", device)
    torch.set_num_threads(threads)
    sac = {}
    for preset in ("cpu", "paper"):
        enc = make_encoder("bev", preset, backend=auto).to(device)
        sac[f"bev.{preset}"] = _sac_update(enc, obs, next_obs, max(3, reps64), warm64 + 1, sync)
        if preset == "cpu":  # the same update with 256-wide MLPs (a CPU-sized learner)
            sac["bev.cpu.mlp256"] = _sac_update(enc, obs, next_obs, max(3, reps64), warm64 + 1,
                                                sync, hidden=256)

    fwd1_paper = get("bev", "paper", auto, "fwd1_ms")
    speedup = ratio(get("bev", "paper", auto, "fb64_ms"), get("bev", "cpu", auto, "fb64_ms"))
    return {
        "benchmark": "encoders",
        "machine": machine_info(cpu_threads=threads, device=str(device),
                                spconv=_spconv_version() if have_spconv else None,
                                loadavg_1min_before_after=[load_before, loadavg()]),
        "settings": {"batch": args.batch, "quick": args.quick, "reps_single": reps1,
                     "reps_batch": reps64, "rounds": rounds, "auto_backend": auto,
                     "seed": args.seed,
                     "clouds": "synthetic rooms, 1024 points, all on walls/boxes"},
        "encoders": rows,
        "ratios": ratios,
        "sac_update_ms": sac,
        "targets": {
            "paper_bev_fwd1_ms": fwd1_paper, "paper_bev_fwd1_target_ms": TARGET_FWD1_MS,
            "paper_bev_fwd1_ok": fwd1_paper is not None and fwd1_paper <= TARGET_FWD1_MS,
            "cpu_over_paper_fb64_speedup": speedup, "speedup_target": TARGET_CPU_SPEEDUP,
            "speedup_ok": speedup is not None and speedup >= TARGET_CPU_SPEEDUP,
            "cpu_sac_update_ms": sac["bev.cpu"], "cpu_sac_update_target_ms": TARGET_SAC_MS,
            "cpu_sac_update_ok": sac["bev.cpu"] <= TARGET_SAC_MS,
        },
    }


def _time_encoders(args, device, obs, threads: int, have_spconv: bool, sync, rounds: int, single: tuple,
                   batched: tuple) -> list[dict]:
    """One row per encoder case: forward on one cloud, forward and forward + backward on a batch
    (``single`` / ``batched``: repetitions and warm-up calls), each the median over its samples."""
    from bevnav.perception import make_encoder

    (reps1, warm1), (reps64, warm64) = single, batched
    # Build every case, then time them round-robin (``rounds`` passes, each taking a share of
    # the repetitions), so a burst of load from another process spreads over all cases
    # instead of spoiling one; the figure is the median over all the samples.
    cases = []
    for name, preset, backend in _cases(have_spconv):
        kwargs = {"backend": backend} if backend else {}
        enc = make_encoder(name, preset, **kwargs).to(device)
        x1, xb = _inputs(name, enc, obs, 1), _inputs(name, enc, obs, args.batch)

        def fb(enc=enc, xb=xb):
            enc.zero_grad(set_to_none=True)
            enc(xb).sum().backward()

        no_backward = backend == "spconv" and device.type == "cpu"  # spconv's CPU build
        cases.append(({"encoder": name, "preset": preset, "backend": backend,
                       "out_dim": enc.out_dim, "params": sum(p.numel() for p in enc.parameters())},
                      {"fwd1_ms": (lambda enc=enc, x1=x1: enc(x1), 1, True),
                       "fwd64_ms": (lambda enc=enc, xb=xb: enc(xb), threads, True),
                       "fb64_ms": None if no_backward else (fb, threads, False)}))
    samples = {(i, key): [] for i in range(len(cases)) for key in cases[0][1]}
    for r in range(rounds):
        for i, (_, fns) in enumerate(cases):
            for key, spec in fns.items():
                if spec is None:
                    continue
                fn, n_threads, no_grad = spec
                reps, warm = (reps1, warm1) if key == "fwd1_ms" else (reps64, warm64)
                torch.set_num_threads(n_threads)
                with torch.inference_mode(no_grad):
                    samples[i, key] += _times_ms(fn, max(1, reps // rounds), warm, sync)
    torch.set_num_threads(threads)
    rows = []
    for i, (row, fns) in enumerate(cases):
        for key in fns:
            row[key] = round(statistics.median(samples[i, key]), 3) if samples[i, key] else None
        rows.append(row)
    return rows


def _spconv_version() -> str | None:
    try:
        from importlib.metadata import version

        return version("spconv")
    except Exception:
        return None
