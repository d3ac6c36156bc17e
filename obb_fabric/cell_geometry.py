"""The robot cell's fixed geometry, from the paper (section V), in SI units and base_link.

Every component that needs the paper's start, goal, search area or obstacle cases reads them
from here, so the digital twin, the planner and the trials agree by construction.
"""

from dataclasses import dataclass

import numpy as np

#: TF frames (REP-103/105): the robot base (z up), the endpoint (the flange/TCP) and the depth
#: camera's optical frame (z forward, x right, y down). The twin's recorded bags name the
#: optical frame `camera` (collect.CAMERA_FRAME), related by the perception nodes' fallback
#: camera pose parameters, since those bags carry no TF.
BASE_FRAME = 'base_link'
TOOL_FRAME = 'tool0'
CAMERA_OPTICAL_FRAME = 'camera_optical_frame'
#: tool0's orientation in base_link during transport, quaternion (x, y, z, w): fixed (paper
#: II-A), Sigma_e's y and z axes opposite to Sigma_b's, a half turn about x (tool down).
TOOL_QUATERNION = np.array([1.0, 0.0, 0.0, 0.0])
#: Endpoint start p_s and goal p_g [m, base_link] (paper V-B).
START = np.array([0.350, 0.450, -1.000])
GOAL = np.array([-0.250, 0.450, -1.000])
#: Endpoint x velocity at the control point v_c^x [m/s] (paper V-B; negative: towards the goal).
CONTROL_VELOCITY_X = -0.8
#: Search area ABCD of the control point p_c: x and z ranges [m, base_link] (paper V-B).
SEARCH_X = (-0.150, 0.250)
SEARCH_Z = (-1.000, -0.920)
#: Grid resolution of the control-point candidates [m] (paper V-C3: 25 candidates).
SEARCH_DX = 0.100
SEARCH_DZ = 0.020
#: Safety margin d*_min [m] (paper V-C3: twice the largest std of the observed d_min).
CLEARANCE_THRESHOLD = 0.0156
#: How long the fabric is followed after the robot stops at the goal [s]: predicted by the
#: planner, recorded by the twin's data collection (its swing is still part of the transport).
SETTLE_TIME = 0.5
#: Fabric sizes of the paper (V-A, V-C3), width x height including the clamped part [m].
FABRIC_SIZES = {'M': (0.280, 0.415), 'L': (0.280, 0.440), 'S': (0.280, 0.390)}
#: Footprints of the paper's obstacles, x by y [m], and their height above the floor [m].
OBSTACLE_A_SIZE = (0.200, 0.200)
OBSTACLE_B_SIZE = (0.100, 0.100)
OBSTACLE_HEIGHT = 0.950


@dataclass(frozen=True)
class ObstacleCase:
    """One obstacle case in the robot working space (x-z plane) [m, base_link]."""

    name: str
    x_min: float
    x_max: float
    z_max: float
    #: The control point the paper chose for this case [m, base_link] (None: not given).
    paper_control: tuple | None = None

    @property
    def z_floor(self) -> float:
        """Floor height under the obstacle [m, base_link]."""
        return self.z_max - OBSTACLE_HEIGHT


#: Table III of the paper, plus the obstacle of Fig. 10 (V-C3).
PAPER_CASES = (
    ObstacleCase('case1', 0.1746, 0.3821, -1.3483, (0.050, 0.450, -0.940)),
    ObstacleCase('case2', 0.1487, 0.3580, -1.3479, (-0.150, 0.450, -0.940)),
    ObstacleCase('case3', 0.1981, 0.2989, -1.3480, (-0.050, 0.450, -0.980)),
    ObstacleCase('case4', 0.1566, 0.2562, -1.3485, (-0.150, 0.450, -0.960)),
    ObstacleCase('fig10', 0.1755, 0.3727, -1.3481),
)


# --- Clamp tool, fabric attachment and camera: not given by the paper; chosen for the twin
# --- (docs/digital-twin.md says why). Perception uses the same numbers to cut the tool away.

#: Clamp tool as a box relative to the endpoint: center offset and size [m, base_link axes].
#: The endpoint (TCP) is the clamp's lower lip; the tool's plates rise 50 mm above it.
CLAMP_TOOL_OFFSET = np.array([0.030, 0.000, 0.025])
CLAMP_TOOL_SIZE = np.array([0.080, 0.300, 0.050])
#: Where the fabric leaves the clamp (the middle of its clamped edge at the lip), relative to
#: the endpoint [m, base_link axes]; the clamped band of the fabric lies above it, in the tool.
FABRIC_ATTACH_OFFSET = np.array([0.060, 0.000, 0.000])
#: Depth camera pose in base_link: position [m] and orientation quaternion (x, y, z, w) of the
#: optical frame (z forward, x right, y down). Behind and above the start, on the far side
#: from the robot, looking at (0.15, 0.45, -1.25): it sees the fabric's face and the
#: obstacle's top obliquely, and the fabric near the goal leaves its working range.
CAMERA_POSITION = np.array([1.100, 0.900, -0.800])
#: The depth camera's working range along its optical axis [m] (a MotionCam-3D M+'s).
CAMERA_DEPTH_RANGE = (0.5, 1.45)
CAMERA_QUATERNION = np.array([0.44637, 0.70535, -0.46532, -0.29447])

#: Apparent thickness of the at-rest box [m] (camera noise and slight curl).
AT_REST_THICKNESS = 0.008

#: Fabric A at rest as the camera pipeline sees it: S with the center given as an offset from
#: the endpoint [m, base_link axes]; theta = pi/2 (e_f^x = +z: l_x is the visible height, l_y
#: the width). Measured: mean of the first 5 frames (at rest) of the 100 twin trajectories of
#: out/A_train.npz through the perception (std 0.5-2 mm, 0.3 deg); the clamped part is hidden,
#: so the visible height is 0.390 m of the 0.415 m.
AT_REST = np.array([0.060, 0.000, -0.201, 0.390, FABRIC_SIZES['M'][0],
                    AT_REST_THICKNESS, np.pi / 2])


@dataclass(frozen=True)
class Box3:
    """An axis-aligned box [m, base_link]: min and max corners."""

    min_corner: tuple
    max_corner: tuple


@dataclass(frozen=True)
class Scenario3D:
    """A 3D transport scenario [m, base_link].

    start, goal, the control points' search box and grid steps (dx, dy, dz), the obstacle
    boxes, and the fabric's hanging height and width.
    """

    start: tuple
    goal: tuple
    search: Box3
    steps: tuple
    obstacles: tuple
    fabric_size: tuple

    def rest_box(self) -> np.ndarray:
        """Return the fabric's box S (7,) hanging still under the start [m, rad].

        Like AT_REST, with this scenario's fabric size.
        """
        height, width = self.fabric_size
        box = AT_REST.copy()
        box[2] = FABRIC_ATTACH_OFFSET[2] - height / 2
        box[3], box[4] = height, width
        box[:3] += self.start
        return box


#: The T-shirt front panel transport over a sewing machine (paper V-C4). The paper gives p_s, p_g
#: and the chosen p_c = (0.200, 0.350, -0.760) m but not the machine's geometry: the obstacle is
#: our envelope of a sewing machine's head and arm (0.25 m along x, 0.40 m along y), its top
#: 0.42 m below p_s, so a T-shirt panel (0.45 m) hanging still under the straight path hits it.
#: The search box holds the paper's p_c: x 0.0-0.4 m, y 0.25-0.45 m, z up to 0.16 m above p_s.
#: The fabric is the paper's T-shirt front panel (fabric D), 0.450 m tall and 0.335 m wide.
TSHIRT_SCENARIO = Scenario3D(
    start=(0.450, 0.250, -0.880),
    goal=(-0.150, 0.450, -0.880),
    search=Box3((0.000, 0.250, -0.880), (0.400, 0.450, -0.720)),
    steps=(0.100, 0.050, 0.020),
    obstacles=(Box3((0.050, 0.250, -1.650), (0.300, 0.650, -1.300)),),
    fabric_size=(0.450, 0.335),
)
