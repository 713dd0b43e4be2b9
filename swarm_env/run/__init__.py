"""What every experiment shares: run folders, worker pools, the benchmark and the command line."""
