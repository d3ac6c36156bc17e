"""sensor_msgs/PointCloud2 <-> NumPy, without sensor_msgs_py (not installable from PyPI).

Reading is zero-copy: the message's byte buffer is viewed as a structured array. Writing
assigns the data as an `array.array('B')`, which rclpy takes without a per-element check.
Organized clouds (height > 1) keep their (height, width) shape; NaN marks "no return".
"""

import array

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

#: PointField datatype -> NumPy dtype (little-endian).
_DATATYPES = {
    PointField.INT8: np.dtype('i1'),
    PointField.UINT8: np.dtype('u1'),
    PointField.INT16: np.dtype('<i2'),
    PointField.UINT16: np.dtype('<u2'),
    PointField.INT32: np.dtype('<i4'),
    PointField.UINT32: np.dtype('<u4'),
    PointField.FLOAT32: np.dtype('<f4'),
    PointField.FLOAT64: np.dtype('<f8'),
}


class MalformedCloudError(ValueError):
    """A PointCloud2 whose layout cannot be read; the message names the problem."""


def cloud_dtype(msg: PointCloud2) -> np.dtype:
    """Return the structured dtype of one point of `msg`, checking its layout."""
    if msg.is_bigendian:
        raise MalformedCloudError('big-endian PointCloud2 is not supported')
    names, formats, offsets = [], [], []
    for field in msg.fields:
        if field.datatype not in _DATATYPES:
            raise MalformedCloudError(
                f'field {field.name!r} has unsupported datatype {field.datatype}')
        if field.count != 1:
            raise MalformedCloudError(
                f'field {field.name!r} has count {field.count}; only scalar fields are supported')
        dtype = _DATATYPES[field.datatype]
        if field.offset + dtype.itemsize > msg.point_step:
            raise MalformedCloudError(
                f'field {field.name!r} at offset {field.offset} does not fit in '
                f'point_step {msg.point_step}')
        names.append(field.name)
        formats.append(dtype)
        offsets.append(field.offset)
    if len(set(names)) != len(names):
        raise MalformedCloudError(f'duplicate field names in {names}')
    # Fields that share bytes (x declared float64 over two float32) would read garbage.
    spans = sorted((offset, offset + dtype.itemsize, name)
                   for name, dtype, offset in zip(names, formats, offsets, strict=True))
    for (_, end, name), (start, _, following) in zip(spans, spans[1:], strict=False):
        if start < end:
            raise MalformedCloudError(f'fields {name!r} and {following!r} overlap (bytes '
                                      f'{start}..{end - 1} belong to both)')
    try:
        return np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                         'itemsize': msg.point_step})
    except (ValueError, TypeError) as error:   # e.g. an empty field name
        raise MalformedCloudError(f'fields {names} do not form a point: {error}') from None


def _buffer(msg: PointCloud2):
    return memoryview(msg.data) if not isinstance(msg.data, bytes) else msg.data


def structured_view(msg: PointCloud2) -> np.ndarray:
    """View the cloud's data as a structured array of shape (height, width), zero-copy.

    Rows may be padded (row_step > width * point_step, as some drivers align them): the view
    then strides over the padding.
    """
    dtype = cloud_dtype(msg)
    if msg.point_step == 0:
        raise MalformedCloudError('point_step is 0')
    if msg.row_step < msg.width * msg.point_step:
        raise MalformedCloudError(
            f'row_step {msg.row_step} < width {msg.width} * point_step {msg.point_step}')
    expected = msg.height * msg.row_step
    if len(msg.data) != expected:
        raise MalformedCloudError(
            f'data length {len(msg.data)} != height {msg.height} * row_step {msg.row_step} '
            f'= {expected}')
    return np.ndarray(shape=(msg.height, msg.width), dtype=dtype, buffer=_buffer(msg),
                      strides=(msg.row_step, msg.point_step))


def read_points(msg: PointCloud2, fields=('x', 'y', 'z'), organized: bool = False,
                skip_nans: bool = False) -> np.ndarray:
    """Return the named fields as a float32 array.

    Shape (N, k) with N = height * width, or (height, width, k) when `organized`. With
    `skip_nans`, points with a NaN in any requested field are dropped (unorganized only).
    Raises MalformedCloudError naming the problem: a missing field, a bad layout.
    """
    view = structured_view(msg)
    missing = [name for name in fields if name not in view.dtype.names]
    if missing:
        raise MalformedCloudError(
            f'missing field(s) {missing}; the cloud has {list(view.dtype.names)}')
    if organized and skip_nans:
        raise ValueError('skip_nans drops points, so it cannot keep the cloud organized')
    dtypes = {view.dtype.fields[name][0] for name in fields}
    offsets = [view.dtype.fields[name][1] for name in fields]
    contiguous = offsets == list(range(offsets[0], offsets[0] + 4 * len(fields), 4))
    if dtypes == {np.dtype('<f4')} and contiguous:
        # The fields sit side by side as float32: a strided view of the buffer, no copy.
        points = np.ndarray(shape=(msg.height, msg.width, len(fields)), dtype=np.float32,
                            buffer=_buffer(msg), offset=offsets[0],
                            strides=(msg.row_step, msg.point_step, 4))
    else:
        points = np.stack([view[name].astype(np.float32) for name in fields], axis=-1)
    if organized:
        return points
    points = points.reshape(-1, len(fields))
    if skip_nans:
        points = points[~np.isnan(points).any(axis=1)]
    return points


def make_cloud(points: np.ndarray, frame_id: str, stamp, extra: dict | None = None) -> PointCloud2:
    """Build a PointCloud2 with float32 x, y, z (+ float32 `extra` fields) from NumPy.

    `points` is (N, 3) for an unorganized cloud or (H, W, 3) for an organized one, in the
    frame `frame_id` [m]; NaN marks a pixel with no return. `stamp` is a
    builtin_interfaces/Time (the capture time). `extra` maps a field name to an array of the
    same leading shape as `points`.
    """
    points = np.asarray(points)
    if points.ndim not in (2, 3) or points.shape[-1] != 3:
        raise ValueError(f'points must be (N, 3) or (H, W, 3), got {points.shape}')
    height, width = points.shape[:2] if points.ndim == 3 else (1, points.shape[0])
    extra = extra or {}
    names = ['x', 'y', 'z', *extra]
    packed = np.empty((height, width), dtype=np.dtype({
        'names': names, 'formats': ['<f4'] * len(names),
        'offsets': [4 * i for i in range(len(names))], 'itemsize': 4 * len(names)}))
    flat = packed.view(np.float32).reshape(height, width, len(names))
    flat[..., :3] = points.reshape(height, width, 3)
    for i, (name, values) in enumerate(extra.items(), start=3):
        values = np.asarray(values)
        if values.shape != points.shape[:-1]:
            raise ValueError(f'extra field {name!r} has shape {values.shape}, '
                             f'expected {points.shape[:-1]}')
        flat[..., i] = values.reshape(height, width)
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.height, msg.width = height, width
    msg.fields = [PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, name in enumerate(names)]
    msg.is_bigendian = False
    msg.point_step = 4 * len(names)
    msg.row_step = msg.point_step * width
    msg.is_dense = not np.isnan(flat).any()
    msg.data = array.array('B', packed.tobytes())
    return msg
