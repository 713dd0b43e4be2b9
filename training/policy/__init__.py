"""A trained policy: its model file read and signed, and run as a policy, mostly without torch."""
