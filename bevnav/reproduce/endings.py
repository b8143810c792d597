"""How episodes end, per row of a table: the share of successes, of collisions by what was hit
(the scenario's walls and objects, a random box, a pedestrian) and of timeouts, the seeds'
episodes pooled.

The success rate alone does not say why a method fails: a policy that times out circling a
goal and one that clips walls lose the same points. Each episode of a ``bevnav eval`` report
says how it ended (``success`` / ``collision`` / ``timeout``) and, since 2026-12-17, what a
collision hit (``collided_with``); a collision in an older report counts as "not recorded".
"""

from __future__ import annotations

import math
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


BLIND = "pedestrian, outside the field of view"  # a count beside the endings, not one of them


def ending_counts(reports: list[dict]) -> Counter:
    """Episodes per ending (:data:`ENDINGS`) over all ``reports``' episodes, and under
    :data:`BLIND` the pedestrian collisions whose contact lay outside the sensor's horizontal
    field of view at that step (``collision_bearing`` beyond half of it: hit from the side or
    behind, where the camera cannot see; the paper blames part of its crowd failures on this)."""
    from bevnav.sim.sensors import get_sensor

    counts = Counter()
    for r in reports:
        half_fov = math.degrees(get_sensor(r.get("sensor", "d435")).hfov) / 2  # older reports: the default d435
        for e in r["episodes"]:
            ending = episode_ending(e)
            counts[ending] += 1
            bearing = e.get("collision_bearing")
            counts[BLIND] += ending == "pedestrian" and bearing is not None and abs(bearing) > half_fov
    return counts


def episode_count(counts: Counter) -> int:
    """How many episodes :func:`ending_counts` counted (each has one ending; :data:`BLIND` is beside them)."""
    return sum(counts[e] for e in ENDINGS)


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
             "when every seed has the same episode count)."]
    blind = "pedestrian" in shown
    if blind:
        lines[-1] += (" Last column: of the pedestrian collisions, the share whose contact lay outside the "
                      "camera's horizontal field of view (hit from the side or behind).")
    lines += ["", "| world | pedestrians | method | seeds | episodes | "
              + " | ".join(ENDING_TITLES.get(e, e) for e in shown) + (" | pedestrian hits outside the FOV" if blind else "")
              + " |", "|" + "---|" * (5 + len(shown) + blind)]
    for (world, peds, method), seeds, counts in rows:
        n = episode_count(counts)
        cells = [f"{counts[e] / n:.2f}" for e in shown]
        if blind:
            cells.append(f"{counts[BLIND] / counts['pedestrian']:.2f}" if counts["pedestrian"] else "–")
        lines.append(f"| {world} | {peds} | {method} | {seeds} | {n} | " + " | ".join(cells) + " |")
    if figure:
        lines += ["", f"![how episodes end]({figure})"]
    return lines
