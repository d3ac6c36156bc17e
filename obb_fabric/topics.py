"""The graph's shared input topics as settings fields (obb_fabric.parameters), no rclpy.

A node that follows the fabric reads its observed boxes and the endpoint states; one that
also plans around the scene reads the obstacles. Their parameters derive from these bases,
so each topic's default name and description is written once (docs/architecture.md, Node
graph).
"""

from dataclasses import dataclass

from obb_fabric.parameters import Settings, param

#: The arm's control_msgs/FollowJointTrajectory action (a relative name: a namespace applies):
#: the action the transport_planner sends a plan to with `execute_via: follow_joint_trajectory`,
#: and the one the twin's joint_trajectory_controller serves, as a ros2_control
#: joint_trajectory_controller named `arm_controller` does.
FOLLOW_JOINT_TRAJECTORY_ACTION = 'arm_controller/follow_joint_trajectory'


@dataclass(frozen=True)
class FabricTopics(Settings):
    """The topics of a node that follows the fabric (relative names: a namespace applies)."""

    obb_topic: str = param('fabric/obb', 'observed fabric boxes (FabricObb)')
    endpoint_topic: str = param('robot/endpoint', 'endpoint states (EndpointState)')


@dataclass(frozen=True)
class SceneTopics(FabricTopics):
    """The topics of a node that follows the fabric past the detected obstacles."""

    obstacles_topic: str = param('obstacles', 'detected obstacles (ObstacleArray)')
