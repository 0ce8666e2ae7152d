"""Subcommands of the `zenswarm` CLI: one module each, exposing `HELP`, `add_arguments` and `run`."""
