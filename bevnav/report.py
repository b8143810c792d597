"""Reports: learning curves of training runs (PNG), read from their CSV logs."""

from __future__ import annotations

import csv
import pathlib

import numpy as np


def read_csv(path: pathlib.Path) -> dict[str, np.ndarray]:
    """Columns of a CSV log as float arrays (empty cells -> NaN); {} when the file is missing."""
    if not path.exists():
        return {}
    with path.open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    return {k: np.array([float(r[k]) if r[k] not in ("", "nan") else np.nan for r in rows]) for k in rows[0]}


def _eval_episodes(run: pathlib.Path) -> int | None:
    """Episodes per evaluation of a run directory (its config.toml), None when unknown."""
    import tomllib

    try:
        return int(tomllib.loads((run / "config.toml").read_text())["eval_episodes"])
    except (OSError, KeyError, ValueError, tomllib.TOMLDecodeError):
        return None


def rolling(x: np.ndarray, n: int) -> np.ndarray:
    if len(x) == 0:
        return x
    c = np.cumsum(np.insert(x, 0, 0.0))
    k = np.minimum(np.arange(1, len(x) + 1), n)
    return (c[1:] - c[np.arange(1, len(x) + 1) - k]) / k


def plot_curves(runs: list[str | pathlib.Path], out: str | pathlib.Path, title: str | None = None) -> pathlib.Path:
    """Evaluation SR and return, training success (rolling 100 episodes) and the critic /
    auxiliary losses against env steps, one line per run directory."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bevnav.evaluate import wilson_interval

    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    (ax_sr, ax_ret), (ax_train, ax_loss) = axes
    styles = ("-", "--", ":", "-.")  # losses of one run: one colour, one style per loss
    for i, run in enumerate(runs):
        run = pathlib.Path(run)
        label, colour = run.name, f"C{i % 10}"  # one colour per run in every panel
        ev, tr, lo = read_csv(run / "eval.csv"), read_csv(run / "train.csv"), read_csv(run / "losses.csv")
        if ev:
            ax_sr.plot(ev["step"], ev["sr"], "o-", color=colour, label=label)
            n = _eval_episodes(run)
            if n:  # each point is a rate over n episodes: its 95% Wilson interval
                sr_lo, sr_hi = np.array([wilson_interval(round(sr * n), n) for sr in ev["sr"]]).T
                ax_sr.fill_between(ev["step"], sr_lo, sr_hi, color=colour, alpha=0.15, lw=0)
            ax_ret.plot(ev["step"], ev["reward"], "o-", color=colour, label=label)
        if tr:
            ax_train.plot(tr["step"], rolling(tr["success"], 100), color=colour, label=f"{label} success")
            ax_train.plot(tr["step"], rolling(tr["collision"], 100), "--", color=colour, label=f"{label} collision")
        if lo:
            losses = [k for k in lo if k.endswith("_loss") and k != "actor_loss" and np.isfinite(lo[k]).any()]
            for k, style in zip(losses, styles * 2):
                ax_loss.plot(lo["step"], lo[k], style, color=colour, label=f"{label} {k}")
    ax_sr.set(title="evaluation success rate (deterministic policy; band: 95% Wilson)", xlabel="env steps", ylabel="SR", ylim=(-0.02, 1.02))
    ax_ret.set(title="evaluation mean episode return", xlabel="env steps")
    ax_train.set(title="training episodes (rolling 100)", xlabel="env steps", ylim=(-0.02, 1.02))
    ax_loss.set(title="losses", xlabel="env steps", yscale="log")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(title or "bevnav training")
    fig.tight_layout()
    out = pathlib.Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
