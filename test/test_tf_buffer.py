"""The plain TF buffer: chains, inverses, timed transforms, errors (no ROS graph)."""

import numpy as np
import pytest
from geometry_msgs.msg import TransformStamped
from tf2_msgs.msg import TFMessage

from obb_fabric.tf_buffer import TransformBuffer, TransformError, transform_matrix
from obb_fabric.tf_io import transform_stamped

#: base_link -> camera_link (a hand-eye result) and camera_link -> its optical frame (REP-103).
T_BASE_LINK = transform_matrix([1.1, 0.9, -0.8], [0.1, 0.2, 0.3, 0.9])
T_LINK_OPTICAL = transform_matrix([0.0, 0.015, 0.0], [-0.5, 0.5, -0.5, 0.5])


def _camera_tree() -> TransformBuffer:
    buffer = TransformBuffer(horizon=2.0, tolerance=0.05)
    buffer.set_transform('base_link', 'camera_link', T_BASE_LINK, static=True)
    buffer.set_transform('camera_link', 'camera_depth_optical_frame', T_LINK_OPTICAL, static=True)
    return buffer


def test_a_chain_composes_and_inverts():
    buffer = _camera_tree()
    expected = T_BASE_LINK @ T_LINK_OPTICAL
    np.testing.assert_allclose(buffer.lookup('base_link', 'camera_depth_optical_frame'), expected)
    np.testing.assert_allclose(buffer.lookup('camera_depth_optical_frame', '/base_link'),
                               np.linalg.inv(expected), atol=1e-12)
    np.testing.assert_allclose(buffer.lookup('camera_link', 'camera_link'), np.eye(4))


def test_timed_transforms_interpolate_within_their_samples_only():
    buffer = _camera_tree()
    buffer.set_transform('base_link', 'tool0', transform_matrix([0, 0, 0], [0, 0, 0, 1]), 10.0)
    buffer.set_transform('base_link', 'tool0', transform_matrix([0.2, 0, 0], [0, 0, 1, 0]), 11.0)
    half = buffer.lookup('base_link', 'tool0', 10.5)
    np.testing.assert_allclose(half[:3, 3], [0.1, 0, 0])
    np.testing.assert_allclose(half[:3, :3], transform_matrix([0] * 3, [0, 0, 1, 1])[:3, :3],
                               atol=1e-12)   # half of the 180 deg turn about z
    # Across the tree: the tool seen from the camera's optical frame.
    np.testing.assert_allclose(buffer.lookup('camera_depth_optical_frame', 'tool0', 11.0),
                               np.linalg.inv(T_BASE_LINK @ T_LINK_OPTICAL)
                               @ transform_matrix([0.2, 0, 0], [0, 0, 1, 0]), atol=1e-12)
    np.testing.assert_allclose(buffer.lookup('base_link', 'tool0', 11.04)[:3, 3], [0.2, 0, 0])
    with pytest.raises(TransformError, match='near t = 12.000'):
        buffer.lookup('base_link', 'tool0', 12.0)
    np.testing.assert_allclose(buffer.lookup('base_link', 'tool0')[:3, 3], [0.2, 0, 0])


def test_unknown_and_unconnected_frames_raise():
    buffer = _camera_tree()
    buffer.set_transform('map', 'odom', np.eye(4), static=True)
    with pytest.raises(TransformError, match="'world' is unknown"):
        buffer.lookup('base_link', 'world')
    with pytest.raises(TransformError, match='not connected'):
        buffer.lookup('base_link', 'odom')
    with pytest.raises(ValueError):
        buffer.set_transform('tool0', 'tool0', np.eye(4))


def test_tf_messages_round_trip_through_the_buffer():
    from builtin_interfaces.msg import Time
    msg = TFMessage(transforms=[transform_stamped('base_link', 'camera_link', T_BASE_LINK,
                                                  Time(sec=3)),
                                TransformStamped()])   # empty frame names: skipped
    buffer = TransformBuffer()
    assert buffer.add_message(msg, static=True) == 1
    np.testing.assert_allclose(buffer.lookup('base_link', 'camera_link'), T_BASE_LINK,
                               atol=1e-12)


@pytest.mark.parametrize('field, value', [('translation.x', float('nan')),
                                          ('rotation.w', float('inf')),
                                          ('rotation.w', 0.0)])   # with x = y = z = 0: no rotation
def test_a_transform_that_is_not_finite_is_skipped_and_never_looked_up(field, value):
    from builtin_interfaces.msg import Time
    bad = transform_stamped('base_link', 'tool0', np.eye(4), Time(sec=3))
    part, name = field.split('.')
    setattr(getattr(bad.transform, part), name, value)
    buffer = _camera_tree()
    assert buffer.add_message(TFMessage(transforms=[bad]), static=False) == 0
    with pytest.raises(TransformError, match='unknown'):
        buffer.lookup('base_link', 'tool0', 3.0)
    with pytest.raises(ValueError, match='not a finite'):
        buffer.set_transform('base_link', 'tool0', np.full((4, 4), np.nan), 3.0)


def test_a_chain_that_overflows_raises_instead_of_returning_inf():
    buffer = TransformBuffer()
    far = transform_matrix([1e308, 0, 0], [0, 0, 0, 1])
    buffer.set_transform('base_link', 'a', far, static=True)
    buffer.set_transform('a', 'b', far, static=True)
    with pytest.raises(TransformError, match='not finite'):
        buffer.lookup('base_link', 'b')
    np.testing.assert_allclose(buffer.lookup('a', 'base_link'),    # the rigid inverse
                               transform_matrix([-1e308, 0, 0], [0, 0, 0, 1]))
