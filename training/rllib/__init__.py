"""The Ray RLlib pipeline: its config and PPO training with one module shared by all agents."""
