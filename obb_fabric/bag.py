"""MCAP bags that `ros2 bag play` and independent readers (e.g. `rosbags`) accept.

Profile `ros2`, channel encoding `cdr`, schemas `ros2msg` made from the installed .msg files
(the type's text, then each dependency after a line of 80 '=' and `MSG: pkg/msg/Type`),
`offered_qos_profiles` channel metadata, so a transient-local topic replays as one, and
rosbag2's `rosbag2` metadata record (`ROS_DISTRO`), so `ros2 bag info` names the distro.
log_time = publish_time = the message's stamp [ns since epoch].

Crash safety: the writer keeps the file a complete MCAP after every chunk it writes (the
chunk, then a Data End and a Footer without summary, overwritten by the next chunk), so a
recording killed between two chunks is readable by any MCAP reader; only the messages of the
chunk being built are lost. A bag damaged anyway (cut by a copy, a full disk) is read up to its
last valid record, with one warning that counts what was lost.

Message classes are imported only from the interface packages of INTERFACE_PACKAGES: a bag's
schema name never chooses an arbitrary module.
"""

import importlib
import logging
import os
import pathlib
import re
import sys

import yaml
from mcap.data_stream import RecordBuilder
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from rclpy.serialization import deserialize_message, serialize_message

_log = logging.getLogger(__name__)
_MAGIC = b'\x89MCAP0\r\n'
#: The ROS distribution named in the rosbag2 metadata record.
ROS_DISTRO = 'jazzy'
#: Interface packages whose message classes a bag may name: the project's and ROS's.
INTERFACE_PACKAGES = frozenset({
    'obb_fabric_msgs', 'action_msgs', 'actionlib_msgs', 'builtin_interfaces', 'control_msgs',
    'diagnostic_msgs', 'geometry_msgs', 'lifecycle_msgs', 'nav_msgs', 'rcl_interfaces',
    'rosgraph_msgs', 'sensor_msgs', 'shape_msgs', 'statistics_msgs', 'std_msgs',
    'stereo_msgs', 'tf2_msgs', 'trajectory_msgs', 'type_description_interfaces',
    'unique_identifier_msgs', 'visualization_msgs'})
_TYPE_NAME = re.compile(r'^([a-z][a-z0-9_]*)/(?:msg/)?([A-Z][A-Za-z0-9]*)$')

_PRIMITIVES = {
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'}
_SEPARATOR = '=' * 80
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
# rosbag2 (Iron and later) writes the policies as strings; Jazzy reads this form.
_QOS_POLICIES = {
    'sensor': {'history': 'keep_last', 'depth': 5, 'reliability': 'best_effort',
               'durability': 'volatile'},
    'reliable': {'history': 'keep_last', 'depth': 100, 'reliability': 'reliable',
                 'durability': 'volatile'},
    'latched': {'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
                'durability': 'transient_local'},
}


class BagError(RuntimeError):
    """A bag that cannot be read (to the end); the message says what and where."""


class UnknownTypeError(BagError):
    """A message type outside the allowed interface packages, or not installed."""


def type_name(msg_or_class) -> str:
    """Return 'pkg/msg/Type' for a message instance or class."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    package = cls.__module__.split('.')[0]
    return f'{package}/msg/{cls.__name__}'


def message_class(name: str):
    """Return the message class for 'pkg/msg/Type' (or 'pkg/Type').

    Only packages of INTERFACE_PACKAGES are imported; anything else raises UnknownTypeError
    naming the type.
    """
    match = _TYPE_NAME.match(str(name))
    if match is None:
        raise UnknownTypeError(f'message type {name!r} is not of the form pkg/msg/Type')
    package, cls = match.groups()
    if package not in INTERFACE_PACKAGES:
        raise UnknownTypeError(f'message type {name!r}: package {package!r} is not an allowed '
                               f'interface package ({", ".join(sorted(INTERFACE_PACKAGES))})')
    try:
        module = importlib.import_module(f'{package}.msg')
    except ImportError as error:
        raise UnknownTypeError(f'message type {name!r}: package {package!r} is not '
                               f'installed ({error})') from None
    found = getattr(module, cls, None)
    if not isinstance(found, type) or not hasattr(found, 'get_fields_and_field_types'):
        raise UnknownTypeError(f'message type {name!r}: no message {cls!r} in {package}')
    return found


def _share_dirs() -> list[pathlib.Path]:
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) + [sys.prefix]
    return [pathlib.Path(p) / 'share' for p in prefixes if p]


def _msg_text(name: str) -> str:
    package, _, cls = name.split('/')
    for share in _share_dirs():
        path = share / package / 'msg' / f'{cls}.msg'
        if path.is_file():
            return path.read_text()
    raise BagError(f'no .msg definition of {name} under {[str(s) for s in _share_dirs()]}')


def _dependencies(name: str, text: str) -> list[str]:
    package = name.split('/')[0]
    deps = []
    for line in text.splitlines():
        tokens = line.split('#', 1)[0].split()
        if len(tokens) < 2:
            continue
        base = re.split(r'[\[<]', tokens[0])[0]
        if base in _PRIMITIVES:
            continue  # constants are primitives too, so they end here
        if base == 'Header':
            deps.append('std_msgs/msg/Header')
        elif '/' in base:
            deps.append(f"{base.split('/')[0]}/msg/{base.split('/')[-1]}")
        else:
            deps.append(f'{package}/msg/{base}')
    return deps


def schema_text(name: str) -> str:
    """Return the ros2msg schema of 'pkg/msg/Type': its .msg and all its dependencies."""
    text = _msg_text(name)
    parts, seen, queue = [text.rstrip('\n')], {name}, _dependencies(name, text)
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        dep_text = _msg_text(dep)
        parts.append(f'{_SEPARATOR}\nMSG: {dep}\n{dep_text.rstrip(chr(10))}')
        queue.extend(_dependencies(dep, dep_text))
    return '\n'.join(parts) + '\n'


def qos_metadata(qos: str) -> str:
    """Return the `offered_qos_profiles` YAML for one of 'sensor', 'reliable', 'latched'."""
    if qos not in _QOS_POLICIES:
        raise ValueError(f'unknown qos {qos!r}; expected one of {sorted(_QOS_POLICIES)}')
    profile = dict(_QOS_POLICIES[qos], deadline=_INFINITE, lifespan=_INFINITE,
                   liveliness='automatic', liveliness_lease_duration=_INFINITE,
                   avoid_ros_namespace_conventions=False)
    return yaml.safe_dump([profile], sort_keys=False)


def qos_name(metadata: dict) -> str:
    """Return 'sensor', 'reliable' or 'latched' for a channel's offered_qos_profiles."""
    try:
        profile = (yaml.safe_load(metadata.get('offered_qos_profiles', '')) or [{}])[0]
    except yaml.YAMLError:
        return 'reliable'
    if str(profile.get('durability')) in ('transient_local', '1'):
        return 'latched'
    if str(profile.get('reliability')) in ('best_effort', '2'):
        return 'sensor'
    return 'reliable'


#: Chunk compressions by name (rosbag2 records uncompressed by default).
COMPRESSIONS = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}


class _ValidTailFile:
    """The file under mcap's Writer: committed bytes, then a Data End + Footer + magic.

    The Writer writes to an in-memory tail; `commit()` writes that tail at its offset
    followed by an empty-summary footer (one `pwrite`), so between commits the file on disk
    is always a complete MCAP. The next commit overwrites the footer.
    """

    def __init__(self, path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._offset = 0
        self._pending: list = []
        builder = RecordBuilder()
        DataEnd(0).write(builder)
        Footer(0, 0, 0).write(builder)
        self._footer = bytes(builder.end()) + _MAGIC
        self._size = 0   # bytes pending

    @property
    def closed(self) -> bool:
        return self._fd < 0

    def write(self, data) -> int:
        self._pending.append(data)
        self._size += len(data)
        return len(data)

    def tell(self) -> int:
        return self._offset + self._size

    def flush(self) -> None:
        """Nothing: the bytes reach the file in commit()."""

    def commit(self, final: bool = False) -> None:
        """Write the pending bytes (then the footer, unless the Writer wrote its own)."""
        if not self._pending and not final:
            return
        if len(self._pending) > 256:   # pwritev takes at most IOV_MAX (1024) buffers
            self._pending = [b''.join(self._pending)]
        buffers = self._pending + ([] if final else [self._footer])
        end = self._offset + sum(len(b) for b in buffers)
        written = os.pwritev(self._fd, buffers, self._offset)   # one call, no copy
        if written != end - self._offset:
            raise OSError(f'short write to the bag: {written} of {end - self._offset} bytes')
        os.ftruncate(self._fd, end)
        self._offset += self._size
        self._pending, self._size = [], 0

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class BagWriter:
    """Write ROS 2 messages to an MCAP bag; use as a context manager.

    The file is a complete MCAP after every chunk (see the module docstring); `flush()` ends
    the chunk in progress early (the recorder calls it periodically), `close()` adds the
    summary section (indexes and statistics).
    """

    def __init__(self, path, chunk_size: int = 1024 * 1024, compression: str = 'zstd'):
        """Open `path` for writing: chunks of `chunk_size` bytes, 'zstd', 'lz4' or 'none'."""
        self.path = pathlib.Path(path)
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {sorted(COMPRESSIONS)}, '
                             f'got {compression!r}')
        self._file = _ValidTailFile(self.path)
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=COMPRESSIONS[compression])
        self._writer.start(profile='ros2', library='obb_fabric')
        self._writer.add_metadata('rosbag2', {'ROS_DISTRO': ROS_DISTRO})
        self._file.commit()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence = 0

    def add_topic(self, topic: str, msg_type: str, qos: str = 'reliable') -> int:
        """Register `topic` of type 'pkg/msg/Type' with a QoS name; return its channel id."""
        if topic in self._channels:
            return self._channels[topic]
        if msg_type not in self._schemas:
            self._schemas[msg_type] = self._writer.register_schema(
                name=msg_type, encoding='ros2msg', data=schema_text(msg_type).encode())
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[msg_type],
            metadata={'offered_qos_profiles': qos_metadata(qos)})
        return self._channels[topic]

    def write(self, topic: str, msg, stamp_ns: int, qos: str = 'reliable') -> None:
        """Append `msg` on `topic` at `stamp_ns` [ns since epoch]."""
        channel = self._channels.get(topic) or self.add_topic(topic, type_name(msg), qos)
        self.write_serialized(channel, serialize_message(msg), stamp_ns)

    def write_serialized(self, channel: int, data: bytes, stamp_ns: int) -> None:
        """Append already serialized CDR `data` on a registered channel."""
        self._sequence += 1
        self._writer.add_message(channel_id=channel, log_time=int(stamp_ns), data=data,
                                 publish_time=int(stamp_ns), sequence=self._sequence)
        # Channel and schema records go out at once; a finished chunk makes a new tail.
        if self._file._pending:
            self._file.commit()

    @property
    def messages_written(self) -> int:
        """Messages handed to the writer so far."""
        return self._sequence

    def flush(self) -> None:
        """Write the chunk in progress now; the file stays a complete MCAP."""
        if not self._file.closed:
            self._writer.flush()
            self._file.commit()

    def close(self) -> None:
        """Finish the file (summary and footer) and close it."""
        if self._file.closed:
            return
        self._writer.finish()
        self._file.commit(final=True)
        self._file.close()

    def __enter__(self):
        """Return self."""
        return self

    def __exit__(self, *exc):
        """Close the bag."""
        self.close()


class _PositionedFile:
    """A read-only file that remembers how far the reader has consumed it."""

    def __init__(self, f):
        self._f = f
        self.position = 0

    def read(self, n=-1):
        data = self._f.read(n)
        self.position += len(data)
        return data


_warned: set = set()


class BagReader:
    """Read the messages of an MCAP bag in file order; tolerant of truncation and damage.

    A bag that ends early or holds a damaged record is read up to its last valid record;
    `damage` then describes what was lost (also logged once as a warning), unless `strict`,
    which raises BagError instead.
    """

    def __init__(self, path, strict: bool = False):
        """Open `path`; raises BagError if it is missing or not an MCAP file."""
        self.path = pathlib.Path(path)
        self.strict = strict
        self.damage: str | None = None
        if not self.path.is_file():
            raise BagError(f'{self.path}: no such bag')
        with open(self.path, 'rb') as f:
            if f.read(8) != _MAGIC:
                raise BagError(f'{self.path}: not an MCAP file (bad magic)')
            f.seek(-8, os.SEEK_END)
            complete = f.read(8) == _MAGIC
        if not complete:
            # Cut short (a killed or copied recording): find and report the loss now, even
            # for a caller that reads only the first messages.
            for _ in self._records():
                pass

    def _records(self, topics=None):
        """Yield (schema, channel, message) in file order, up to the last valid record."""
        wanted = None if topics is None else set(topics)
        schemas, channels = {}, {}
        count, good = 0, 0
        size = self.path.stat().st_size
        with open(self.path, 'rb') as raw:
            f = _PositionedFile(raw)
            try:
                for record in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
                    inner = breakup_chunk(record, validate_crc=True) \
                        if isinstance(record, Chunk) else [record]
                    good = f.position
                    for item in inner:
                        if isinstance(item, Schema):
                            schemas[item.id] = item
                        elif isinstance(item, Channel):
                            channels[item.id] = item
                        elif isinstance(item, Message):
                            channel = channels.get(item.channel_id)
                            if channel is None:
                                raise BagError(f'message on unknown channel {item.channel_id}')
                            count += 1
                            if wanted is None or channel.topic in wanted:
                                yield schemas.get(channel.schema_id), channel, item
                    if isinstance(record, Footer):
                        break
            except Exception as error:  # noqa: BLE001 (any decoder failure: damage from here)
                self._damaged(count, good, size, error)

    def _damaged(self, count: int, good: int, size: int, error: Exception) -> None:
        lost = size - good
        reason = f'{type(error).__name__}: {error}' if str(error) else type(error).__name__
        self.damage = (f'{self.path}: damaged or truncated: {lost} of {size} bytes '
                       f'({100.0 * lost / max(size, 1):.1f} %) after byte {good} unreadable, '
                       f'read {count} messages before them ({reason})')
        if self.strict:
            raise BagError(self.damage)
        key = (str(self.path), good, size)
        if key not in _warned:
            _warned.add(key)
            _log.warning('warning: %s', self.damage)

    def channels(self) -> dict[str, dict]:
        """Return {topic: {'type': 'pkg/msg/Type', 'qos': 'sensor'|'reliable'|'latched'}}.

        From the summary section when the file has one, else by scanning the file.
        """
        summary = None
        with open(self.path, 'rb') as f:
            try:
                summary = SeekingReader(f).get_summary()
            except Exception:  # noqa: BLE001 (truncated: no footer or summary; scan instead)
                summary = None
        if summary is not None and summary.channels:
            pairs = [(summary.schemas.get(c.schema_id), c) for c in summary.channels.values()]
        else:
            pairs = [(schema, channel) for schema, channel, _ in self._records()]
        found = {}
        for schema, channel in pairs:
            found.setdefault(channel.topic, {'type': schema.name if schema else '',
                                             'qos': qos_name(channel.metadata)})
        return found

    def topics(self) -> dict[str, str]:
        """Return {topic: 'pkg/msg/Type'} of every channel."""
        return {topic: info['type'] for topic, info in self.channels().items()}

    def raw_messages(self, topics=None):
        """Yield (topic, type_name, cdr_bytes, log_time_ns) without deserializing."""
        for schema, channel, message in self._records(topics):
            yield channel.topic, schema.name if schema else '', message.data, message.log_time

    def messages(self, topics=None):
        """Yield (topic, msg, log_time_ns) up to the last readable message.

        Raises UnknownTypeError for a type outside INTERFACE_PACKAGES, BagError for a message
        that does not deserialize as its type.
        """
        classes = {}
        for topic, name, data, log_time in self.raw_messages(topics):
            if name not in classes:
                classes[name] = message_class(name)
            try:
                msg = deserialize_message(data, classes[name])
            except Exception as error:  # noqa: BLE001 (the CDR does not match the schema)
                raise BagError(f'{self.path}: a {name} message on {topic} does not '
                               f'deserialize ({type(error).__name__}: {error})') from None
            yield topic, msg, log_time
