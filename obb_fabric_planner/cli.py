"""Verbs of obb_fabric_planner for the `obb-fabric` CLI."""


def register(subparsers, bench) -> None:
    """Add this package's verbs to `subparsers` and its benchmarks to `bench`."""
