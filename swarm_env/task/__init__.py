"""What an episode is made of: action types, observation encodings, rewards and starts, each a
registry of small objects."""
