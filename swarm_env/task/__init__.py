"""What an episode is made of: action types, observation encodings, rewards, penalties and
starts, each a registry of classes by name (``swarm_env.task.component.register``)."""
