"""The policy shipped with bevnav: ``bevnav eval --pretrained`` runs it right after install.

``square-cpu.pt`` is a policy file (encoder + actor, ``bevnav train``'s ``policy.pt``) with the
``cpu`` preset, trained in Square-World: the best of the long runs when it was copied here.
``card.json`` beside it says which run and method, at which step, and its evaluation on 100
fixed episodes (written by ``tools/snapshot_runs.py``, removed since: to ship another policy,
copy its ``policy.pt`` here and write its card from ``bevnav eval --json``).
"""

from __future__ import annotations

import json
import pathlib
from importlib import resources

from bevnav.errors import BevnavError

POLICY_FILE = "square-cpu.pt"
CARD_FILE = "card.json"


def pretrained_path() -> pathlib.Path:
    """Path of the shipped policy file."""
    path = pathlib.Path(str(resources.files("bevnav.pretrained").joinpath(POLICY_FILE)))
    if not path.exists():
        raise BevnavError(f"{path}: the pretrained policy is missing from this install")
    return path


def pretrained_card() -> dict:
    """What the shipped policy is: run, method, steps, wall-clock, evaluation when copied."""
    path = pathlib.Path(str(resources.files("bevnav.pretrained").joinpath(CARD_FILE)))
    return json.loads(path.read_text()) if path.exists() else {}
