"""ROS parameter specs for the perception parameter dataclasses (no rclpy).

Each field of FabricObbParams / ObstacleParams becomes a declared parameter of the same name
with a described unit; tuples become double arrays. Used by the nodes (declare) and by the
YAML files' tests (every YAML key is a declared parameter).
"""

import dataclasses

import numpy as np

from obb_fabric.cell_geometry import CAMERA_POSITION, CAMERA_QUATERNION
from obb_fabric_perception.fabric_obb import FabricObbParams
from obb_fabric_perception.obstacle import ObstacleParams

#: Parameters of both nodes: which frame a cloud must be in, and where that camera is.
CAMERA_SPECS = {
    'camera_frame': ('camera', 'fallback: the frame_id whose pose in base_link the camera_position '
                     'and camera_quaternion give, used when TF does not relate it to base_link '
                     '(clouds in any frame TF relates to base_link are accepted)'),
    'camera_position': (list(map(float, CAMERA_POSITION)),
                        'camera optical frame position in base_link [m] (x, y, z)'),
    'camera_quaternion': (list(map(float, CAMERA_QUATERNION)),
                          'camera optical frame orientation in base_link, quaternion (x, y, z, w)'),
    'warn_period': (5.0, 'shortest interval between two warnings of the same kind [s]'),
    'max_cloud_bytes': (32 * 2**20, 'largest cloud processed (1120 x 800 x 32 B is 27 MiB); a '
                        'larger one is dropped with a log line [bytes]'),
}

FABRIC_DESCRIPTIONS = {
    'voxel_size': 'voxel grid leaf size (paper III-A step 1) [m]',
    'outlier_radius': 'radius outlier removal: neighbourhood radius [m]',
    'outlier_min_neighbors': 'radius outlier removal: fewest other points within the radius',
    'fabric_width': 'fabric width along the clamped edge [m]',
    'fabric_height': 'fabric height, clamped part included [m]',
    'max_swing': 'largest swing of the fabric from vertical, bounds the extraction region [rad]',
    'region_margin': 'margin of the extraction region beyond the fabric envelope [m]',
    'attach_offset': 'fabric attachment point relative to the endpoint, base_link axes [m]',
    'clamp_offset': 'clamp tool box center relative to the endpoint, base_link axes [m]',
    'clamp_size': 'clamp tool box size along base_link x, y, z [m]',
    'clamp_margin': 'margin removed around the clamp tool box [m]',
    'obstacle_margin': 'margin removed around each detected obstacle box [m]',
    'connect_distance': 'keep the points connected to the clamp through cells of this size '
                        '(0: off) [m]',
    'attach_band': 'the seed of that connection: points this far below the clamp lip [m]',
    'min_points': 'fewest fabric points for an OBB at all',
    'partial_min_points': 'fewer fabric points than this: the OBB is partial',
    'partial_length_fraction': 'longest OBB extent below this fraction of the fabric height: '
                               'partial [1]',
    'partial_width_fraction': 'second OBB extent below this fraction of the fabric width: '
                              'partial [1]',
    'border_margin_px': 'an OBB corner projecting closer than this to the image border: '
                        'partial [px]',
    'min_range': 'near end of the camera working range along its optical axis [m]',
    'max_range': 'far end of the camera working range along its optical axis [m]',
    'range_margin': 'fabric points this close to either end of the working range: partial [m]',
}

OBSTACLE_DESCRIPTIONS = {
    'passthrough_min': 'pass-through box lower corner in base_link [m]',
    'passthrough_max': 'pass-through box upper corner in base_link [m]',
    'pixel_stride': 'pixel stride over an organized cloud before RANSAC [px]',
    'voxel_size': 'voxel leaf size before RANSAC [m]',
    'plane_distance': 'RANSAC inlier distance to the plane [m]',
    'ransac_iterations': 'RANSAC iterations per plane',
    'max_planes': 'planes segmented per frame, one after the other',
    'horizontal_tolerance': 'a plane is a top surface when its normal is within this of z [rad]',
    'cluster_distance': 'neighbour distance that connects a top-surface patch [m]',
    'min_points': 'fewest points of a top-surface patch',
    'min_width': 'narrowest x and y width of a top-surface patch [m]',
    'side_min_drop': 'a side face widening a top must reach this far below it [m]',
    'side_max_gap': 'a side face widening a top must lie within this of it in x and y [m]',
    'floor_z': 'floor height, the bottom of each obstacle box, base_link [m]',
    'seed': 'RANSAC random seed (same frame, same answer)',
}


def _ros_value(value):
    if isinstance(value, tuple):
        return [float(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value)
    return value


def dataclass_specs(cls, descriptions: dict) -> dict:
    """Return {name: (default, description)} for every field of the dataclass `cls`."""
    defaults = cls()
    return {f.name: (_ros_value(getattr(defaults, f.name)), descriptions[f.name])
            for f in dataclasses.fields(cls)}


def dataclass_from_values(cls, values) -> object:
    """Build `cls` from a namespace or dict of parameter values (lists become tuples)."""
    values = vars(values) if not isinstance(values, dict) else values
    kwargs = {}
    for f in dataclasses.fields(cls):
        value = values[f.name]
        kwargs[f.name] = tuple(value) if isinstance(value, (list, np.ndarray)) else value
    return cls(**kwargs)


def fabric_specs() -> dict:
    """Return the fabric_perception node's parameter specs, without the node's own."""
    return dataclass_specs(FabricObbParams, FABRIC_DESCRIPTIONS)


def obstacle_specs() -> dict:
    """Return the obstacle_detector node's parameter specs, without the node's own."""
    return dataclass_specs(ObstacleParams, OBSTACLE_DESCRIPTIONS)
