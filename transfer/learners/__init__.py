"""The learners: each method in its own file on the shared SAC (``transfer.rl``)."""
