"""`python -m adaptive_tracking` runs the CLI."""

from adaptive_tracking.cli import entry

entry()
