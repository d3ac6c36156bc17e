"""Verbs of obb_fabric_predictor for the `obb-fabric` CLI."""


def register(subparsers) -> None:
    """Add this package's verbs to the obb-fabric CLI."""
