"""Machinery shared by the learners: networks, buffers, checkpoints, logging."""
