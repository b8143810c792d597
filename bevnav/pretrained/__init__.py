"""The policy shipped with bevnav: ``bevnav eval --pretrained`` runs it right after install.

``bevnav-square-cpu.pt`` is a policy file (encoder + actor, ``bevnav train``'s ``policy.pt``)
of the ``bevnav`` method with the ``cpu`` preset, trained in Square-World; ``card.json`` beside
it says which run, how many steps, and its evaluation at the time it was copied here
(``tools/snapshot_runs.py --pretrained RUN`` refreshes both).
"""

from __future__ import annotations

import json
import pathlib
from importlib import resources

from bevnav.errors import BevnavError

POLICY_FILE = "bevnav-square-cpu.pt"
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
