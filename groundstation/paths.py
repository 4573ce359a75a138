"""The paths a command will write, checked before it starts: what of them exists already."""

from __future__ import annotations

from pathlib import Path


def nearest_existing(path: Path) -> Path:
    """``path`` itself if it exists, else its nearest parent that does (the folders between
    them are what writing there makes)."""
    for p in (path, *path.parents):
        if p.exists():
            return p
    return Path(path.anchor or ".")
