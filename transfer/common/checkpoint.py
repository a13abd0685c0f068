"""Checkpoints that survive kill -9: each one is a fresh folder, made current by one atomic write.

``write_checkpoint(root, name, write)`` lets ``write`` fill ``root/name`` (several files, written
in any order), then atomically points ``root/latest.json`` at it and deletes older checkpoints.
A kill at any moment leaves ``latest.json`` naming a complete checkpoint (or none yet). A full
disk is not fatal: the partial checkpoint is removed and the previous one stays current, so that
a run of hours goes on (its caller says so) and tries again at its next checkpoint.

A checkpoint also notes how long the run's metrics log was (``mark_log``), so that a resume
cuts off what the killed process logged after it (``rewind_log``) and the log reads as if the
run had never stopped.
"""

from __future__ import annotations

import errno
import shutil
from collections.abc import Callable
from pathlib import Path

from rewards import storage
from transfer.common import metrics

POINTER = "latest.json"
#: A checkpoint's note of how far the metrics log had got when it was taken.
LOG_MARK = "log.json"
#: OSError numbers of a full disk or quota.
NO_SPACE = {errno.ENOSPC, errno.EDQUOT}


def write_checkpoint(
    root: Path,
    name: str,
    write: Callable[[Path], None],
    say: Callable[[str], None] | None = None,
) -> Path | None:
    """``root/name`` filled by ``write`` and made current; None when the disk was full (the
    previous checkpoint, if any, stays current; ``say`` is told so)."""
    root = Path(root)
    folder = root / name
    shutil.rmtree(folder, ignore_errors=True)  # a partial one from an interrupted attempt
    try:
        folder.mkdir(parents=True)
        write(folder)
        storage.atomic_write_json(root / POINTER, {"checkpoint": name})
    except OSError as error:
        if error.errno not in NO_SPACE:
            raise
        shutil.rmtree(folder, ignore_errors=True)
        if say is not None:
            say(
                f"checkpoint {name} not written: no space left on the disk; going on from the last one"
            )
        return None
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


def mark_log(checkpoint: Path, log: Path) -> None:
    """Note in ``checkpoint`` the length in bytes of the metrics log ``log``."""
    size = log.stat().st_size if log.exists() else 0
    storage.atomic_write_json(checkpoint / LOG_MARK, {"offset": size})


def rewind_log(checkpoint: Path, log: Path) -> None:
    """Cut ``log`` back to where it was when ``checkpoint`` was taken: what follows was logged
    after it by a process that was killed, and the resumed run logs it again. A checkpoint
    without a mark leaves the log as it is."""
    mark = checkpoint / LOG_MARK
    if mark.exists():
        metrics.truncate(log, storage.read_json(mark, {"offset": int})["offset"])
