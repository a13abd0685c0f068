"""MJCF models and small shipped data (the Custom-Ant expert), installed with the packages."""

from pathlib import Path

ASSETS_DIR = Path(__file__).resolve().parent


def path(name: str) -> Path:
    """Absolute path of a shipped asset, e.g. ``path("custom_ant.xml")``."""
    return ASSETS_DIR / name


def locate(recorded: str | Path) -> Path:
    """A file path recorded by a run (which names it absolutely), found again: as recorded if it
    exists, else, for a shipped asset recorded in another checkout or worktree
    (``/elsewhere/assets/experts/...``), the same asset in this one."""
    recorded = Path(recorded)
    if recorded.exists() or "assets" not in recorded.parts:
        return recorded
    parts = recorded.parts
    inside = parts[len(parts) - parts[::-1].index("assets") :]
    return path(str(Path(*inside))) if inside else recorded
