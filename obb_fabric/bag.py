"""MCAP bags that `ros2 bag play` and independent readers (e.g. `rosbags`) accept.

Profile `ros2`, channel encoding `cdr`, schemas `ros2msg` made from the installed .msg files
(the type's text, then each dependency after a line of 80 '=' and `MSG: pkg/msg/Type`), and
`offered_qos_profiles` channel metadata, so a transient-local topic replays as one.
log_time = publish_time = the message's stamp [ns since epoch].
"""

import importlib
import os
import pathlib
import re
import sys

import yaml
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.writer import CompressionType, Writer
from rclpy.serialization import deserialize_message, serialize_message

_PRIMITIVES = {
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'}
_SEPARATOR = '=' * 80
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
# rosbag2 (Iron and later) writes the policies as strings; Jazzy reads this form.
_QOS_POLICIES = {
    'sensor': {'history': 'keep_last', 'depth': 5, 'reliability': 'best_effort',
               'durability': 'volatile'},
    'reliable': {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
                 'durability': 'volatile'},
    'latched': {'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
                'durability': 'transient_local'},
}


class BagError(RuntimeError):
    """A bag that cannot be read (to the end); the message says what and where."""


def type_name(msg_or_class) -> str:
    """Return 'pkg/msg/Type' for a message instance or class."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    package = cls.__module__.split('.')[0]
    return f'{package}/msg/{cls.__name__}'


def message_class(name: str):
    """Return the message class for 'pkg/msg/Type' (or 'pkg/Type')."""
    package, *_, cls = name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), cls)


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


class BagWriter:
    """Write ROS 2 messages to an MCAP bag; use as a context manager."""

    def __init__(self, path, chunk_size: int = 1024 * 1024):
        """Open `path` for writing (zstd-compressed chunks of `chunk_size` bytes)."""
        self.path = pathlib.Path(path)
        self._file = open(self.path, 'wb')  # noqa: SIM115 (closed in close())
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile='ros2', library='obb_fabric')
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

    def close(self) -> None:
        """Finish the file (summary and footer) and close it."""
        if self._file.closed:
            return
        self._writer.finish()
        self._file.close()

    def __enter__(self):
        """Return self."""
        return self

    def __exit__(self, *exc):
        """Close the bag."""
        self.close()


class BagReader:
    """Read the messages of an MCAP bag in file order; tolerant of truncation."""

    def __init__(self, path):
        """Open `path`; raises BagError if it is missing or not an MCAP file."""
        self.path = pathlib.Path(path)
        if not self.path.is_file():
            raise BagError(f'{self.path}: no such bag')
        with open(self.path, 'rb') as f:
            if f.read(8) != b'\x89MCAP0\r\n':
                raise BagError(f'{self.path}: not an MCAP file (bad magic)')

    def _records(self, topics=None, raw=False):
        count = 0
        with open(self.path, 'rb') as f:
            reader = NonSeekingReader(f, validate_crcs=True)
            try:
                for schema, channel, message in reader.iter_messages(topics=topics,
                                                                     log_time_order=False):
                    count += 1
                    yield schema, channel, message
            except Exception as error:  # noqa: BLE001 (any decoder failure = unreadable bag)
                raise BagError(f'{self.path}: unreadable after {count} messages '
                               f'({type(error).__name__}: {error})') from error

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
        if summary is not None:
            pairs = [(summary.schemas[c.schema_id], c) for c in summary.channels.values()]
        else:
            pairs = []
            try:
                for schema, channel, _ in self._records():
                    pairs.append((schema, channel))
            except BagError:
                pass  # the channels seen before the damage; messages() reports the error
        found = {}
        for schema, channel in pairs:
            found.setdefault(channel.topic, {'type': schema.name,
                                             'qos': qos_name(channel.metadata)})
        return found

    def topics(self) -> dict[str, str]:
        """Return {topic: 'pkg/msg/Type'} of every channel."""
        return {topic: info['type'] for topic, info in self.channels().items()}

    def raw_messages(self, topics=None):
        """Yield (topic, type_name, cdr_bytes, log_time_ns) without deserializing."""
        for schema, channel, message in self._records(topics):
            yield channel.topic, schema.name, message.data, message.log_time

    def messages(self, topics=None):
        """Yield (topic, msg, log_time_ns); raises BagError after the last readable one."""
        classes = {}
        for topic, name, data, log_time in self.raw_messages(topics):
            if name not in classes:
                classes[name] = message_class(name)
            yield topic, deserialize_message(data, classes[name]), log_time
