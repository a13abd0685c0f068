"""What the platform says about runs: statistics over seeds and tables of run folders."""
