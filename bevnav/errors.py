"""Exceptions that reach users. Each message is one line naming what is wrong."""

from __future__ import annotations


class BevnavError(Exception):
    """Base class of bevnav's user-facing errors (the CLI prints them as one line)."""


class ScenarioError(BevnavError, ValueError):
    """A scenario file is malformed or impossible.

    The message names the file, the key and the reason, e.g.
    ``square.toml: random_boxes.size: sizes must be positive, got [-0.5, 0.4, 0.3]``.
    """

    def __init__(self, file: str, key: str, reason: str):
        self.file, self.key, self.reason = str(file), key, reason
        super().__init__(f"{self.file}: {key}: {reason}")
