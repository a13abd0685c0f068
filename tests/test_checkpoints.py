"""Checkpoints: a full disk loses one checkpoint, never the run or the last good one."""

from __future__ import annotations

import errno
from pathlib import Path

import pytest

from transfer.common.checkpoint import latest_checkpoint, write_checkpoint


def fill(text: str):
    def write(folder: Path) -> None:
        (folder / "state.txt").write_text(text)

    return write


def test_a_full_disk_keeps_the_last_complete_checkpoint_current_and_leaves_no_partial_one(
    tmp_path,
) -> None:
    root = tmp_path / "checkpoints"
    assert write_checkpoint(root, "iteration-10", fill("ten")) == root / "iteration-10"

    def full_disk(folder: Path) -> None:
        (folder / "half.txt").write_text("part")
        raise OSError(errno.ENOSPC, "No space left on device")

    assert write_checkpoint(root, "iteration-20", full_disk) is None
    assert latest_checkpoint(root) == root / "iteration-10"
    assert (root / "iteration-10" / "state.txt").read_text() == "ten"
    assert not (root / "iteration-20").exists()
    assert write_checkpoint(root, "iteration-30", fill("thirty")) == root / "iteration-30"
    assert latest_checkpoint(root) == root / "iteration-30"
    assert sorted(p.name for p in root.iterdir()) == ["iteration-30", "latest.json"]


def test_errors_other_than_a_full_disk_still_stop_the_run(tmp_path) -> None:
    def broken(folder: Path) -> None:
        raise OSError(errno.EIO, "Input/output error")

    with pytest.raises(OSError, match="Input/output"):
        write_checkpoint(tmp_path / "checkpoints", "iteration-10", broken)
