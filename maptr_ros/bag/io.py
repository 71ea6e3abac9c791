"""Reading and writing rosbag2 MCAP bags.

:class:`BagWriter` writes real rosbag2 bags (a folder with ``metadata.yaml`` and one ``.mcap``
file, rosbags writer, format version 9) that ``ros2 bag play`` replays; ``/tf_static`` is
offered transient-local like ``ros2 bag record`` does.

:class:`BagReader` reads a rosbag2 folder (MCAP or sqlite3 storage), a folder of ``.mcap`` files
without ``metadata.yaml`` (an interrupted recording), a single ``.mcap`` file (including files
written with the ``mcap`` + ``mcap-ros2-support`` writer) or a ROS 1 ``.bag`` file. Payloads stay
CDR bytes until :meth:`BagMessage.decode` is called. Other converters' messages become the ROS 2
messages the node consumes as they are read: Foxglove protobuf (:mod:`maptr_ros.bag.foxglove`) and
ROS 1 (``ros1msg`` MCAP channels and ``.bag`` files, :mod:`maptr_ros.bag.ros1`); their other
topics (point clouds, annotations, ...) are listed in :attr:`BagReader.skipped` and not read. A
truncated or corrupt file is reported in
:attr:`BagReader.problems` (and raised as :class:`BagError` with ``strict=True``), naming the
file; every message before the damage is still returned.
"""

from __future__ import annotations

import heapq
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer

from . import foxglove, ros1
from .typestore import register_msgdef, typestore

_ZERO = QosTime(0, 0)
_INFINITE = QosTime(9223372036, 854775807)


def _qos(durability: QosDurability, depth: int) -> Qos:
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.RELIABLE,
        durability,
        _INFINITE,
        _INFINITE,
        QosLiveliness.AUTOMATIC,
        _INFINITE,
        False,
    )


LATCHED_QOS = _qos(QosDurability.TRANSIENT_LOCAL, 1)
DEFAULT_QOS = _qos(QosDurability.VOLATILE, 10)
LATCHED_TOPICS = ("/tf_static",)


class BagError(RuntimeError):
    """A bag that cannot be read (fully); the message names the file and the problem."""


# ---------------------------------------------------------------------------------- writing
class BagWriter:
    """rosbag2 MCAP writer; connections are created on the first message of a topic.

    Args:
        path: bag folder to create (must not exist).
        custom_data: ``metadata.yaml`` ``custom_data`` entries (strings).
    """

    def __init__(self, path: str | Path, custom_data: dict | None = None):
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: exists already; give a new bag folder")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(str(key), str(value))
        self._connections: dict[tuple[str, str], object] = {}
        self.counts: dict[str, int] = {}

    def _connection(self, topic: str, msgtype: str):
        conn = self._connections.get((topic, msgtype))
        if conn is None:
            qos = LATCHED_QOS if topic in LATCHED_TOPICS else DEFAULT_QOS
            conn = self._writer.add_connection(
                topic, msgtype, typestore=typestore(), offered_qos_profiles=[qos]
            )
            self._connections[(topic, msgtype)] = conn
        return conn

    def write(self, topic: str, msgtype: str, log_time_ns: int, msg) -> None:
        """Serialise a rosbags message object and write it at ``log_time_ns``."""
        self.write_raw(topic, msgtype, log_time_ns, typestore().serialize_cdr(msg, msgtype))

    def write_raw(self, topic: str, msgtype: str, log_time_ns: int, data: bytes) -> None:
        """Write an already serialised (CDR) payload."""
        self._writer.write(self._connection(topic, msgtype), int(log_time_ns), data)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def set_custom_data(self, items: dict) -> None:
        """Add or replace ``metadata.yaml`` ``custom_data`` entries (strings) before :meth:`close`."""
        for key, value in items.items():
            self._writer.set_custom_data(str(key), str(value))

    def close(self) -> None:
        """Finish the MCAP file and write ``metadata.yaml``."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------------- reading
@dataclass(frozen=True)
class BagMessage:
    """One recorded message: ``data`` is the CDR payload, ``log_time`` the record time (ns)."""

    topic: str
    msgtype: str
    log_time: int
    data: bytes

    def decode(self):
        """The message as a rosbags object (attribute access like a ROS message)."""
        return typestore().deserialize_cdr(self.data, self.msgtype)


def _normalise_type(name: str) -> str:
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _wanted(m: BagMessage, topics, start, stop) -> bool:
    return (
        (topics is None or m.topic in topics)
        and (start is None or m.log_time >= start)
        and (stop is None or m.log_time < stop)
    )


class _McapFile:
    """One ``.mcap`` file: indexed reading when its summary is intact, a linear scan otherwise."""

    def __init__(self, path: Path, problems: list, strict: bool):
        from mcap.reader import SeekingReader

        self.path, self.problems, self.strict = path, problems, strict
        self.topics: dict[str, str] = {}
        self.skipped: dict[str, str] = {}  # topic -> why it is not read
        # channel id -> (ROS 2 type, payload converter or None); a skipped channel is absent
        self._channels: dict[int, tuple] = {}
        self._scanned: list[BagMessage] | None = None
        self._counts: dict = {}
        self.time_range: tuple[int, int] | None = None  # first and last log time (ns)
        reason = None
        if path.stat().st_size == 0:
            raise BagError(f"{path}: empty file (0 bytes), not an MCAP bag")
        try:
            with path.open("rb") as f:
                reader = SeekingReader(f)
                summary = reader.get_summary()
        except Exception as exc:
            with path.open("rb") as f:
                magic = f.read(5)
            if magic != b"\x89MCAP":
                raise BagError(f"{path}: not an MCAP file nor a ROS 1 bag ({exc})") from exc
            summary, reason = None, f"{type(exc).__name__}: {exc}"
        if summary is None or not summary.chunk_indexes:
            self._scan(reason)
            return
        for cid, channel in summary.channels.items():
            self._register(cid, channel, summary.schemas.get(channel.schema_id))
        if summary.statistics is not None:
            st = summary.statistics
            if st.message_count:
                self.time_range = (st.message_start_time, st.message_end_time)
            for cid, n in summary.statistics.channel_message_counts.items():
                topic = summary.channels[cid].topic if cid in summary.channels else None
                self._counts[topic] = self._counts.get(topic, 0) + n

    def _problem(self, text: str, messages=None) -> None:
        _report(self.problems, self.strict, text, messages)

    def _register(self, cid: int, channel, schema) -> None:
        """What channel ``cid`` is read as: ROS 2 CDR as it is, Foxglove protobuf and ROS 1
        converted; anything else is skipped (:attr:`skipped` says why)."""
        if schema is None:
            got = f"no schema (message encoding '{channel.message_encoding}')"
        elif schema.encoding == "protobuf":
            got = foxglove.converter(schema, channel.message_encoding)
        elif schema.encoding == "ros1msg":
            got = ros1.converter(schema.name, schema.data.decode(errors="replace"))
        else:
            msgtype = _normalise_type(schema.name)
            if schema.encoding == "ros2msg":
                register_msgdef(typestore(), msgtype, schema.data.decode())
            known = msgtype in typestore().fielddefs
            got = (
                (msgtype, None)
                if known
                else f"unsupported schema encoding '{schema.encoding}' for unknown type {schema.name}"
            )
        if isinstance(got, str):
            self.skipped.setdefault(channel.topic, got)
            return
        self._channels[cid] = got
        self.topics.setdefault(channel.topic, got[0])

    def _scan(self, reason: str | None, indexed: bool = False) -> None:
        """Read records in file order until the damage; keep everything before it.

        Used for files without an index (interrupted recordings, truncated or corrupt files,
        writers that write no summary)."""
        from .salvage import Damage, scan_file

        try:
            schemas, channels, raw, damage = scan_file(self.path)
        except Damage as exc:
            raise BagError(f"{self.path}: {exc}") from exc
        for cid, c in channels.items():
            self._register(cid, c, schemas.get(c.schema_id))
        messages = [self._message(cid, channels[cid].topic, t, data) for cid, t, data in raw]
        messages = sorted((m for m in messages if m is not None), key=lambda m: m.log_time)
        if damage is None and indexed:
            damage = reason
        if damage is not None:
            index = "" if indexed or not reason else "no index at the end; "
            self._problem(
                f"{self.path}: truncated or corrupt ({index}{damage}); kept the "
                f"{len(messages)} messages before the damage",
                messages,
            )
        self._scanned = messages
        if messages:
            self.time_range = (messages[0].log_time, messages[-1].log_time)

    def _message(self, cid: int, topic: str, log_time: int, data) -> BagMessage | None:
        """The record as a ROS 2 message (None: a skipped channel, or a payload that does not
        convert: reported in :attr:`problems`)."""
        if cid not in self._channels:
            return None
        msgtype, convert = self._channels[cid]
        if convert is None:
            return BagMessage(topic, msgtype, log_time, bytes(data))
        return _converted(self._problem, self.path, topic, msgtype, log_time, convert, data)

    def messages(self, topics: set | None, start: int | None, stop: int | None) -> Iterator[BagMessage]:
        if self._scanned is not None:
            yield from (m for m in self._scanned if _wanted(m, topics, start, stop))
            return
        from mcap.reader import SeekingReader

        count = yielded = 0
        with self.path.open("rb") as f:
            it = SeekingReader(f).iter_messages(
                topics=sorted(topics) if topics is not None else None,
                starting_at=start,
                ending_before=stop,
                log_time_order=True,
            )
            while True:
                try:
                    _, channel, record = next(it)
                except StopIteration:
                    break
                except Exception as exc:
                    self._scan(f"{type(exc).__name__}: {exc}", indexed=True)
                    yield from [m for m in self._scanned if _wanted(m, topics, start, stop)][yielded:]
                    return
                count += 1
                m = self._message(record.channel_id, channel.topic, record.log_time, record.data)
                if m is not None:
                    yielded += 1
                    yield m
        if start is None and stop is None and self._counts:
            expected = sum(n for t, n in self._counts.items() if topics is None or t in topics)
            if count < expected:
                self._problem(
                    f"{self.path}: corrupt (the index lists {expected} messages, "
                    f"{count} were readable); kept those"
                )


def _report(problems: list, strict: bool, text: str, messages=None) -> None:
    """Record a problem of a file (warning once on stderr), or raise it as :class:`BagError`
    (carrying the ``messages`` read before the damage) when ``strict``."""
    if strict:
        err = BagError(text)
        err.messages = messages or []
        raise err
    if text not in problems:
        problems.append(text)
        print(f"WARNING: {text}", file=sys.stderr)


def _converted(problem, path, topic, msgtype, log_time, convert, data) -> BagMessage | None:
    """A foreign payload converted to the CDR of ``msgtype``; one that does not convert is
    reported through ``problem`` (once per topic) and skipped."""
    try:
        return BagMessage(topic, msgtype, log_time, convert(bytes(data)))
    except Exception as exc:  # protobuf / ROS 1 decoding of a damaged payload
        problem(f"{path}: {topic}: messages that do not decode ({type(exc).__name__}); skipped them")
        return None


class _Rosbag1Part:
    """A ROS 1 ``.bag`` file as a part of a :class:`BagReader`
    (:class:`~maptr_ros.bag.ros1.Rosbag1File`)."""

    def __init__(self, path: Path, problems: list, strict: bool):
        self.path, self.problems, self.strict = path, problems, strict
        self._file = ros1.Rosbag1File(path, BagError)
        self.topics, self.skipped, self.time_range = (
            self._file.topics,
            self._file.skipped,
            self._file.time_range,
        )

    def _problem(self, text: str) -> None:
        _report(self.problems, self.strict, text)

    def messages(self, topics, start, stop) -> Iterator[BagMessage]:
        for topic, msgtype, t, convert, data in self._file.records(topics, start, stop):
            m = _converted(self._problem, self.path, topic, msgtype, t, convert, data)
            if m is not None:
                yield m


class _RosbagsStorage:
    """A rosbag2 folder read through rosbags (sqlite3 storage)."""

    def __init__(self, path: Path):
        from rosbags.rosbag2 import Reader

        self.path = path
        try:
            self._reader = Reader(path)
            self._reader.open()
        except Exception as exc:  # rosbags' ReaderError and the sqlite3 errors
            raise BagError(f"{path}: unreadable sqlite3 bag ({type(exc).__name__}: {exc})") from exc
        self.topics = {c.topic: c.msgtype for c in self._reader.connections}
        for c in self._reader.connections:
            if c.msgdef.data and c.msgtype not in typestore().fielddefs:
                register_msgdef(typestore(), c.msgtype, c.msgdef.data)
        self.custom_data = dict(getattr(self._reader, "custom_data", {}) or {})

    def messages(self, topics, start, stop) -> Iterator[BagMessage]:
        conns = [c for c in self._reader.connections if topics is None or c.topic in topics]
        for conn, t, data in self._reader.messages(connections=conns, start=start, stop=stop):
            yield BagMessage(conn.topic, conn.msgtype, t, bytes(data))


class BagReader:
    """Read a bag: rosbag2 folder, folder of ``.mcap`` files, one ``.mcap`` file or a ROS 1 ``.bag``.

    Args:
        path: the bag.
        strict: raise :class:`BagError` on damage instead of recording it in :attr:`problems`.

    Attributes:
        topics: topic -> message type (``pkg/msg/Type``, ROS 2: what the messages are read as).
        skipped: topic -> why it is not read (a foreign type the node does not consume, an
            unknown schema); named in one warning line.
        custom_data: ``metadata.yaml`` custom data (empty when there is none).
        problems: what was wrong with the files (each text names its file).
    """

    def __init__(self, path: str | Path, strict: bool = False):
        self.path = Path(path)
        self.strict = strict
        self.problems: list[str] = []
        self.custom_data: dict[str, str] = {}
        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        self._parts = self._open_parts()
        self.topics: dict[str, str] = {}
        self.skipped: dict[str, str] = {}
        for part in self._parts:
            for topic, msgtype in part.topics.items():
                self.topics.setdefault(topic, msgtype)
            for topic, why in getattr(part, "skipped", {}).items():
                self.skipped.setdefault(topic, why)
        self.skipped = {t: why for t, why in self.skipped.items() if t not in self.topics}
        if self.skipped:
            print(f"WARNING: {self.path}: not read: {self.describe_skipped()}", file=sys.stderr)

    def describe_skipped(self) -> str:
        """``/topic (why), ...`` of the skipped topics."""
        return ", ".join(f"{t} ({w})" for t, w in sorted(self.skipped.items()))

    def _open_parts(self) -> list:
        if self.path.is_file():
            if self.path.stat().st_size and ros1.is_rosbag1(self.path):
                return [_Rosbag1Part(self.path, self.problems, self.strict)]
            return [_McapFile(self.path, self.problems, self.strict)]
        meta = self.path / "metadata.yaml"
        files: list[Path] = []
        if meta.is_file():
            import yaml

            try:
                info = yaml.safe_load(meta.read_text(errors="replace"))["rosbag2_bagfile_information"]
                if not isinstance(info, dict):
                    raise TypeError(f"rosbag2_bagfile_information is a {type(info).__name__}")
                custom = info.get("custom_data") or {}
                names = info.get("relative_file_paths") or []
                if not isinstance(custom, dict) or not isinstance(names, list):
                    raise TypeError("custom_data must be a mapping and relative_file_paths a list")
            except Exception as exc:
                why = " ".join(str(exc).split())  # one line (YAML errors span several)
                raise BagError(f"{meta}: unreadable rosbag2 metadata ({type(exc).__name__}: {why})") from exc
            self.custom_data = {str(k): str(v) for k, v in custom.items()}
            if info.get("storage_identifier") == "sqlite3":
                return [_RosbagsStorage(self.path)]
            files = [self.path / str(name) for name in names]
            if not files:
                raise BagError(f"{meta}: lists no bag files (relative_file_paths is empty)")
            missing = [str(f) for f in files if not f.is_file()]
            if missing:
                raise BagError(f"{meta}: lists files that do not exist: {missing}")
        else:
            files = sorted(self.path.glob("*.mcap"))
            if not files:
                raise BagError(f"{self.path}: neither metadata.yaml nor .mcap files in it")
        return [_McapFile(f, self.problems, self.strict) for f in files]

    def messages(
        self, topics: Iterable[str] | None = None, start: int | None = None, stop: int | None = None
    ) -> Iterator[BagMessage]:
        """Messages of ``topics`` (all when None) with ``start <= log_time < stop``, in time order."""
        wanted = set(topics) if topics is not None else None
        streams = [part.messages(wanted, start, stop) for part in self._parts]
        if len(streams) == 1:
            yield from streams[0]
        else:
            yield from heapq.merge(*streams, key=lambda m: m.log_time)

    def read(self, topics: Iterable[str] | None = None) -> list[BagMessage]:
        """All messages of ``topics`` as a list (time order)."""
        return list(self.messages(topics))

    def time_range(self) -> tuple[int, int] | None:
        """(first, last) log time in ns from the files' indexes (None when unknown)."""
        ranges = [getattr(p, "time_range", None) for p in self._parts]
        if not ranges or any(r is None for r in ranges):
            return None
        return min(r[0] for r in ranges), max(r[1] for r in ranges)
