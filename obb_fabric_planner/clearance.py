"""TEMPORARY (issue 18): this module moved to obb_fabric.clearance.

Deleted as soon as its last importers, obb_fabric_app/trials.py and monitored_trial.py (being
edited by others right now), import from there.
"""

from obb_fabric.clearance import BoxObstacle  # noqa: F401
