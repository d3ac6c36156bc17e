"""Verbs of obb_fabric_sim for the `obb-fabric` CLI."""


def register(subparsers) -> None:
    """Add this package's verbs to the obb-fabric CLI."""
