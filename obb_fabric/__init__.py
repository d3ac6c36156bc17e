"""obb_fabric: shared plumbing of the obb_fabric nodes (clouds, bags, parameters, bring-up, CLI)."""

__version__ = '0.1.0'
