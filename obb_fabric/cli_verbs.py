"""Verbs of the shared package for the `obb-fabric` CLI (bring-up, bags)."""


def register(subparsers, bench) -> None:
    """Add this package's verbs to `subparsers` and its benchmarks to `bench`."""
