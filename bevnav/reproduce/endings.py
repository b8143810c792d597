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

from bevnav.robot.sensors import get_sensor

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
#: counts beside the endings too: of the pedestrian collisions that record it (evaluations since
#: 2026-12-18, ``collision_pedestrian_seen``), those whose pedestrian no observation the policy
#: acted on had shown, those it was in the last observation, and those seen only earlier
SEEN = {"never": "pedestrian, never seen", "last": "pedestrian, in the last observation",
        "earlier": "pedestrian, seen only earlier"}
SEEN_TITLES = {"never": "never seen", "last": "in the last view", "earlier": "seen only earlier"}


def ending_counts(reports: list[dict]) -> Counter:
    """Episodes per ending (:data:`ENDINGS`) over all ``reports``' episodes, and under
    :data:`BLIND` the pedestrian collisions whose contact lay outside the sensor's horizontal
    field of view at that step (``collision_bearing`` beyond half of it: hit from the side or
    behind, where the camera cannot see; the paper blames part of its crowd failures on this),
    and under :data:`SEEN`'s values whether the policy had seen that pedestrian before."""
    counts = Counter()
    for r in reports:
        half_fov = math.degrees(get_sensor(r.get("sensor", "d435")).hfov) / 2  # older reports: the default d435
        for e in r["episodes"]:
            ending = episode_ending(e)
            counts[ending] += 1
            bearing = e.get("collision_bearing")
            counts[BLIND] += ending == "pedestrian" and bearing is not None and abs(bearing) > half_fov
            seen = seen_bucket(e)
            if seen is not None:
                counts[SEEN[seen]] += 1
    return counts


def seen_bucket(episode: dict) -> str | None:
    """A key of :data:`SEEN` for a pedestrian collision that records whether its pedestrian was
    seen (``"never"``, ``"last"``: in the observation of the colliding action, ``"earlier"``),
    else None."""
    if episode_ending(episode) != "pedestrian" or episode.get("collision_pedestrian_seen") is None:
        return None
    if not episode["collision_pedestrian_seen"]:
        return "never"
    return "last" if episode.get("collision_pedestrian_steps_since_seen") == 1 else "earlier"


def seen_count(counts: Counter) -> int:
    """How many pedestrian collisions of :func:`ending_counts` recorded whether the pedestrian was seen."""
    return sum(counts[v] for v in SEEN.values())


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
    seen = blind and any(seen_count(c) for _, _, c in rows)
    if blind:
        lines[-1] += (" Then, of the pedestrian collisions: the share whose contact lay outside the "
                      "camera's horizontal field of view (hit from the side or behind)")
        lines[-1] += (", and whether the pedestrian hit was in the cloud of an observation the policy acted on "
                      "(at least 3 points on it): never in the episode, in the last one (the one the colliding "
                      "action came from), or only in earlier ones (what a memory of past frames could add); "
                      "over the collisions that record it (evaluations since 2026-12-18), '–' where none do."
                      if seen else ".")
    extra = ["pedestrian hits outside the FOV"] * blind + [f"pedestrian hits {t}" for t in SEEN_TITLES.values()] * seen
    lines += ["", "| world | pedestrians | method | seeds | episodes | "
              + " | ".join([ENDING_TITLES.get(e, e) for e in shown] + extra) + " |",
              "|" + "---|" * (5 + len(shown) + len(extra))]
    for (world, peds, method), seeds, counts in rows:
        n = episode_count(counts)
        cells = [f"{counts[e] / n:.2f}" for e in shown]
        if blind:
            cells.append(f"{counts[BLIND] / counts['pedestrian']:.2f}" if counts["pedestrian"] else "–")
        if seen:
            k = seen_count(counts)
            cells += [f"{counts[SEEN[b]] / k:.2f}" if k else "–" for b in SEEN]
        lines.append(f"| {world} | {peds} | {method} | {seeds} | {n} | " + " | ".join(cells) + " |")
    if figure:
        lines += ["", f"![how episodes end]({figure})"]
    return lines
