"""Reward models and the reward-artifact registry; usable without the learners."""
