"""The transport_planner node's parameters: one dataclass, the only place they are defined.

Each field is a ROS parameter of the same name (obb_fabric.parameters: unit, range or choices,
description); the node declares them with `ros_node.declare_dataclass`, config/
transport_planner.yaml holds their defaults (test_planner_request checks it), and
`request.plan_request` reads the planning policy from the same object. No rclpy.
"""

from dataclasses import dataclass

from obb_fabric.cell_geometry import (
    CLEARANCE_THRESHOLD,
    CONTROL_VELOCITY_X,
    SEARCH_DX,
    SEARCH_DZ,
    SEARCH_X,
    SEARCH_Z,
    SETTLE_TIME,
)
from obb_fabric.parameters import param
from obb_fabric.topics import FOLLOW_JOINT_TRAJECTORY_ACTION, SceneTopics
from obb_fabric_driver.vs087_kinematics import JOINT_NAMES
from obb_fabric_planner.planner import MAX_ACCELERATION
from obb_fabric_planner.search import FALLBACKS, SEARCH_MODES
from obb_fabric_planner.trajectory_msg import COMMAND_RATE_HZ
from obb_fabric_predictor.config import RuntimeParams
from obb_fabric_predictor.rollout import WINDOW

#: How `execute` runs a plan.
EXECUTE_VIA = ('execute_trajectory', 'follow_joint_trajectory')


@dataclass(frozen=True)
class TransportPlannerParams(RuntimeParams, SceneTopics):
    """Every parameter of the transport_planner node (SI units; frames named)."""

    predictor_mode: str = param('in_process', "'in_process' (the model parameter) or 'service'",
                                choices=('in_process', 'service'))
    service_name: str = param('predict_fabric_motion', 'PredictFabricMotion service name')
    service_window: int = param(WINDOW, 'observed boxes the service predictor needs', 'count',
                                1, 100)
    service_timeout: float = param(10.0, 'timeout of one prediction request', 's', 1e-3, 600.0)
    action_name: str = param('plan_transport', 'name of the PlanTransport action')
    execute_action: str = param('execute_trajectory', 'driver ExecuteTrajectory action name')
    execute_timeout: float = param(60.0, 'time the driver may take to execute a plan', 's',
                                   1e-3, 3600.0)
    trajectory_topic: str = param('planner/trajectory', 'the plan (PlannedTrajectory, latched)')
    path_topic: str = param('planner/path', 'the plan as nav_msgs/Path (latched)')
    markers_topic: str = param('planner/markers', 'MarkerArray of each planning run (latched)')
    frame_id: str = param('base_link', 'frame of every output')
    search_x_min: float = param(SEARCH_X[0], 'search area ABCD: smallest control-point x', 'm',
                                -2.0, 2.0)
    search_x_max: float = param(SEARCH_X[1], 'search area ABCD: largest control-point x', 'm',
                                -2.0, 2.0)
    search_lift: float = param(round(SEARCH_Z[1] - SEARCH_Z[0], 9), 'search area ABCD: highest '
                               'control point above p_s^z (eq. 10b)', 'm', 0.0, 2.0)
    search_dx: float = param(SEARCH_DX, 'grid step of the control points along x', 'm',
                             1e-4, 2.0, flags=('--dx',))
    search_dz: float = param(SEARCH_DZ, 'grid step of the control points along z', 'm',
                             1e-4, 2.0, flags=('--dz',))
    search_dy: float = param(0.05, '3D only: grid step of the control points along y, between '
                             'p_s^y and p_g^y', 'm', 1e-4, 2.0)
    control_velocity_x: float = param(CONTROL_VELOCITY_X, 'endpoint x velocity at p_c, < 0',
                                      'm/s', -5.0, -1e-3)
    clearance: str = param('calibrated', "default margin: 'calibrated' (the calibration file "
                           'beside the model checkpoint; clearance_threshold, with a warning, '
                           "when it has none) or 'configured' (clearance_threshold)",
                           choices=('calibrated', 'configured'))
    clearance_threshold: float = param(CLEARANCE_THRESHOLD, 'configured safety margin d*_min',
                                       'm', 0.0, 1.0)
    settle_time: float = param(SETTLE_TIME, 'prediction time after the goal is reached', 's',
                               0.0, 60.0)
    batch_size: int = param(0, 'candidates per predictor call (0 = all at once)', 'count', 0)
    prune: bool = param(True, 'stop predicting a candidate once it is unsafe (same plan, fewer '
                        'predictions)')
    early_stop: bool = param(True, 'evaluate candidates shortest first (1, then doubling '
                             'chunks, or batch_size) and stop at the first chunk with a safe '
                             'one (same plan, fewer predictions; false: all, as the paper)')
    search: str = param('scene', "2D control points: 'scene' (a box from the scene, coarse to "
                        "fine) or 'paper' (the grid over search_x_min..search_dz)",
                        choices=SEARCH_MODES)
    on_no_safe_candidate: str = param('naive', "no safe candidate: 'naive' (send the naive "
                                      "path), 'naive_checked' (only if predicted safe) or "
                                      "'fail'", choices=FALLBACKS)
    max_acceleration: float = param(MAX_ACCELERATION, "scene search: candidates' largest peak "
                                    'endpoint acceleration', 'm/s^2', 1e-3, 1000.0)
    command_rate: float = param(COMMAND_RATE_HZ, 'sample rate of the published plan', 'Hz',
                                1.0, 10000.0)
    require_obstacles: bool = param(True, 'refuse to plan with no obstacle known (else plan the '
                                    'straight path)')
    observation_max_age: float = param(2.0, 'oldest usable observed box, 0 = any age', 's',
                                       0.0)
    max_queued_goals: int = param(100, 'goals waiting while one is planned; more are rejected',
                                  'count', 0)
    multi_dof_topic: str = param('planner/multi_dof_trajectory', 'the plan as trajectory_msgs/'
                                 'MultiDOFJointTrajectory of tool0 (latched)')
    execute_via: str = param('execute_trajectory', "how `execute` runs a plan: "
                             "'execute_trajectory' (the DENSO bridge) or "
                             "'follow_joint_trajectory' (a ros2_control joint trajectory "
                             'controller)', choices=EXECUTE_VIA)
    follow_joint_trajectory_action: str = param(
        FOLLOW_JOINT_TRAJECTORY_ACTION,
        'control_msgs/FollowJointTrajectory action of execute_via follow_joint_trajectory')
    joint_names: tuple = param(tuple(JOINT_NAMES), "the arm's joints J1..J6, in the "
                               "controller's names")
    joint_states_topic: str = param('joint_states', 'sensor_msgs/JointState: the IK seed '
                                    '[rad]')
