"""Subcommands of the `adaptive-tracking` CLI: one module each, `add_arguments` + `run`;
`bench_grid` is the engine behind `bench` (its grid of robots x scenarios x controllers)."""
