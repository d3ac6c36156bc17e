"""The motion_monitor node's parameters: one dataclass (obb_fabric.parameters), no rclpy.

Each field is a ROS parameter of the same name (unit, range or choices, description); the node
declares them with `ros_node.declare_dataclass`, and `settings(margin)` gives the monitor's
`MonitorSettings`. config/motion_monitor.yaml holds every one at its default.
"""

from dataclasses import dataclass

from obb_fabric.cell_geometry import CLEARANCE_THRESHOLD
from obb_fabric.parameters import param
from obb_fabric.topics import SceneTopics
from obb_fabric_driver.bridge_params import BridgeParams
from obb_fabric_planner.monitor import MonitorSettings
from obb_fabric_predictor.config import PRECISIONS, RuntimeParams

_S = MonitorSettings()
_BRIDGE = BridgeParams()


def _margin(value) -> None:
    if value != 'calibrated':
        float(value)   # a ValueError names a non-number


@dataclass(frozen=True)
class MonitorParams(RuntimeParams, SceneTopics):
    """Every parameter of the motion_monitor node (SI units; frames named)."""

    threads: int = param(1, 'torch CPU threads of a learned model in this node', 'count', 1, 64)
    precision: str = param('bfloat16', 'matrix products of a learned model (bfloat16, as '
                           "fabric_predictor's rolling prediction: 0.5 mm from float32, "
                           'faster with AMX)', choices=PRECISIONS)
    margin: str = param('calibrated', "predicted d_min below which the monitor acts: "
                        "'calibrated' (the calibration file beside the model, the planner's "
                        'margin) or a number in metres', check=_margin)
    configured_margin: float = param(CLEARANCE_THRESHOLD, 'margin when the model has no '
                                     'calibration file', 'm', 0.0, 1.0)
    lead_time: float = param(_S.lead_time, 'from the camera frame to the splice point', 's',
                             0.0, 2.0)
    lifts: tuple = param(_S.lifts, 'extra heights of the replanned tails', 'm')
    rise_times: tuple = param(_S.rise_times, 'times over which a tail reaches them', 's')
    fall_time: float = param(_S.fall_time, 'lowering of a lifted naive path onto its goal',
                             's', 1e-3, 10.0)
    stop_times: tuple = param(_S.stop_times, 'durations of the controlled stops', 's')
    tolerance: float = param(_S.tolerance, 'how far below the margin the predicted d_min of '
                             'going on may fall before the monitor acts (the scatter of a '
                             "nominal motion's re-predictions)", 'm', 0.0, 1.0)
    min_gain: float = param(_S.min_gain, 'with nothing predicted safe, how much better than '
                            'going on an alternative must be predicted', 'm', 0.0, 1.0)
    max_acceleration: float = param(_S.max_acceleration, 'largest endpoint acceleration of a '
                                    "tail (the bridge's limit)", 'm/s^2', 0.1, 100.0)
    max_height: float = param(_S.max_height, 'highest endpoint z of a tail, base_link', 'm')
    splice_margin: float = param(_BRIDGE.splice_margin(), 'a splice point later than where '
                                 'the arm is by less than this when the request leaves is '
                                 "moved to it (BridgeParams.splice_margin: the bridge's queued "
                                 "and lead cycles and the request's, 0.088 for its buffered "
                                 'default, 0.04 synchronous as in the twin)', 's', 0.0, 1.0)
    cycle_period: float = param(0.008, "the bridge's control cycle: the tails' sample period",
                                's', 1e-3, 0.1)
    window: int = param(5, 'observed boxes the predictor needs (L)', 'count', 1, 100)
    max_gap: float = param(0.12, 'largest gap between consecutive boxes of one window, on '
                           "the plan's clock", 's', 1e-3, 10.0)
    trajectory_topic: str = param('planner/trajectory', 'the plan being executed '
                                  '(PlannedTrajectory)')
    decision_topic: str = param('planner/monitor', 'every decision (MonitorDecision)')
    splice_service: str = param('splice_trajectory', "the bridge's SpliceTrajectory service")
    frame_id: str = param('base_link', 'frame of plans, boxes, obstacles and tails')

    def settings(self, margin: float) -> MonitorSettings:
        """Return the monitor's settings with the resolved `margin` [m]."""
        return MonitorSettings(
            margin=margin, lead_time=self.lead_time, lifts=tuple(self.lifts),
            rise_times=tuple(self.rise_times), fall_time=self.fall_time,
            stop_times=tuple(self.stop_times), min_gain=self.min_gain, tolerance=self.tolerance,
            max_acceleration=self.max_acceleration, max_height=self.max_height)
