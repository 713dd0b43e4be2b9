"""The experiments' subcommands of ``swarm-env``, each added by an entry point (``add_*``)."""
