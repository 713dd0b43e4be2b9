"""The model, with no RL in it: the shielded step and its compiled kernels, the grid index, the
tolerance band, the dynamics beyond the paper, the metrics and the plain-numpy oracle."""
