"""Placeholder for the `bench` subcommand; its owner replaces this module."""

import argparse

from adaptive_tracking.exceptions import AdaptiveTrackingError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    pass


def run(args: argparse.Namespace) -> int:
    raise AdaptiveTrackingError("not implemented yet")
