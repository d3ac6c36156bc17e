"""Every obb_fabric_msgs interface constructs, serializes and deserializes."""

import math

import pytest
from geometry_msgs.msg import Point, Vector3
from obb_fabric_msgs import action, msg, srv
from rclpy.serialization import deserialize_message, serialize_message

MESSAGES = [msg.FabricObb, msg.FabricObbSeries, msg.EndpointState, msg.Obstacle,
            msg.ObstacleArray, msg.PlannedTrajectory]
SERVICES = [srv.PredictFabricMotion]
ACTIONS = [action.PlanTransport, action.ExecuteTrajectory]


def _parts():
    for cls in MESSAGES:
        yield cls
    for cls in SERVICES:
        yield cls.Request
        yield cls.Response
    for cls in ACTIONS:
        yield cls.Goal
        yield cls.Result
        yield cls.Feedback


@pytest.mark.parametrize('cls', list(_parts()), ids=lambda c: c.__qualname__)
def test_default_round_trip(cls):
    instance = cls()
    assert deserialize_message(serialize_message(instance), cls) == instance


def test_filled_trajectory_round_trip():
    box = msg.FabricObb(theta=math.pi / 2, point_count=123, partial=True)
    box.center = Point(x=0.4, y=0.45, z=-1.25)
    box.size = Vector3(x=0.4, y=0.28, z=0.01)
    box.header.frame_id = 'base_link'
    plan = msg.PlannedTrajectory(
        time_from_start=[0.0, 0.1], positions=[Point(x=0.35), Point(x=0.3)],
        velocities=[Vector3(), Vector3(x=-0.8)], accelerations=[Vector3(), Vector3()],
        path_length=0.632, predicted_min_distance=0.02, clearance_threshold=0.0156)
    plan.predicted.boxes = [box, box]
    back = deserialize_message(serialize_message(plan), msg.PlannedTrajectory)
    assert back == plan
    assert back.predicted.boxes[1].center.z == pytest.approx(-1.25)
    assert back.predicted.boxes[0].partial is True


def test_service_and_action_fields():
    request = srv.PredictFabricMotion.Request(observed=[msg.FabricObb()] * 5)
    assert len(deserialize_message(serialize_message(request),
                                   srv.PredictFabricMotion.Request).observed) == 5
    goal = action.PlanTransport.Goal(clearance_threshold=0.02, execute=True)
    goal.obstacles = [msg.Obstacle(x_min=0.17, x_max=0.38, z_max=-1.348)]
    back = deserialize_message(serialize_message(goal), action.PlanTransport.Goal)
    assert back.obstacles[0].z_max == pytest.approx(-1.348) and back.execute
