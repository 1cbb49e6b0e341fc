"""Subcommands of the `adaptive-tracking` CLI: one module each, `add_arguments` + `run`."""
