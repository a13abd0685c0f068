"""Reinforcement learning that every method shares: SAC (its C++ kernel), its policy, replay
buffer, flat networks and optimizer."""
