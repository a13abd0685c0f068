"""Checkpoints that survive kill -9: each one is a fresh folder, made current by one atomic write.

``write_checkpoint(root, name, write)`` lets ``write`` fill ``root/name`` (several files, written
in any order), then atomically points ``root/latest.json`` at it and deletes older checkpoints.
A kill at any moment leaves ``latest.json`` naming a complete checkpoint (or none yet).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

from rewards import storage

POINTER = "latest.json"


def write_checkpoint(root: Path, name: str, write: Callable[[Path], None]) -> Path:
    root = Path(root)
    folder = root / name
    shutil.rmtree(folder, ignore_errors=True)  # a partial one from an interrupted attempt
    folder.mkdir(parents=True)
    write(folder)
    storage.atomic_write_json(root / POINTER, {"checkpoint": name})
    for other in root.iterdir():
        if other.is_dir() and other.name != name:
            shutil.rmtree(other, ignore_errors=True)
    return folder


def latest_checkpoint(root: Path) -> Path | None:
    """The current checkpoint folder under ``root``, or None when there is none."""
    pointer = Path(root) / POINTER
    if not pointer.exists():
        return None
    return Path(root) / storage.read_json(pointer)["checkpoint"]
