"""Learners, pipelines and command lines of the platform, built on ``envs`` and ``rewards``."""

from rewards import __version__

__all__ = ["__version__"]
