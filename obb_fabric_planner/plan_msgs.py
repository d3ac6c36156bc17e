"""Messages of a plan for other nodes and for RViz/Foxglove (no rclpy; messages only).

- `obstacles_from_msgs`: obb_fabric_msgs/Obstacle[] -> clearance.BoxObstacle list;
- `path_msg`: nav_msgs/Path of the chosen endpoint trajectory;
- `markers_msg`: visualization_msgs/MarkerArray with namespaces 'obstacles' (cubes),
  'candidates' (line strips, green = predicted safe, grey = not), 'chosen' (the candidate or the
  naive path sent; orange, red when not predicted safe) and 'predicted_obbs' (cubes along
  it), after a DELETEALL.
All in base_link, m.
"""

import numpy as np
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Vector3
from nav_msgs.msg import Path
from scipy.spatial.transform import Rotation
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from obb_fabric.cell_geometry import TOOL_QUATERNION
from obb_fabric.clearance import BoxObstacle
from obb_fabric.obb import obb_axes
from obb_fabric_planner.plot import DISPLAY_DEPTH, DISPLAY_HALF_Y
from obb_fabric_planner.trajectory_msg import add_seconds

#: Endpoint orientation during transport (paper II-A: Sigma_e's y and z axes opposite to
#: Sigma_b's): a half turn about x, as quaternion (x, y, z, w).
ENDPOINT_ORIENTATION = Quaternion(**dict(zip('xyzw', map(float, TOOL_QUATERNION), strict=True)))


def obstacles_from_msgs(obstacles, planar: bool = True) -> list:
    """Return BoxObstacles from obb_fabric_msgs/Obstacle messages.

    planar: the paper's 2D obstacle (x_min..x_max, z <= z_max, any y; its bottom from
    min_corner.z when the 3D box is filled in); else the 3D box min_corner..max_corner.
    """
    boxes = []
    for o in obstacles:
        low = np.array([o.min_corner.x, o.min_corner.y, o.min_corner.z])
        high = np.array([o.max_corner.x, o.max_corner.y, o.max_corner.z])
        has_box = bool(np.all(high > low))
        if planar or not has_box:
            bottom = float(low[2]) if has_box and low[2] < o.z_max else None
            boxes.append(BoxObstacle(o.x_min, o.x_max, o.z_max, bottom))
        else:
            boxes.append(BoxObstacle.from_corners(low, high))
    return boxes


def path_msg(result, stamp, rate_hz: float, frame_id: str = 'base_link') -> Path:
    """Return the trajectory of a search.TransportPlan as nav_msgs/Path at `rate_hz` [Hz].

    Each pose is stamped with its time: the plan's `stamp` plus its time from the start.
    """
    times, positions, _, _ = result.trajectory.sample_uniform(rate_hz)
    msg = Path()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    for t, (x, y, z) in zip(times.tolist(), positions.tolist(), strict=True):
        pose = PoseStamped()
        pose.header.stamp, pose.header.frame_id = add_seconds(stamp, t), frame_id
        pose.pose.position = Point(x=x, y=y, z=z)
        pose.pose.orientation = ENDPOINT_ORIENTATION
        msg.poses.append(pose)
    return msg


def _quaternion(matrix) -> Quaternion:
    """Return the quaternion of a rotation matrix whose columns are the box axes."""
    x, y, z, w = Rotation.from_matrix(matrix).as_quat()
    return Quaternion(x=float(x), y=float(y), z=float(z), w=float(w))


def _color(r, g, b, a=1.0) -> ColorRGBA:
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


def _marker(namespace, index, kind, stamp, frame_id, color, scale) -> Marker:
    marker = Marker()
    marker.header.stamp = stamp
    marker.header.frame_id = frame_id
    marker.ns, marker.id, marker.type, marker.action = namespace, index, kind, Marker.ADD
    marker.color = color
    marker.scale = Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2]))
    marker.pose.orientation.w = 1.0
    return marker


def _box_pose(center, orientation=None) -> Pose:
    pose = Pose()
    pose.position = Point(x=float(center[0]), y=float(center[1]), z=float(center[2]))
    pose.orientation = orientation or Quaternion(w=1.0)
    return pose


def markers_msg(result, obstacles, stamp, frame_id: str = 'base_link',
                rate_hz: float = 50.0) -> MarkerArray:
    """Return the MarkerArray of a search.TransportPlan (obstacles, candidates, path, OBBs).

    The chosen path is the trajectory sent (a candidate or the naive path).
    """
    plan = result.search
    clear = Marker()
    clear.header.stamp, clear.header.frame_id, clear.action = stamp, frame_id, Marker.DELETEALL
    markers = [clear]
    y0 = float(plan.candidates.start[1])
    for i, o in enumerate(obstacles):
        y_min, y_max = (o.y_min, o.y_max) if np.isfinite(o.y_min) \
            else (y0 - DISPLAY_HALF_Y, y0 + DISPLAY_HALF_Y)
        bottom = max(o.bottom, o.z_max - DISPLAY_DEPTH) if o.z_min is None else o.bottom
        low, high = np.array([o.x_min, y_min, bottom]), np.array([o.x_max, y_max, o.z_max])
        marker = _marker('obstacles', i, Marker.CUBE, stamp, frame_id,
                         _color(0.4, 0.4, 0.4, 0.8), high - low)
        marker.pose = _box_pose((low + high) / 2)
        markers.append(marker)
    _, positions, _, _ = plan.candidates.sample_uniform(rate_hz)
    for i, line in enumerate(positions):
        color = _color(0.3, 0.8, 0.3, 0.6) if plan.safe[i] else _color(0.6, 0.6, 0.6, 0.4)
        marker = _marker('candidates', i, Marker.LINE_STRIP, stamp, frame_id, color,
                         (0.002, 0, 0))
        marker.points = [Point(x=x, y=y, z=z) for x, y, z in line.tolist()]
        markers.append(marker)
    chosen_color = _color(1.0, 0.55, 0.0) if result.success else _color(1.0, 0.0, 0.0)
    chosen = _marker('chosen', 0, Marker.LINE_STRIP, stamp, frame_id, chosen_color,
                     (0.006, 0, 0))
    _, line, _, _ = result.trajectory.sample_uniform(rate_hz)
    chosen.points = [Point(x=x, y=y, z=z) for x, y, z in line.tolist()]
    markers.append(chosen)
    states = result.predicted
    for k, state in enumerate(states):
        shade = 0.3 + 0.7 * k / max(len(states) - 1, 1)
        marker = _marker('predicted_obbs', k, Marker.CUBE, stamp, frame_id,
                         _color(0.1, 0.3, shade, 0.35), state[3:6])
        marker.pose = _box_pose(state[:3], _quaternion(obb_axes(state[6]).T))
        markers.append(marker)
    return MarkerArray(markers=markers)
