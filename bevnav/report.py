"""Reports: learning curves of training runs (PNG), read from their CSV logs."""

from __future__ import annotations

import csv
import math
import pathlib

import numpy as np

from bevnav.analysis.figures import save_png
from bevnav.analysis.stats import wilson_interval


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
    return _save(fig, axes.flat, title or "bevnav training", out)


def _save(fig, axes, title: str, out) -> pathlib.Path:
    """Style the axes, title the figure and write it to ``out`` (PNG); returns the path."""
    import matplotlib.pyplot as plt

    for ax in axes:
        _style(ax)
    fig.suptitle(title)
    fig.tight_layout()
    return _write(fig, out)


def _write(fig, out) -> pathlib.Path:
    """Write ``fig`` to ``out`` (PNG, folders made) and close it; returns the path."""
    import matplotlib.pyplot as plt

    out = pathlib.Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, out)
    plt.close(fig)
    return out


def _empty_panel(ax, title: str, text: str) -> None:
    """A panel with nothing to draw yet: its title and why."""
    ax.set_axis_off()
    ax.set_title(title, fontsize=9)
    ax.text(0.5, 0.5, text, ha="center", fontsize=8)


def _style(ax) -> None:
    """Grid, a legend when there are labels, env steps as 50k, 100k, ..."""
    from matplotlib.ticker import FuncFormatter

    ax.grid(alpha=0.3)
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:g}k" if x else "0"))
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)


def seed_curve(runs: list[pathlib.Path], column: str = "sr"):
    """An eval.csv column over runs (seeds) at every step any of them reached:
    ``(steps, mean, lo, hi, count)``, the mean, min and max over the runs that reached each step
    and how many did."""
    evs = [ev for ev in (read_csv(pathlib.Path(r) / "eval.csv") for r in runs) if ev]
    steps = np.array(sorted(set().union(*(ev["step"].tolist() for ev in evs))))
    vals = np.full((len(evs), len(steps)), np.nan)
    for i, ev in enumerate(evs):
        vals[i, np.searchsorted(steps, ev["step"])] = ev[column]
    count = np.isfinite(vals).sum(0)
    if not len(steps):
        return steps, steps, steps, steps, count
    return steps, np.nanmean(vals, 0), np.nanmin(vals, 0), np.nanmax(vals, 0), count


def curve_summary(run: str | pathlib.Path, at: tuple[int, ...], budget: int) -> dict:
    """A run's learning curve in numbers, to compare how fast methods learn, not only where they end.

    ``sr_at``: the periodic evaluation's SR logged at each step of ``at`` (the row within 5 % of
    it; NaN when the run has not got there). ``mean_eval_sr``: the mean of every periodic
    evaluation up to ``budget`` and ``train_success``: the success rate of the training episodes
    that ended by ``budget``, areas under the two curves; both NaN until the run has logged an
    evaluation at ``budget``, so that only whole runs are compared.
    """
    run = pathlib.Path(run)
    ev, tr = read_csv(run / "eval.csv"), read_csv(run / "train.csv")
    steps = ev.get("step", np.zeros(0))
    sr_at = {}
    for s in at:
        near = np.flatnonzero(np.abs(steps - s) <= 0.05 * s)
        sr_at[s] = float(ev["sr"][near[np.argmin(np.abs(steps[near] - s))]]) if len(near) else float("nan")
    whole = len(steps) > 0 and steps.max() >= budget
    within = steps <= budget  # none when the budget comes before the first evaluation
    mean_sr = float(np.mean(ev["sr"][within])) if whole and within.any() else float("nan")
    ended = tr["step"] <= budget if tr else np.zeros(0, bool)
    success = float(np.mean(tr["success"][ended])) if whole and ended.any() else float("nan")
    return {"sr_at": sr_at, "mean_eval_sr": mean_sr, "train_success": success}


def plot_method_curves(groups: dict[str, list[str | pathlib.Path]], out: str | pathlib.Path,
                       title: str | None = None) -> pathlib.Path:
    """One line per method: the evaluation SR and the training success (rolling 100 episodes)
    averaged over its seeds' runs, shaded from the lowest to the highest seed; the line is thin
    and dashed where only some seeds have got that far."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_sr, ax_train) = plt.subplots(1, 2, figsize=(11, 4))
    for i, (label, runs) in enumerate(groups.items()):
        colour = f"C{i % 10}"
        runs = [pathlib.Path(r) for r in runs]
        steps, mean, lo, hi, count = seed_curve(runs)
        if len(steps):
            n = int(count.max())
            _partial_line(ax_sr, steps, mean, count == n, colour, f"{label} ({n} seed{'s' * (n > 1)})", marker="o")
            ax_sr.fill_between(steps, lo, hi, color=colour, alpha=0.15, lw=0)
        trs = [tr for tr in (read_csv(r / "train.csv") for r in runs) if tr]
        if trs:  # each seed's rolling success on a common grid of env steps (NaN past its end)
            grid = np.linspace(0, max(tr["step"][-1] for tr in trs), 200)
            ys = np.array([np.where(grid <= tr["step"][-1], np.interp(grid, tr["step"], rolling(tr["success"], 100)),
                                    np.nan) for tr in trs])
            every = np.isfinite(ys).all(0)
            _partial_line(ax_train, grid, np.nanmean(ys, 0), every, colour, label)
            ax_train.fill_between(grid, np.nanmin(ys, 0), np.nanmax(ys, 0), color=colour, alpha=0.15, lw=0)
    ax_sr.set(title="evaluation SR during training (mean over seeds, band: min-max)", xlabel="env steps",
              ylabel="SR", ylim=(-0.02, 1.02))
    ax_train.set(title="training episodes: success (rolling 100, mean over seeds)", xlabel="env steps",
                 ylim=(-0.02, 1.02))
    return _save(fig, (ax_sr, ax_train), title or "bevnav training, per method", out)


def _partial_line(ax, x, y, full, colour, label, marker=None) -> None:
    """``y`` solid where ``full`` (every seed there), thin and dashed elsewhere."""
    ax.plot(x, y, "--", lw=0.8, color=colour)
    ax.plot(x, np.where(full, y, np.nan), "-", marker=marker, ms=3, color=colour, label=label)


def plot_results(groups: dict[str, list[dict]], floors: dict[str, dict], out: str | pathlib.Path,
                 metrics: tuple[str, ...] = ("sr", "spl"), title: str | None = None) -> pathlib.Path:
    """A table at a glance: one panel per metric, a group of bars per setting.

    ``groups``: setting label -> entries ``{"method": label, "values": {metric: [per-seed
    values]}, "paper": {metric: value}}``; a bar is our mean over seeds, a dot each seed, a black
    diamond the paper's number. ``floors``: setting label -> ``{metric: value}`` of the scripted
    goal-seeker, drawn as a grey dashed line across its group.
    """
    return _write(results_figure(groups, floors, metrics, title), out)


def results_figure(groups: dict[str, list[dict]], floors: dict[str, dict], metrics: tuple[str, ...] = ("sr", "spl"),
                   title: str | None = None):
    """The matplotlib figure of :func:`plot_results` (not saved)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(dict.fromkeys(e["method"] for entries in groups.values() for e in entries))
    colour = {m: f"C{i % 10}" for i, m in enumerate(methods)}
    width = 0.8 / max(1, max((len(e) for e in groups.values()), default=1))
    fig, axes = plt.subplots(1, len(metrics), figsize=(max(6.0, 1.6 * len(groups)) * len(metrics) / 1.5, 4),
                             squeeze=False)
    rng = np.random.default_rng(0)  # the dots' jitter
    for ax, metric in zip(axes[0], metrics):
        seen = set()
        for g, (setting, entries) in enumerate(groups.items()):
            left = g - width * (len(entries) - 1) / 2
            for j, e in enumerate(entries):
                x = left + j * width
                vals = np.array([v for v in e["values"].get(metric, []) if v is not None and np.isfinite(v)])
                label = e["method"] if e["method"] not in seen else None
                seen.add(e["method"])
                if len(vals):
                    ax.bar(x, vals.mean(), width * 0.9, color=colour[e["method"]], alpha=0.75, label=label)
                    ax.scatter(x + rng.uniform(-0.15, 0.15, len(vals)) * width, vals, s=12, color="k", zorder=3)
                paper = e.get("paper", {}).get(metric)
                if paper is not None:
                    ax.scatter([x], [paper], marker="D", s=30, facecolor="none", edgecolor="k", zorder=4,
                               label="paper" if "paper" not in seen else None)
                    seen.add("paper")
            floor = floors.get(setting, {}).get(metric)
            if floor is not None:
                ax.hlines(floor, g - 0.45, g + 0.45, colors="0.4", linestyles="--", zorder=2,
                          label="goal-seeker floor" if "floor" not in seen else None)
                seen.add("floor")
        ax.set_xticks(range(len(groups)), list(groups), fontsize=8)
        ax.set(ylabel=metric.upper(), ylim=(0, 1.05), title=f"{metric.upper()}: ours (bar: mean, dots: seeds)")
        ax.grid(alpha=0.3, axis="y")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)
    fig.suptitle(title or "results")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


def plot_aggregates(panels: dict[str, list], out: str | pathlib.Path, title: str | None = None) -> pathlib.Path:
    """Interval estimates at a glance: one panel per (group, collision model), two a row; in each
    a configuration's IQM success rate (dot) with its 95% stratified bootstrap interval (bar),
    the reference on top. ``panels``: title -> :class:`~bevnav.analysis.aggregate.MethodAggregate` list."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = max(1, math.ceil(len(panels) / 2))
    height = max((len(a) for a in panels.values()), default=1)
    fig, axes = plt.subplots(rows, 2, figsize=(10, 0.45 * height * rows + 1.2 * rows), squeeze=False)
    labels = list(dict.fromkeys(a.label for aggs in panels.values() for a in aggs))
    colour = {m: f"C{i % 10}" for i, m in enumerate(labels)}
    for ax, (name, aggs) in zip(axes.flat, panels.items()):
        if not aggs:
            _empty_panel(ax, name, "no configuration evaluated in every setting yet")
            continue
        for y, a in enumerate(aggs):
            p, lo, hi = a.iqm
            one_seed = not np.isfinite(lo)  # no interval: a hollow dot
            ax.hlines(y, lo, hi, color=colour[a.label], lw=6, alpha=0.45)
            ax.plot([p], [y], "o", ms=6, color=colour[a.label], mfc="none" if one_seed else colour[a.label])
            ax.text(1.01, y, f"{p:.2f}", va="center", fontsize=7, transform=ax.get_yaxis_transform())
        ax.set_yticks(range(len(aggs)), [f"{a.label} ({a.runs} runs)" for a in aggs], fontsize=8)
        low = min((v for a in aggs for v in a.iqm if np.isfinite(v)), default=0.0)
        ax.set(xlim=(max(0.0, math.floor(10 * low - 0.5) / 10), 1), ylim=(len(aggs) - 0.5, -0.5),
               xlabel="IQM success rate (hollow: one seed, no interval)", title=name)
        ax.title.set_fontsize(9)
        ax.grid(alpha=0.3, axis="x")
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(title or "success rate over settings and seeds (95% stratified bootstrap)")
    fig.tight_layout()
    return _write(fig, out)


def plot_paired(panels: dict[str, list[tuple[str, dict]]], out: str | pathlib.Path, title: str | None = None,
                reference: str = "bevnav") -> pathlib.Path:
    """Paired differences at a glance: one panel per collision model, in each a line per
    comparison with SR(``reference``) - SR(it) over the paired episodes (dot) and its 95% bootstrap
    interval (bar; :func:`bevnav.reproduce.paired.difference_interval`), filled where the exact
    McNemar p < 0.05. ``panels``: title -> ``[(label, paired_stats dict)]``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    height = max((len(v) for v in panels.values()), default=1)
    fig, axes = plt.subplots(1, max(1, len(panels)), figsize=(6.5 * max(1, len(panels)), 0.32 * height + 1.6),
                             squeeze=False, sharey=True)
    labels = list(dict.fromkeys(label for entries in panels.values() for label, _ in entries))
    for ax, (name, entries) in zip(axes.flat, panels.items()):
        if not labels:
            _empty_panel(ax, name, "no configuration paired with the reference yet")
            continue
        for label, x in entries:
            y = labels.index(label)
            d, (lo, hi) = x["sr_a"] - x["sr_b"], x["diff_ci"]
            colour = "tab:blue" if d >= 0 else "tab:red"
            ax.hlines(y, lo, hi, color=colour, lw=5, alpha=0.4)
            ax.plot([d], [y], "o", ms=5, color=colour, mfc=colour if x["p"] < 0.05 else "white")
        ax.axvline(0.0, color="0.3", lw=0.8)
        ax.set_yticks(range(len(labels)), labels, fontsize=7)
        ax.set(ylim=(len(labels) - 0.5, -0.5), title=name,
               xlabel=f"SR {reference} - SR it, paired episodes (filled: McNemar p < 0.05)")
        ax.title.set_fontsize(9)
        ax.xaxis.label.set_fontsize(8)
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle(title or f"{reference} against each configuration on the same episodes (95% bootstrap over episodes)",
                 fontsize=10)
    fig.tight_layout()
    return _write(fig, out)


ENDING_COLOURS = {"success": "tab:green", "static": "tab:red", "box": "tab:orange", "pedestrian": "tab:purple",
                  "timeout": "0.6"}


def plot_endings(panels: dict[str, list[tuple[str, dict[str, float]]]], endings: tuple[str, ...],
                 titles: dict[str, str], out: str | pathlib.Path, title: str | None = None,
                 colours: dict[str, str] | None = None, xlabel: str = "share of episodes") -> pathlib.Path:
    """How episodes end at a glance: one panel per setting, in each a stacked bar per method of
    the shares of ``endings`` (success green, collisions warm, timeouts grey: ``colours``), two
    panels a row. ``panels``: setting -> ``[(method, {ending: share})]``; ``titles``: an ending's
    legend label. Any other split of a whole into parts draws the same way (``colours``, ``xlabel``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = colours or ENDING_COLOURS
    cols = min(2, max(1, len(panels)))
    rows = max(1, math.ceil(len(panels) / cols))
    height = max((len(v) for v in panels.values()), default=1)
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 0.35 * height * rows + 1.3 * rows), squeeze=False)
    for ax, (setting, entries) in zip(axes.flat, panels.items()):
        left = np.zeros(len(entries))
        for e in endings:
            share = np.array([shares.get(e, 0.0) for _, shares in entries])
            ax.barh(range(len(entries)), share, left=left, color=colours.get(e, "0.3"), label=titles.get(e, e))
            left += share
        ax.set_yticks(range(len(entries)), [m for m, _ in entries], fontsize=8)
        ax.set(xlim=(0, 1), ylim=(len(entries) - 0.5, -0.5), xlabel=xlabel, title=setting)
        ax.title.set_fontsize(9)
        ax.grid(alpha=0.3, axis="x")
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    ncol = min(len(labels), 3 * cols)  # a narrow figure wraps its legend
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.suptitle(title or "how episodes end")
    legend_in = 0.25 * math.ceil(len(labels) / ncol) + 0.1  # inches under the panels
    fig.tight_layout(rect=(0, min(0.4, legend_in / fig.get_figheight()), 1, 1))
    return _write(fig, out)
