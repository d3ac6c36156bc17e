"""The graph's shared input topics as settings fields (obb_fabric.parameters), no rclpy.

A node that follows the fabric reads its observed boxes and the endpoint states; one that
also plans around the scene reads the obstacles. Their parameters derive from these bases,
so each topic's default name and description is written once (docs/architecture.md, Node
graph).
"""

from dataclasses import dataclass

from obb_fabric.parameters import Settings, param


@dataclass(frozen=True)
class FabricTopics(Settings):
    """The topics of a node that follows the fabric (relative names: a namespace applies)."""

    obb_topic: str = param('fabric/obb', 'observed fabric boxes (FabricObb)')
    endpoint_topic: str = param('robot/endpoint', 'endpoint states (EndpointState)')


@dataclass(frozen=True)
class SceneTopics(FabricTopics):
    """The topics of a node that follows the fabric past the detected obstacles."""

    obstacles_topic: str = param('obstacles', 'detected obstacles (ObstacleArray)')
