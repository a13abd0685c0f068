"""Metrics logs: one JSON object per line, appended and flushed, so a crash loses nothing."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any


def write_jsonl(path: Path) -> Callable[[dict[str, Any]], None]:
    """A ``log`` callback appending one JSON object per line (flushed, so a crash loses nothing)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def log(record: dict[str, Any]) -> None:
        with path.open("a") as file:
            file.write(json.dumps(record) + "\n")

    return log


def truncate(path: Path, offset: int) -> None:
    """Cut the log at ``path`` back to its first ``offset`` bytes (a no-op when it is shorter)."""
    path = Path(path)
    if path.exists() and offset < path.stat().st_size:
        with path.open("r+b") as file:
            file.truncate(offset)


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The records of a metrics log, plain or gzip-compressed (``.gz``, as finished runs keep
    them); a line cut short by a kill is skipped."""
    import gzip

    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    records = []
    with opener(path, "rt") as file:
        for line in file:
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return records
