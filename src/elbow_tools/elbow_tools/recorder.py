"""Record topics to MCAP (the rosbag2 MCAP layout) and read them back, in-process.

    recorder = McapRecorder(node, ['piston_lengths', 'duty_cycles'], 'run.mcap')
    ...                                  # spin the node as usual
    recorder.close()
    data = read_mcap('run.mcap')         # {'/piston_lengths': [(log_time_ns, msg), ...], ...}

The file follows the MCAP ``ros2`` profile, as rosbag2_storage_mcap writes it, so
``ros2 bag info/play`` and Foxglove read it:

* messages are the CDR bytes as received (``create_subscription(..., raw=True)``),
  log_time = reception time, publish_time = the publisher's source timestamp [ns];
* channels have message_encoding ``cdr`` and metadata ``offered_qos_profiles``
  (the publishers' QoS, rosbag2's YAML) and ``topic_type_hash``;
* schemas are named ``pkg/msg/Type`` with encoding ``ros2msg``: the type's ``.msg``
  text followed by each dependency, depth first, as a line of 80 ``=``, a line
  ``MSG: pkg/Type`` and that type's text (rosbag2's LocalMessageDefinitionSource).

The ``.msg`` files come from ``share/<pkg>/msg/<Type>.msg`` (the ROS wheels and
elbow_msgs install them). If one is missing, the definition is rebuilt from the
message class's field types (``SLOT_TYPES``): same fields and types, without
comments and constants (decoders do not need them).

A write error (disk full, a file system gone read-only) never escapes into the spin
thread: the recorder stops recording, keeps the first error as ``error`` (one line) and
``close`` ends the file as far as it can: cut back to the last chunk written whole, then
the data-end record, a summary of the schemas and channels, the footer and the magic, in
space reserved for them all along (64 KiB allocated ahead of the data; if even that is
gone, the footer alone), so ``mcap.reader.make_reader`` reads every
message of the chunks written before the failure. Chunks are ``chunk_size`` bytes before
compression (256 KiB: about half a second of the graph's topics), which is all a failure
can lose.

The helpers here (type import, QoS adaptation) are shared with ``elbow topic``.
"""

from __future__ import annotations

import errno
import functools
import importlib
import os
import re
import threading
import time
from typing import Iterable, Mapping

SEPARATOR = '=' * 80

_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
               'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}
# rosbag2's MSG_FIELD_TYPE_REGEX: the type at the start of each non-comment line.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')


# --------------------------------------------------------------------------------------
# message types
# --------------------------------------------------------------------------------------

def split_type(type_name: str) -> tuple[str, str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'msg', 'Type')."""
    parts = type_name.strip().split('/')
    if len(parts) == 2:
        parts.insert(1, 'msg')
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'not a message type name: {type_name!r} (expected pkg/msg/Type)')
    return parts[0], parts[1], parts[2]


def import_message_type(type_name: str):
    """The Python class of 'pkg/msg/Type' (what rosidl_runtime_py.utilities.get_message does)."""
    pkg, sub, name = split_type(type_name)
    try:
        module = importlib.import_module(f'{pkg}.{sub}')
        return getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise LookupError(f'message type {type_name} is not installed ({exc})') from None


def type_name_of(msg_class) -> str:
    """'pkg/msg/Type' of a message class."""
    module = msg_class.__module__.split('.')
    return f'{module[0]}/{module[1]}/{msg_class.__name__}'


def msg_file(pkg: str, sub: str, name: str) -> str | None:
    """The installed ``share/<pkg>/<sub>/<name>.msg`` of a message type, or None."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        path = os.path.join(get_package_share_directory(pkg), sub, name + '.msg')
    except PackageNotFoundError:
        return None
    return path if os.path.isfile(path) else None


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        t = match.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if '/' in t else f'{package}/{t}')
    return sorted(deps)


def installed_definition(type_name: str) -> str | None:
    """The text of the installed ``.msg`` file of one type, or None if it is not installed."""
    path = msg_file(*split_type(type_name))
    if path is None:
        return None
    with open(path, encoding='utf-8') as f:
        return f.read()


def _definition_text(type_name: str) -> tuple[str, bool]:
    """(.msg text of one type, True if read from the installed file)."""
    text = installed_definition(type_name)
    if text is not None:
        return text, True
    return definition_from_class(import_message_type(type_name)), False


def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` (see the module docstring)."""
    seen: set[str] = set()

    def expand(t: str, depth: int) -> str:
        if depth > 50:
            raise RecursionError(f'definition of {type_name} nests too deep')
        text, _ = _definition_text(t)
        pkg = split_type(t)[0]
        out = text
        for dep in _dependencies(text, pkg):
            key = '/'.join(split_type(dep))
            if key in seen:
                continue
            seen.add(key)
            out += f'\n{SEPARATOR}\nMSG: {dep}\n' + expand(dep, depth + 1)
        return out

    return expand(type_name, 0)


_IDL_TO_MSG = {'boolean': 'bool', 'octet': 'byte', 'float': 'float32', 'double': 'float64',
               'long double': 'float64', 'char': 'char', 'wchar': 'wchar'}


def _msg_type_of(slot) -> str:
    from rosidl_parser import definition as d
    if isinstance(slot, d.Array):
        return f'{_msg_type_of(slot.value_type)}[{slot.size}]'
    if isinstance(slot, d.BoundedSequence):
        return f'{_msg_type_of(slot.value_type)}[<={slot.maximum_size}]'
    if isinstance(slot, d.UnboundedSequence):
        return f'{_msg_type_of(slot.value_type)}[]'
    if isinstance(slot, d.BoundedString):
        return f'string<={slot.maximum_size}'
    if isinstance(slot, d.BoundedWString):
        return f'wstring<={slot.maximum_size}'
    if isinstance(slot, d.UnboundedString):
        return 'string'
    if isinstance(slot, d.UnboundedWString):
        return 'wstring'
    if isinstance(slot, d.NamespacedType):
        return f'{slot.namespaces[0]}/{slot.name}'
    if isinstance(slot, d.BasicType):
        return _IDL_TO_MSG.get(slot.typename, slot.typename)
    raise TypeError(f'unsupported field type {slot!r}')


def definition_from_class(msg_class) -> str:
    """A ``.msg`` text (fields only) rebuilt from a generated message class."""
    names = list(msg_class.get_fields_and_field_types())
    return ''.join(f'{_msg_type_of(slot)} {name}\n' for name, slot in zip(names, msg_class.SLOT_TYPES))


# --------------------------------------------------------------------------------------
# QoS
# --------------------------------------------------------------------------------------

def adapted_qos(publisher_infos, depth: int = 100):
    """A subscription QoS compatible with every publisher seen (what ros2 topic echo and
    rosbag2 do): reliable only if all are, transient-local only if all are. With no
    publisher known, best effort + volatile (compatible with any publisher)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    infos = list(publisher_infos)
    reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                  for i in infos)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _duration_yaml(duration, indent: str) -> str:
    ns = int(getattr(duration, 'nanoseconds', 0) or 0)
    sec, nsec = divmod(ns, 1_000_000_000)
    return f'{indent}  sec: {sec}\n{indent}  nsec: {nsec}\n'


def qos_profiles_yaml(publisher_infos) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML (enum values as integers, which every
    rosbag2 version reads)."""
    out = ''
    for info in publisher_infos:
        q = info.qos_profile
        out += (f'- history: {int(q.history)}\n  depth: {int(q.depth)}\n'
                f'  reliability: {int(q.reliability)}\n  durability: {int(q.durability)}\n'
                f'  deadline:\n{_duration_yaml(q.deadline, "  ")}'
                f'  lifespan:\n{_duration_yaml(q.lifespan, "  ")}'
                f'  liveliness: {int(q.liveliness)}\n'
                f'  liveliness_lease_duration:\n{_duration_yaml(q.liveliness_lease_duration, "  ")}'
                f'  avoid_ros_namespace_conventions: '
                f'{"true" if q.avoid_ros_namespace_conventions else "false"}\n')
    return out.rstrip('\n') if out else '[]'


# --------------------------------------------------------------------------------------
# recorder
# --------------------------------------------------------------------------------------

class _McapFile:
    """The MCAP file as the mcap writer sees it: every write goes to the OS whole (or
    raises), and ``good_end`` is where the last whole write ended. Before each write the
    space for it and ``reserve`` bytes more is allocated (a write that would eat into the
    reserve fails first), so after a failure there is room to end the file."""

    def __init__(self, path: str, reserve: int = 64 * 1024):
        self._f = open(path, 'wb', buffering=0)
        self.good_end = 0
        self.reserve = reserve

    def write(self, data) -> int:
        if self.reserve:
            try:
                os.posix_fallocate(self._f.fileno(), self.good_end, len(data) + self.reserve)
            except OSError as exc:
                if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                    raise
                self.reserve = 0  # a file system without it: no reserve
        view = memoryview(data)
        while view:
            view = view[self._f.write(view):]  # a short write: the next one raises (ENOSPC)
        self.good_end += len(data)
        return len(data)

    def tell(self) -> int:
        return self.good_end

    def flush(self) -> None:
        pass

    def cut_back(self, end: int) -> None:
        """Drop everything after ``end`` (what a failed write left, and the reserve: the
        space to end the file in)."""
        self.reserve = 0
        os.ftruncate(self._f.fileno(), end)
        self._f.seek(end)
        self.good_end = end

    def close(self) -> None:
        try:
            os.ftruncate(self._f.fileno(), self.good_end)  # the reserve is not part of the file
        finally:
            self._f.close()


def _closing_records(schemas, channels, data_end: int) -> bytes:
    """DataEnd, a summary section (``schemas``, ``channels``: mcap records), the footer and
    the magic, for a data section whose records end at ``data_end``."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import DataEnd, Footer
    from mcap.writer import MCAP0_MAGIC
    head = RecordBuilder()
    DataEnd(data_section_crc=0).write(head)
    head_bytes = head.end()
    summary = RecordBuilder()
    for record in (*schemas, *channels):
        record.write(summary)
    summary_bytes = summary.end()
    start = data_end + len(head_bytes) if summary_bytes else 0
    footer = RecordBuilder()
    Footer(summary_start=start, summary_offset_start=0, summary_crc=0).write(footer)
    return head_bytes + summary_bytes + footer.end() + MCAP0_MAGIC


class McapRecorder:
    """Record topics of ``node``'s graph to an MCAP file while ``node`` is spun.

    ``topics``: topic names (relative names are resolved against the node), a mapping
    name -> expected type ('pkg/msg/Type'), or None for every topic that appears.
    A topic is subscribed as soon as one of its publishers is discovered (checked every
    ``poll_period`` s on the node's timer), with a QoS adapted to the publishers, so
    the recorder can be created before the graph is up. Thread-safe: callbacks may run
    on a multi-threaded executor.
    """

    def __init__(self, node, topics: Iterable[str] | Mapping[str, str] | None, path: str | os.PathLike,
                 *, poll_period: float = 0.2, depth: int = 1000, compression: str = 'zstd',
                 chunk_size: int = 256 * 1024):
        from mcap.writer import CompressionType, Writer
        self.node = node
        self.path = os.fspath(path)
        self.record_all = topics is None
        expected = dict(topics) if isinstance(topics, Mapping) else {t: None for t in (topics or ())}
        self._expected = {node.resolve_topic_name(t): ty for t, ty in expected.items()}
        self._depth = depth
        self._lock = threading.Lock()
        self._closed = False
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._subscriptions = {}
        self._sequence: dict[str, int] = {}
        self.message_counts: dict[str, int] = {t: 0 for t in self._expected}
        self.kept_counts: dict[str, int] = {t: 0 for t in self._expected}  # in whole chunks
        self.definition_sources: dict[str, str] = {}  # type -> 'msg file' | 'message class'
        self.error: str | None = None  # the first write error, one line; recording stopped
        self.closed_cleanly = False  # close() wrote the file's summary and footer
        self._records = {'schemas': [], 'channels': []}  # to close a file after a failure
        compression_type = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                            'none': CompressionType.NONE}[compression]
        self._file = _McapFile(self.path)
        try:
            self._writer = Writer(self._file, compression=compression_type, chunk_size=chunk_size)
            self._writer.start(profile='ros2', library='elbow_tools.recorder')
        except OSError:
            self._file.close()
            raise
        self._timer = node.create_timer(poll_period, self.poll)
        self.poll()

    @property
    def topics(self) -> list[str]:
        """Topics subscribed so far."""
        return sorted(self._subscriptions)

    @property
    def pending(self) -> list[str]:
        """Requested topics without a publisher yet (not recorded yet)."""
        return sorted(set(self._expected) - set(self._subscriptions))

    @property
    def failed(self) -> bool:
        return self.error is not None

    def _fail(self, exc: Exception) -> None:
        """The first write error stops the recording (called with the lock held)."""
        if self.error is None:
            what = exc.strerror if isinstance(exc, OSError) and exc.strerror else f'{type(exc).__name__}: {exc}'
            self.error = f'cannot write {self.path}: {what}'

    def _write(self, action, *args, **kwargs):
        """One call into the mcap writer (with the lock held); False if it failed. Every
        message of a chunk written whole counts as kept."""
        before = self._file.good_end
        try:
            result = action(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 -- no write error may reach the spin thread
            if self._file.good_end != before:  # the chunk itself went out, its index did not
                self.kept_counts = dict(self.message_counts)
            self._fail(exc)
            return False, None
        if self._file.good_end != before:
            self.kept_counts = dict(self.message_counts)
        return True, result

    def poll(self):
        """Subscribe to requested topics whose publishers have appeared."""
        if self._closed or self.error is not None:
            return
        if self.record_all:
            candidates = [name for name, _ in self.node.get_topic_names_and_types()]
        else:
            candidates = self.pending
        for topic in candidates:
            if topic not in self._subscriptions:
                self._try_subscribe(topic)
        if not self.record_all and not self.pending:
            self._timer.cancel()

    def _try_subscribe(self, topic: str):
        infos = [i for i in self.node.get_publishers_info_by_topic(topic)
                 if (i.node_name, i.node_namespace) != (self.node.get_name(), self.node.get_namespace())]
        if not infos:
            return
        types = sorted({i.topic_type for i in infos})
        wanted = self._expected.get(topic)
        if wanted is not None:
            wanted = '/'.join(split_type(wanted))
        if len(types) > 1 or (wanted is not None and types[0] != wanted):
            self.node.get_logger().warning(
                f'not recording {topic}: publishers offer {", ".join(types)}'
                + (f', expected {wanted}' if wanted else ''), throttle_duration_sec=5.0)
            return
        type_name = types[0]
        msg_class = import_message_type(type_name)
        from mcap.records import Channel, Schema

        from elbow_common.dds import WithInfo
        with self._lock:
            if self._closed or self.error is not None:
                return
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                _, from_file = _definition_text(type_name)
                self.definition_sources[type_name] = 'msg file' if from_file else 'message class'
                data = message_definition(type_name).encode('utf-8')
                ok, schema_id = self._write(self._writer.register_schema, name=type_name,
                                            encoding='ros2msg', data=data)
                if not ok:
                    return
                self._schemas[type_name] = schema_id
                self._records['schemas'].append(Schema(id=schema_id, data=data, encoding='ros2msg',
                                                       name=type_name))
            metadata = {'offered_qos_profiles': qos_profiles_yaml(infos)}
            if getattr(infos[0], 'topic_type_hash', None) is not None:
                metadata['topic_type_hash'] = str(infos[0].topic_type_hash)
            ok, channel_id = self._write(self._writer.register_channel, topic=topic,
                                         message_encoding='cdr', schema_id=schema_id,
                                         metadata=metadata)
            if not ok:
                return
            self._channels[topic] = channel_id
            self._records['channels'].append(Channel(id=channel_id, topic=topic,
                                                     message_encoding='cdr', metadata=metadata,
                                                     schema_id=schema_id))
            self._sequence[topic] = 0
            self.message_counts.setdefault(topic, 0)
            self.kept_counts.setdefault(topic, 0)
        self._subscriptions[topic] = self.node.create_subscription(
            msg_class, topic, WithInfo(functools.partial(self._on_message, topic)),
            adapted_qos(infos, self._depth), raw=True)

    def _on_message(self, topic: str, data: bytes, info):
        received = info.get('received_timestamp') or time.time_ns()
        sent = info.get('source_timestamp') or received
        with self._lock:
            if self._closed or self.error is not None:
                return
            self._sequence[topic] += 1
            self.message_counts[topic] += 1
            self._write(self._writer.add_message, channel_id=self._channels[topic],
                        log_time=received, data=bytes(data), publish_time=sent,
                        sequence=self._sequence[topic])

    def close(self):
        """Stop recording and finish the file (idempotent). After a write error the file
        is closed as far as possible (see the module docstring); ``error`` says what
        happened, ``kept_counts`` what the file holds."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._timer.cancel()
        self.node.destroy_timer(self._timer)
        for sub in self._subscriptions.values():
            self.node.destroy_subscription(sub)
        with self._lock:
            data_end = None
            if self.error is None:
                ok, _ = self._write(self._writer.flush)  # the last chunk: the data is complete
                if ok:
                    data_end = self._file.good_end
                    self.closed_cleanly, _ = self._write(self._writer.finish)
            if self.error is not None:
                self._close_after_failure(self._file.good_end if data_end is None else data_end)
            self._file.close()

    def _close_after_failure(self, data_end: int) -> None:
        """Cut the file back to ``data_end`` (its last whole chunk) and end it there: with
        the summary of schemas and channels if that fits, else with the footer alone."""
        for schemas, channels in ((self._records['schemas'], self._records['channels']), ((), ())):
            try:
                self._file.cut_back(data_end)
                self._file.write(_closing_records(schemas, channels, data_end))
                return
            except OSError:
                continue
        try:
            self._file.cut_back(data_end)
        except OSError:
            pass
        self.error += ' (and the file could not be ended: no reader will open it)'

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_mcap(path: str | os.PathLike, topics: Iterable[str] | None = None) -> dict[str, list]:
    """{topic: [(log_time_ns, message), ...]} in log-time order, deserialised with
    rclpy.serialization.deserialize_message using the class named by each schema."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    if topics is not None:
        topics = [t if t.startswith('/') else '/' + t for t in topics]
    classes: dict[str, type] = {}
    out: dict[str, list] = {}
    with open(path, 'rb') as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is not None:
            for channel in summary.channels.values():
                if topics is None or channel.topic in topics:
                    out.setdefault(channel.topic, [])
        for schema, channel, message in reader.iter_messages(topics=topics):
            cls = classes.get(schema.name)
            if cls is None:
                cls = classes[schema.name] = import_message_type(schema.name)
            out.setdefault(channel.topic, []).append(
                (message.log_time, deserialize_message(message.data, cls)))
    return out
