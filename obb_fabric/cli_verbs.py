"""Verbs of the shared package for the `obb-fabric` CLI (bring-up, bags)."""


def register(subparsers) -> None:
    """Add this package's verbs to the obb-fabric CLI."""
