"""PointCloud2 <-> NumPy: round trips for each layout, a clear error for each malformed cloud."""

import array

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField

from obb_fabric.pointcloud import MalformedCloudError, make_cloud, read_points

STAMP = Time(sec=12, nanosec=345)


def _points(shape, seed=0):
    return np.random.default_rng(seed).normal(size=(*shape, 3)).astype(np.float32)


def test_unorganized_round_trip():
    pts = _points((1000,))
    msg = make_cloud(pts, 'camera', STAMP)
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 1000, 12, 12000)
    assert msg.is_dense and msg.header.frame_id == 'camera' and msg.header.stamp == STAMP
    np.testing.assert_array_equal(read_points(msg), pts)


def test_organized_round_trip_with_nans_survives_serialization():
    pts = _points((40, 60))
    pts[3, 5] = np.nan
    msg = deserialize_message(serialize_message(make_cloud(pts, 'camera', STAMP)), PointCloud2)
    assert (msg.height, msg.width) == (40, 60) and not msg.is_dense
    back = read_points(msg, organized=True)
    np.testing.assert_array_equal(back, pts)
    assert read_points(msg, skip_nans=True).shape == (40 * 60 - 1, 3)


def test_extra_fields_and_field_selection():
    pts = _points((10, 20))
    intensity = np.arange(200, dtype=np.float32).reshape(10, 20)
    msg = make_cloud(pts, 'camera', STAMP, extra={'intensity': intensity})
    assert [f.name for f in msg.fields] == ['x', 'y', 'z', 'intensity']
    np.testing.assert_array_equal(read_points(msg, fields=('intensity',), organized=True)[..., 0],
                                  intensity)
    np.testing.assert_array_equal(read_points(msg, fields=('z', 'x'))[:, 1], pts[..., 0].ravel())


def test_read_is_zero_copy_for_packed_xyz():
    msg = make_cloud(_points((100,)), 'camera', STAMP)
    points = read_points(msg)
    assert not points.flags.owndata


def test_padded_layout_with_other_datatypes():
    # A camera-style layout: x, y, z float32, 4 bytes padding, rgb uint32, then a float64.
    dtype = np.dtype({'names': ['x', 'y', 'z', 'rgb', 't'],
                      'formats': ['<f4', '<f4', '<f4', '<u4', '<f8'],
                      'offsets': [0, 4, 8, 16, 24], 'itemsize': 32})
    data = np.zeros(7, dtype=dtype)
    data['x'], data['z'], data['t'] = np.arange(7), -np.arange(7), 0.5
    msg = PointCloud2(height=1, width=7, point_step=32, row_step=224, is_bigendian=False)
    msg.fields = [PointField(name='x', offset=0, datatype=PointField.FLOAT32, count=1),
                  PointField(name='y', offset=4, datatype=PointField.FLOAT32, count=1),
                  PointField(name='z', offset=8, datatype=PointField.FLOAT32, count=1),
                  PointField(name='rgb', offset=16, datatype=PointField.UINT32, count=1),
                  PointField(name='t', offset=24, datatype=PointField.FLOAT64, count=1)]
    msg.data = array.array('B', data.tobytes())
    xyz = read_points(msg)
    np.testing.assert_array_equal(xyz[:, 0], np.arange(7))
    np.testing.assert_array_equal(xyz[:, 2], -np.arange(7))
    np.testing.assert_array_equal(read_points(msg, fields=('t',))[:, 0], 0.5)


def _good():
    return make_cloud(_points((4, 5)), 'camera', STAMP)


def _missing_z(msg):
    msg.fields = msg.fields[:2]


def _big_endian(msg):
    msg.is_bigendian = True


def _bad_datatype(msg):
    msg.fields[2].datatype = 42


def _bad_point_step(msg):
    msg.point_step = 8
    msg.row_step = 8 * msg.width


def _short_data(msg):
    msg.data = msg.data[:-12]


def _bad_row_step(msg):
    msg.row_step -= 4   # shorter than a row of points (a longer one is padding, accepted)


@pytest.mark.parametrize('damage,needle', [
    (_missing_z, 'missing field'), (_big_endian, 'big-endian'),
    (_bad_datatype, 'unsupported datatype'), (_bad_point_step, 'does not fit in point_step'),
    (_short_data, 'data length'), (_bad_row_step, 'row_step')])
def test_malformed_cloud_errors_name_the_problem(damage, needle):
    msg = _good()
    damage(msg)
    with pytest.raises(MalformedCloudError, match=needle):
        read_points(msg)


def test_padded_rows_are_read_over_their_padding():
    points = _points((4, 5))
    msg = make_cloud(points, 'camera', STAMP)
    pad = 20   # bytes after each row, as a driver that aligns rows writes them
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(4, msg.row_step)
    padded = np.concatenate([rows, np.full((4, pad), 0xFF, np.uint8)], axis=1)
    msg.row_step += pad
    msg.data = padded.tobytes()
    np.testing.assert_array_equal(read_points(msg, organized=True), points)
    np.testing.assert_array_equal(read_points(msg, fields=('z', 'x')),
                                  points.reshape(-1, 3)[:, [2, 0]])


def test_make_cloud_rejects_wrong_shape():
    with pytest.raises(ValueError, match='points must be'):
        make_cloud(np.zeros((5, 2), np.float32), 'camera', STAMP)
