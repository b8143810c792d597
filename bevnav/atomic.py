"""Writing a file so that a reader, or a process killed halfway, sees the old file or the new
one, never half of one."""

from __future__ import annotations

import pathlib


def atomic_write_text(path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
