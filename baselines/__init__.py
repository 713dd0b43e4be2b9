"""Reference policies and the paper's experiments, built on the ``swarm_env`` core."""
