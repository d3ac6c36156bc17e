"""The fabric_predictor node's parameters: one dataclass, the only place they are defined.

Each field is a ROS parameter of the same name (obb_fabric.parameters); the node declares them
with `ros_node.declare_dataclass`; config/fabric_predictor.yaml holds their defaults
(test_predictor_node checks it). No rclpy.
"""

from dataclasses import dataclass

from obb_fabric.parameters import param
from obb_fabric.topics import FabricTopics
from obb_fabric_predictor.config import PRECISIONS, RuntimeParams
from obb_fabric_predictor.rollout import CAMERA_PERIOD


@dataclass(frozen=True)
class FabricPredictorParams(RuntimeParams, FabricTopics):
    """Every parameter of the fabric_predictor node (SI units)."""

    # One prediction (batch 1) gains nothing from a second thread, whose spinning costs the
    # rest of the graph the CPU (docs/results.md, the running graph).
    threads: int = param(1, 'torch CPU threads of a learned model in this node', 'count', 1, 64)
    rolling_precision: str = param('bfloat16', 'matrix products of the rolling prediction (the '
                                   'service uses `precision`)', choices=PRECISIONS)
    max_box_wait: float = param(CAMERA_PERIOD, 'longest a box may wait in the queue and still '
                                'be rolled out at once; later ones are buffered only (the '
                                'newest is predicted when caught up)', 's', 0.0, 10.0)
    predicted_topic: str = param('fabric/predicted', 'rolling prediction (FabricObbSeries)')
    service_name: str = param('predict_fabric_motion', 'name of the PredictFabricMotion service')
    horizon: float = param(1.0, 'time span of the rolling prediction', 's', 0.0, 60.0)
    max_gap: float = param(0.12, 'largest gap between consecutive observed boxes that still '
                           'counts as one sequence', 's', 0.0, 10.0)
