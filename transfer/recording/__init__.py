"""Recording trajectories to MCAP and reading them back."""
