"""The paper's experiments, each with its figures: what the subcommands compute."""
