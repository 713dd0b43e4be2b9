"""The adapters: each translates the engine to one API (PettingZoo, a numpy batch,
Stable-Baselines3, TorchRL) or draws it."""
