"""The Stable-Baselines3 pipeline: configs, training, run logs, trackers, figures and imitation."""
