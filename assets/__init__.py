"""MJCF models and small shipped data (the Custom-Ant expert), installed with the packages."""

from pathlib import Path

ASSETS_DIR = Path(__file__).resolve().parent


def path(name: str) -> Path:
    """Absolute path of a shipped asset, e.g. ``path("custom_ant.xml")``."""
    return ASSETS_DIR / name
