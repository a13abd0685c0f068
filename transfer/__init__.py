"""Learners, pipelines and command lines of the platform, built on ``envs`` and ``rewards``."""

__version__ = "0.1.0"
