"""How episodes end, per row of a table: the share of successes, of collisions by what was hit
(the scenario's walls and objects, a random box, a pedestrian) and of timeouts, the seeds'
episodes pooled.

The success rate alone does not say why a method fails: a policy that times out circling a
goal and one that clips walls lose the same points. Each episode of a ``bevnav eval`` report
says how it ended (``success`` / ``collision`` / ``timeout``) and, since 2026-12-17, what a
collision hit (``collided_with``); a collision in an older report counts as "not recorded".
"""

from __future__ import annotations

from collections import Counter

#: how an episode can end, in the order of the reports' columns and the figure's stack
ENDINGS = ("success", "static", "box", "pedestrian", "collision, not recorded", "timeout")
ENDING_TITLES = {"static": "wall / object", "box": "random box", "pedestrian": "pedestrian",
                 "collision, not recorded": "collision (what: not recorded)"}


def episode_ending(episode: dict) -> str:
    """One of :data:`ENDINGS` for one episode of a ``bevnav eval`` report."""
    if episode["success"]:
        return "success"
    if episode["collision"]:
        hit = episode.get("collided_with")
        return hit if hit in ENDING_TITLES else "collision, not recorded"
    return "timeout"  # the env ends an episode only on success, collision or its step limit


def ending_counts(reports: list[dict]) -> Counter:
    """Episodes per ending (:data:`ENDINGS`) over all ``reports``' episodes."""
    return Counter(episode_ending(e) for r in reports for e in r["episodes"])


def ending_rows(labels: list[tuple], evals: list[dict[int, dict]]) -> list[tuple[tuple, int, Counter]]:
    """``(label, seeds, counts)`` for each table row with evaluations: ``labels`` per table row (e.g.
    world, pedestrians, method), ``evals`` per table row seed -> evaluation report
    (:func:`bevnav.reproduce.report.table_reports`)."""
    return [(label, len(ev), ending_counts(list(ev.values()))) for label, ev in zip(labels, evals) if ev]


def shown_endings(rows: list[tuple[tuple, int, Counter]]) -> tuple[str, ...]:
    """:data:`ENDINGS` that some episode of ``rows`` ended with (and success always): no column of
    zeros for the boxes of a world without them, nor "not recorded" when every collision says what it hit."""
    return tuple(e for e in ENDINGS if e == "success" or any(c[e] for _, _, c in rows))


def ending_lines(rows: list[tuple[tuple, int, Counter]], figure: str | None = None) -> list[str]:
    """Markdown: a heading, a sentence, one table row per :func:`ending_rows` row (labels: world,
    pedestrians, method) and, given its relative path, the figure."""
    if not rows:
        return []
    shown = shown_endings(rows)
    lines = ["", "## How episodes end", "",
             "Each row's episodes, its seeds pooled: the share that reach the goal, that end in a collision "
             "by what was hit (the scenario's walls and objects, the random boxes, a pedestrian), and that "
             "time out. The success share is the SR above pooled over seeds instead of averaged (the same "
             "when every seed has the same episode count).", "",
             "| world | pedestrians | method | seeds | episodes | "
             + " | ".join(ENDING_TITLES.get(e, e) for e in shown) + " |",
             "|" + "---|" * (5 + len(shown))]
    for (world, peds, method), seeds, counts in rows:
        n = sum(counts.values())
        lines.append(f"| {world} | {peds} | {method} | {seeds} | {n} | "
                     + " | ".join(f"{counts[e] / n:.2f}" for e in shown) + " |")
    if figure:
        lines += ["", f"![how episodes end]({figure})"]
    return lines
