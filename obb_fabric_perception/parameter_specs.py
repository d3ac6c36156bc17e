"""The perception nodes' parameters: one dataclass per node (no rclpy).

`FabricPerceptionParams` (fabric_perception) and `ObstacleDetectorParams` (obstacle_detector)
are made of the algorithm's own settings (fabric_obb.FabricObbParams, obstacle.ObstacleParams,
each field with its unit and description), the camera fallback both nodes share
(`CameraParams`) and the node's own. The nodes declare them with `ros_node.declare_dataclass`;
test_node_params checks config/<node>.yaml against them. The cell geometry (camera pose,
clamp tool, attachment) is kept out of the YAML files on purpose: its defaults come from
obb_fabric.cell_geometry, the one source the twin and the planner share.
"""

from dataclasses import dataclass

import numpy as np

from obb_fabric.cell_geometry import CAMERA_POSITION, CAMERA_QUATERNION
from obb_fabric.geometry import pose_matrix
from obb_fabric.parameters import Settings, param
from obb_fabric_perception.fabric_obb import FabricObbParams
from obb_fabric_perception.obstacle import ObstacleParams


@dataclass(frozen=True)
class CameraParams(Settings):
    """Parameters of both nodes: which frame a cloud must be in, where that camera is."""

    camera_frame: str = param('camera', 'fallback: the frame_id whose pose in base_link the '
                              'camera_position and camera_quaternion give, used when TF does '
                              'not relate it to base_link (clouds in any frame TF relates to '
                              'base_link are accepted)')
    camera_position: tuple = param(tuple(map(float, CAMERA_POSITION)), 'camera optical frame '
                                   'position in base_link (x, y, z)', 'm')
    camera_quaternion: tuple = param(tuple(map(float, CAMERA_QUATERNION)), 'camera optical '
                                     'frame orientation in base_link, quaternion (x, y, z, w)')
    warn_period: float = param(5.0, 'shortest interval between two warnings of the same kind',
                               's', 0.0)
    max_cloud_bytes: int = param(32 * 2**20, 'largest cloud processed (1120 x 800 x 32 B is '
                                 '27 MiB); a larger one is dropped with a log line', 'bytes', 1)

    def fallback_pose(self) -> np.ndarray:
        """Return the pose of camera_frame as a 4x4 matrix (base_link <- camera; m)."""
        return pose_matrix(self.camera_position, self.camera_quaternion)


@dataclass(frozen=True)
class FabricPerceptionParams(FabricObbParams, CameraParams):
    """Every parameter of the fabric_perception node."""

    endpoint_horizon: float = param(2.0, 'how long endpoint states are kept to match clouds',
                                    's', 0.0)
    endpoint_tolerance: float = param(0.1, 'largest gap between a capture stamp and the nearest '
                                      'endpoint state when the stamp is not bracketed by two '
                                      'states', 's', 0.0)
    endpoint_wait: float = param(1.0, 'longest a cloud waits for an endpoint state at or after '
                                 'its capture stamp, to interpolate rather than extrapolate '
                                 '(0: never)', 's', 0.0)
    max_waiting_clouds: int = param(4, 'clouds held while waiting for endpoint states; when '
                                    'full, the oldest is processed at once', 'count', 1)
    use_obstacles: bool = param(True, 'cut the boxes latched on /obstacles out of the fabric '
                                'region')
    wait_for_obstacles: bool = param(False, 'publish no OBB before /obstacles has been received '
                                     '(an obstacle beside the fabric would otherwise join it)')
    publish_points: bool = param(True, 'publish the extracted fabric points on /fabric/points')


@dataclass(frozen=True)
class ObstacleDetectorParams(ObstacleParams, CameraParams):
    """Every parameter of the obstacle_detector node."""

    frames_to_average: int = param(5, 'frames whose detections are combined (median) into one '
                                   'result', 'count', 1)
    retry_when_none: bool = param(True, 'after a detection that found nothing, keep detecting '
                                  'on the next frames and publish as soon as an obstacle is '
                                  'found (its top may be hidden behind the fabric at first)')
    redetect: bool = param(False, 'set true to detect again from the next frames (reset to '
                           'false once the new result is published)')
