"""Reward models and the reward-artifact registry; usable without the learners.

``Registry().load("custom_ant_ml_irl@latest").net`` gives a reward network;
``LearnedReward(env, "custom_ant_ml_irl")`` makes any Gymnasium env use it.
"""

__version__ = "0.1.0"  # the project's version (``transfer.__version__`` is this one)
