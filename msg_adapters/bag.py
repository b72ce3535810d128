"""rosbag2 bags of a run: writing helpers and all of the reading.

Everything in the project that touches a bag goes through this module; it is,
with the other ``msg_adapters``, the only code that knows message layouts.

Writing
    :class:`BagWriter` stores serialized CDR messages as received (the
    recorder node uses it), with topic types and offered QoS profiles in the
    metadata, and can :meth:`BagWriter.flush` so that a crash loses at most
    what arrived since the last flush. :func:`write_run_bag` writes a whole
    run from arrays, without rclpy (in-process simulations, tests).

Reading
    :func:`read_run` returns a :class:`Run` of numpy arrays; :func:`topic_counts`
    counts the messages per topic. Both read bags of our recorder and of
    ``ros2 bag record`` (storage ``mcap`` or ``sqlite3``, metadata version 8
    or 9). Decoding is tolerant of the trailing alignment padding that Fast
    DDS writes after an empty ``float64[]`` (a JointState without effort);
    messages that cannot be decoded are counted, not fatal. A bag that was
    not closed (the recorder was killed, the file is truncated) is refused
    with a :class:`BagError` unless ``recover=True``, which reads every
    complete record up to the damage. The storage files are read directly
    (an MCAP record scan that needs no summary or index, sqlite3 queries), so
    that what counts is what the files hold, whatever the metadata says.

Times: the bag's timestamp of a message is its receive time (ns). The run's
time axis ``t`` is the JointState header stamp (sim time in lockstep). A
message without a header (Float64, String) is placed at the stamp of the last
JointState received at or before it: the state it answers.
"""

from __future__ import annotations

import math
import sqlite3
import struct
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "BagError",
    "BagWriter",
    "Run",
    "Series",
    "Fault",
    "KNOWN_TOPICS",
    "JOINT_STATE",
    "FLOAT64",
    "STRING",
    "DIAGNOSTIC_ARRAY",
    "make_qos",
    "default_qos",
    "typestore",
    "decode",
    "serialize",
    "joint_state_bytes",
    "float64_bytes",
    "string_bytes",
    "write_run_bag",
    "bag_topics",
    "iter_raw",
    "topic_counts",
    "read_run",
]

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64 = "std_msgs/msg/Float64"
STRING = "std_msgs/msg/String"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"

#: The topics of DESIGN.md and their types (``/clock`` is not recorded).
KNOWN_TOPICS: dict[str, str] = {
    "/sip/joint_states": JOINT_STATE,
    "/sip/swingup/voltage": FLOAT64,
    "/sip/stabilizer/voltage": FLOAT64,
    "/sip/voltage": FLOAT64,
    "/sip/applied_voltage": FLOAT64,
    "/sip/mode": STRING,
    "/sip/disturbance": FLOAT64,
    "/diagnostics": DIAGNOSTIC_ARRAY,
}

STORAGES = ("mcap", "sqlite3")
# Fast DDS pads an empty float64[] to its 8-byte alignment; CDR alignment
# never needs more than 7 bytes.
_MAX_PADDING = 7
# DiagnosticStatus.ERROR
_DIAG_ERROR = 2


class BagError(Exception):
    """A bag cannot be read or written; the message says why, for a user."""


# --------------------------------------------------------------------- types


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The rosbags type store of ROS 2 Jazzy (message definitions, CDR)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def make_qos(
    reliability: str = "reliable",
    durability: str = "volatile",
    history: str = "keep_last",
    depth: int = 10,
) -> Any:
    """A QoS profile for a bag's metadata (``offered_qos_profiles``).

    Parameters
    ----------
    reliability : {'reliable', 'best_effort', 'system_default'}
    durability : {'volatile', 'transient_local', 'system_default'}
    history : {'keep_last', 'keep_all', 'system_default'}
    depth : int
        History depth (messages).

    Returns
    -------
    rosbags.interfaces.Qos
    """
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    try:
        rel = QosReliability[reliability.upper()]
        dur = QosDurability[durability.upper()]
        his = QosHistory[history.upper()]
    except KeyError as e:
        raise BagError(f"unknown QoS value {e.args[0]!r}") from None
    zero = QosTime(0, 0)
    return Qos(his, int(depth), rel, dur, zero, zero, QosLiveliness.AUTOMATIC, zero, False)


def default_qos(topic: str) -> Any:
    """The QoS our nodes offer on a topic: ``/sip/mode`` is transient local."""
    if topic == "/sip/mode":
        return make_qos("reliable", "transient_local", depth=1)
    return make_qos("reliable", "volatile", depth=10)


def decode(data: bytes | memoryview, msgtype: str) -> tuple[Any, bool]:
    """Deserialize CDR bytes, tolerating trailing alignment padding.

    rosbags' deserializer accepts at most 3 bytes beyond the message; Fast DDS
    writes 4 after an empty ``float64[]`` (and their values are not zeroed).
    Up to 7 trailing bytes are accepted here.

    Parameters
    ----------
    data : bytes
        The serialized message with its 4-byte encapsulation header.
    msgtype : str
        ROS 2 type name, e.g. ``sensor_msgs/msg/JointState``.

    Returns
    -------
    msg : object
        The rosbags message object.
    padded : bool
        True if the message carried trailing bytes that the strict
        deserializer rejects.

    Raises
    ------
    ValueError
        The bytes are not a message of this type.
    """
    ts = typestore()
    if len(data) < 4 or bytes(data[:2]) not in (b"\x00\x00", b"\x00\x01"):
        raise ValueError("not a CDR message (bad encapsulation header)")
    try:
        msgdef = ts.get_msgdef(msgtype)
    except Exception as e:  # rosbags raises its own TypesysError
        raise ValueError(f"unknown message type {msgtype!r}: {e}") from None
    little = bool(data[1])
    func = msgdef.deserialize_cdr_le if little else msgdef.deserialize_cdr_be
    try:
        msg, pos = func(memoryview(data)[4:], 0, msgdef.cls, ts)
    except (struct.error, UnicodeDecodeError, ValueError, IndexError, TypeError) as e:
        raise ValueError(f"cannot decode {msgtype}: {e}") from None
    extra = len(data) - 4 - pos
    if extra < 0 or extra > _MAX_PADDING:
        raise ValueError(f"{msgtype}: {extra} bytes beyond the message")
    return msg, extra > 3


def serialize(msg: Any, msgtype: str) -> bytes:
    """Serialize a rosbags message object to CDR (little endian)."""
    return bytes(typestore().serialize_cdr(msg, msgtype))


def _stamp(t: float) -> Any:
    ts = typestore()
    Time = ts.types["builtin_interfaces/msg/Time"]
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def joint_state_bytes(
    t: float,
    X: Sequence[float],
    effort: Sequence[float] | None = None,
    frame_id: str = "",
) -> bytes:
    """CDR bytes of the run's JointState at sim time ``t`` (s).

    Names ``[cart, pendulum]``, position ``[x, alpha]``, velocity
    ``[xdot, alphadot]``, effort ``[Fc, 0]`` (an empty effort if None).
    """
    ts = typestore()
    JointState = ts.types[JOINT_STATE]
    Header = ts.types["std_msgs/msg/Header"]
    x, a, xd, ad = (float(v) for v in X)
    eff = np.array([] if effort is None else list(effort), dtype=np.float64)
    msg = JointState(
        header=Header(stamp=_stamp(t), frame_id=frame_id),
        name=["cart", "pendulum"],
        position=np.array([x, a], dtype=np.float64),
        velocity=np.array([xd, ad], dtype=np.float64),
        effort=eff,
    )
    return serialize(msg, JOINT_STATE)


def float64_bytes(v: float) -> bytes:
    """CDR bytes of a std_msgs/Float64."""
    return serialize(typestore().types[FLOAT64](data=float(v)), FLOAT64)


def string_bytes(s: str) -> bytes:
    """CDR bytes of a std_msgs/String."""
    return serialize(typestore().types[STRING](data=str(s)), STRING)


# ------------------------------------------------------------------- writing


class BagWriter:
    """A rosbag2 bag being written from serialized messages.

    Parameters
    ----------
    path : path-like
        The bag directory; must not exist.
    storage : {'mcap', 'sqlite3'}
    version : {8, 9}
        rosbag2 metadata version (9 is Jazzy's).

    Notes
    -----
    rosbags keeps the MCAP chunk being filled (up to 1 MiB) in memory and
    sqlite3 inserts in one open transaction until the bag is closed; without
    :meth:`flush` a killed process would lose all of that. :meth:`flush`
    closes the chunk and flushes the file (MCAP) or commits (sqlite3).
    """

    def __init__(self, path: str | Path, storage: str = "mcap", version: int = 9) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

        if storage not in STORAGES:
            raise BagError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        self.path = Path(path)
        self.storage = storage
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        try:
            self._writer = Writer(self.path, version=version, storage_plugin=plugin)
            self._writer.open()
        except (WriterError, OSError) as e:
            raise BagError(f"cannot create bag {self.path}: {e}") from None
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._closed = False

    @property
    def topics(self) -> dict[str, str]:
        """``{topic: type}`` of the connections added so far."""
        return {t: c.msgtype for t, c in self._connections.items()}

    def add_topic(self, topic: str, msgtype: str, qos: Iterable[Any] = ()) -> None:
        """Add a topic of a known type with its publishers' offered QoS profiles."""
        if topic in self._connections:
            return
        ts = typestore()
        if msgtype not in ts.fielddefs:
            raise BagError(f"{topic}: message type {msgtype!r} is not known to the type store")
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=ts, offered_qos_profiles=list(qos)
        )
        self.counts[topic] = 0

    def write(self, topic: str, t_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized message received at ``t_ns`` (ns)."""
        self._writer.write(self._connections[topic], int(t_ns), data)
        self.counts[topic] += 1

    def flush(self) -> None:
        """Make everything written so far survive a crash of this process."""
        st = self._writer.storage
        if st is None:
            return
        if self.storage == "mcap":
            if st.chunk.bio.tell():
                st.close_chunk()
            st.bio.flush()
        else:
            st.conn.commit()

    def close(self) -> None:
        """Finish the bag: MCAP summary and footer, metadata.yaml."""
        if not self._closed:
            self._closed = True
            self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _as_series(values: Any, K: int, name: str) -> np.ndarray | None:
    if values is None:
        return None
    v = np.asarray(values, dtype=float)
    if v.shape != (K,):
        raise ValueError(f"{name}: expected shape ({K},), got {v.shape}")
    return v


def write_run_bag(
    path: str | Path,
    t: Sequence[float],
    X: Any,
    Vm: Any = None,
    *,
    applied: Any = None,
    effort: Any = None,
    stabilizer: Any = None,
    swingup: Any = None,
    modes: Iterable[tuple[float, str]] = (),
    disturbances: Iterable[tuple[float, float]] = (),
    storage: str = "mcap",
    version: int = 9,
) -> Path:
    """Write a run held in arrays as a bag like the recorder's.

    Parameters
    ----------
    path : path-like
        Bag directory to create.
    t : array_like, shape (K,)
        Sim time of each state (s); the JointState header stamps.
    X : array_like, shape (K, 4)
        States ``[x, alpha, xdot, alphadot]`` (m, rad, m/s, rad/s).
    Vm : array_like, shape (K,), optional
        Commanded voltage after each state, ``/sip/voltage`` (V).
    applied : array_like, shape (K,), optional
        Applied voltage after saturation, ``/sip/applied_voltage`` (V).
    effort : array_like, shape (K,), optional
        Motor force ``Fc`` (N): JointState effort ``[Fc, 0]``; empty if None.
    stabilizer, swingup : array_like, shape (K,), optional
        The controllers' voltages (V).
    disturbances : iterable of (t, float)
        ``/sip/disturbance`` values at sim time t (s).
    modes : iterable of (t, str)
        Mode changes, ``/sip/mode``, at sim time t (s).
    storage : {'mcap', 'sqlite3'}

    Returns
    -------
    Path
        The bag directory.

    Notes
    -----
    Receive times are the stamps (ns); the commands answering a state are
    written 1 us after it, in the order a recorder would see them.
    """
    t = np.asarray(t, dtype=float)
    X = np.asarray(X, dtype=float)
    K = t.shape[0]
    if t.ndim != 1 or X.shape != (K, 4):
        raise ValueError(f"t must have shape (K,) and X (K, 4); got {t.shape} and {X.shape}")
    series = {
        "/sip/stabilizer/voltage": _as_series(stabilizer, K, "stabilizer"),
        "/sip/swingup/voltage": _as_series(swingup, K, "swingup"),
        "/sip/voltage": _as_series(Vm, K, "Vm"),
        "/sip/applied_voltage": _as_series(applied, K, "applied"),
    }
    Fc = _as_series(effort, K, "effort")
    modes = sorted(modes, key=lambda m: m[0])
    dists = sorted(disturbances, key=lambda d: d[0])
    stamps = np.round(t * 1e9).astype(np.int64)
    with BagWriter(path, storage=storage, version=version) as w:
        w.add_topic("/sip/joint_states", JOINT_STATE, [default_qos("/sip/joint_states")])
        for topic, v in series.items():
            if v is not None:
                w.add_topic(topic, FLOAT64, [default_qos(topic)])
        if modes:
            w.add_topic("/sip/mode", STRING, [default_qos("/sip/mode")])
        if dists:
            w.add_topic("/sip/disturbance", FLOAT64, [default_qos("/sip/disturbance")])
        mi = di = 0
        for k in range(K):
            ns = int(stamps[k])
            while mi < len(modes) and modes[mi][0] <= t[k]:
                w.write("/sip/mode", ns, string_bytes(modes[mi][1]))
                mi += 1
            while di < len(dists) and dists[di][0] <= t[k]:
                w.write("/sip/disturbance", ns, float64_bytes(dists[di][1]))
                di += 1
            w.write("/sip/joint_states", ns, joint_state_bytes(t[k], X[k], None if Fc is None else (Fc[k], 0.0)))
            for j, (topic, v) in enumerate(series.items()):
                if v is not None:
                    w.write(topic, ns + 1000 * (j + 1), float64_bytes(v[k]))
        last = int(stamps[-1]) if K else 0
        for _, mode in modes[mi:]:
            last += 1000
            w.write("/sip/mode", last, string_bytes(mode))
    return Path(path)


# ------------------------------------------------------------------- reading


@dataclass
class _Source:
    """What a bag holds: its topics and its raw messages in storage order."""

    storage: str
    topics: dict[str, str]
    messages: list[tuple[str, int, bytes]]
    warnings: list[str] = field(default_factory=list)
    complete: bool = True


def _metadata(path: Path) -> dict[str, Any] | None:
    meta = path / "metadata.yaml"
    if not meta.is_file():
        return None
    import yaml

    try:
        doc = yaml.safe_load(meta.read_text())
        info = doc["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError
        return info
    except (yaml.YAMLError, TypeError, KeyError, UnicodeDecodeError):
        raise BagError(f"{path}: metadata.yaml is not rosbag2 metadata") from None


def _storage_files(path: Path, meta: dict[str, Any] | None) -> tuple[str, list[Path]]:
    """The storage plugin and its files: from the metadata, else by suffix."""
    if meta is not None and meta.get("relative_file_paths"):
        files = [path / str(f) for f in meta["relative_file_paths"]]
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise BagError(f"{path}: storage file(s) named in metadata.yaml are missing: {', '.join(missing)}")
        storage = str(meta.get("storage_identifier") or "")
        if storage not in STORAGES:
            storage = "mcap" if files[0].name.split(".")[1:2] == ["mcap"] else "sqlite3"
        return storage, files
    mcaps = sorted(path.glob("*.mcap"))
    dbs = sorted(path.glob("*.db3"))
    if mcaps and dbs:
        raise BagError(f"{path}: holds both .mcap and .db3 files; which is the bag?")
    if mcaps:
        return "mcap", mcaps
    if dbs:
        return "sqlite3", dbs
    return "", []


def _file_bytes(f: Path) -> bytes:
    data = f.read_bytes()
    if f.suffix == ".zstd":  # compression_mode: file
        try:
            data = _decompress(data, "zstd", 0)
        except Exception as e:
            raise BagError(f"{f.name}: cannot decompress: {e}") from None
    return data


# MCAP record opcodes (mcap.dev/spec)
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
_MCAP_MAGIC = b"\x89MCAP0\r\n"


class _Truncated(Exception):
    pass


def _u(fmt: str, buf: bytes | memoryview, pos: int) -> tuple[Any, int]:
    size = struct.calcsize(fmt)
    if pos + size > len(buf):
        raise _Truncated
    return struct.unpack_from(fmt, buf, pos)[0], pos + size


def _s(buf: bytes | memoryview, pos: int) -> tuple[bytes, int]:
    n, pos = _u("<I", buf, pos)
    if pos + n > len(buf):
        raise _Truncated
    return bytes(buf[pos : pos + n]), pos + n


def _decompress(data: bytes | memoryview, compression: str, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        if sys.version_info >= (3, 14):
            from compression import zstd
        else:
            from backports import zstd
        return zstd.decompress(bytes(data))
    if compression == "lz4":
        from lz4.frame import decompress

        return decompress(bytes(data))
    raise BagError(f"unsupported MCAP chunk compression {compression!r}")


class _McapScan:
    """Sequential scan of MCAP records that needs no summary, index or footer.

    Reads Schema, Channel and Message records at top level and inside chunks
    (any compression rosbag2 writes) and stops at the first incomplete record;
    the records of an uncompressed chunk that was cut are still read.
    ``complete`` tells whether the file ended with its footer and magic.
    """

    def __init__(self) -> None:
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, str]] = {}
        self.messages: list[tuple[str, int, bytes]] = []
        self.topics: dict[str, str] = {}
        self.complete = True
        self.damage: list[str] = []

    def scan_file(self, name: str, buf: bytes) -> None:
        # ids are per file: the files of a split bag number their channels anew
        self.schemas, self.channels = {}, {}
        if not buf.startswith(_MCAP_MAGIC):
            self.complete = False
            self.damage.append(f"{name}: not an MCAP file (no magic)")
            return
        before = len(self.damage)
        footer = self._records(memoryview(buf), len(_MCAP_MAGIC), name)
        if not footer or not buf.endswith(_MCAP_MAGIC):
            self.complete = False
            if len(self.damage) == before:
                self.damage.append(f"{name}: ends without summary and footer (not closed)")

    def _records(self, buf: memoryview, pos: int, where: str) -> bool:
        """Scan records from ``pos``; True if a footer was reached."""
        n = len(buf)
        while pos < n:
            if pos + 9 > n:
                self._cut(where, pos)
                return False
            op = buf[pos]
            length = struct.unpack_from("<Q", buf, pos + 1)[0]
            start, pos = pos + 9, pos + 9 + length
            if pos > n:
                self._cut(where, start - 9)
                if op == _OP_CHUNK:
                    self._partial_chunk(buf[start:], where)
                return False
            body = buf[start:pos]
            try:
                if op == _OP_FOOTER:
                    return True
                if op == _OP_SCHEMA:
                    sid, q = _u("<H", body, 0)
                    name, q = _s(body, q)
                    self.schemas[sid] = name.decode()
                elif op == _OP_CHANNEL:
                    cid, q = _u("<H", body, 0)
                    sid, q = _u("<H", body, q)
                    topic, q = _s(body, q)
                    self.channels[cid] = (topic.decode(), self.schemas.get(sid, ""))
                    self.topics[topic.decode()] = self.schemas.get(sid, "")
                elif op == _OP_MESSAGE:
                    cid, _ = _u("<H", body, 0)
                    log_time, _ = _u("<Q", body, 6)
                    if cid in self.channels and len(body) >= 22:
                        self.messages.append((self.channels[cid][0], log_time, bytes(body[22:])))
                elif op == _OP_CHUNK:
                    usize, q = _u("<Q", body, 16)
                    comp, q = _s(body, q + 4)
                    clen, q = _u("<Q", body, q)
                    if q + clen > len(body):
                        raise _Truncated
                    self._records(memoryview(_decompress(body[q : q + clen], comp.decode(), usize)), 0, where)
            except (_Truncated, struct.error, UnicodeDecodeError, ValueError) as e:
                self.complete = False
                self.damage.append(f"{where}: bad record (opcode {op:#x}) at byte {start - 9}: {e!r}")
            except BagError:
                raise
            except Exception as e:  # a decompressor's error on a damaged chunk
                self.complete = False
                self.damage.append(f"{where}: unreadable chunk at byte {start - 9}: {e}")
        return False

    def _cut(self, where: str, pos: int) -> None:
        self.complete = False
        self.damage.append(f"{where}: incomplete record at byte {pos} (file truncated)")

    def _partial_chunk(self, body: memoryview, where: str) -> None:
        try:
            comp, q = _s(body, 28)
            _, q = _u("<Q", body, q)
        except _Truncated:
            return
        if comp == b"":
            saved = len(self.damage)
            self._records(body[q:], 0, where)
            del self.damage[saved:]  # the cut is reported once


def _read_mcap(path: Path, files: list[Path], meta: dict[str, Any] | None) -> _Source:
    scan = _McapScan()
    for f in files:
        scan.scan_file(f.name, _file_bytes(f))
    return _Source("mcap", scan.topics, scan.messages, scan.damage, scan.complete)


def _read_sqlite(path: Path, files: list[Path]) -> _Source:
    topics: dict[str, str] = {}
    messages: list[tuple[str, int, bytes]] = []
    warnings: list[str] = []
    complete = True
    for f in files:
        try:
            db = sqlite3.connect(f"file:{f}?mode=ro", uri=True)
        except sqlite3.Error as e:
            raise BagError(f"{path}: cannot open {f.name}: {e}") from None
        try:
            try:
                rows = db.execute("SELECT id, name, type FROM topics").fetchall()
            except sqlite3.Error as e:
                raise BagError(f"{path}: {f.name} is not readable rosbag2 sqlite3 storage ({e})") from None
            ids = {}
            for tid, name, typ in rows:
                topics[name] = typ
                ids[tid] = name
            try:
                for tid, ts, data in db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id"):
                    if tid in ids:
                        messages.append((ids[tid], int(ts), bytes(data)))
            except sqlite3.Error as e:
                complete = False
                warnings.append(f"{f.name}: reading stopped at damaged data after {len(messages)} messages: {e}")
        finally:
            db.close()
    return _Source("sqlite3", topics, messages, warnings, complete)


def _open(path: str | Path, recover: bool) -> _Source:
    """Read a bag's storage files; refuse (unless ``recover``) one not closed or damaged."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_file():
        if path.suffix in (".mcap", ".db3"):
            raise BagError(f"{path}: give the bag's directory ({path.parent}), not its storage file")
        raise BagError(f"{path}: not a bag (a rosbag2 bag is a directory)")
    meta = _metadata(path)
    storage, files = _storage_files(path, meta)
    if not files:
        if not any(path.iterdir()):
            raise BagError(f"{path}: empty directory, not a bag")
        if meta is not None:
            raise BagError(f"{path}: metadata.yaml names no storage file")
        raise BagError(f"{path}: not a bag (no metadata.yaml, no .mcap or .db3 file)")
    hint = "read what it holds with recovery (--recover)"
    if meta is None and not recover:
        raise BagError(f"{path}: the bag was not closed (no metadata.yaml: the recorder was killed?); {hint}")
    src = _read_mcap(path, files, meta) if storage == "mcap" else _read_sqlite(path, files)
    if meta is not None:
        for entry in meta.get("topics_with_message_count") or []:
            tm = entry.get("topic_metadata", {}) if isinstance(entry, dict) else {}
            if tm.get("name") and tm.get("type"):
                src.topics.setdefault(str(tm["name"]), str(tm["type"]))
        if str(meta.get("compression_mode", "")).lower() == "message":
            try:
                src.messages = [(t, ts, _decompress(raw, "zstd", 0)) for t, ts, raw in src.messages]
            except Exception as e:
                raise BagError(f"{path}: cannot decompress messages: {e}") from None
    if not src.complete and not recover:
        kept = len(src.messages)
        raise BagError(
            f"{path}: the bag is damaged or truncated ({'; '.join(src.warnings[:3])}); "
            f"{kept} complete messages before the damage: {hint}"
        )
    return src


def bag_topics(path: str | Path, recover: bool = False) -> dict[str, str]:
    """``{topic: type}`` of a bag."""
    return dict(_open(path, recover).topics)


def iter_raw(path: str | Path, recover: bool = False) -> Iterator[tuple[str, int, bytes]]:
    """Iterate ``(topic, receive time ns, CDR bytes)`` in storage order."""
    yield from _open(path, recover).messages


def topic_counts(path: str | Path, recover: bool = False) -> dict[str, int]:
    """Messages per topic actually present in the bag (every topic listed).

    Parameters
    ----------
    path : path-like
        Bag directory.
    recover : bool
        Read a bag that was not closed, up to its damage.

    Raises
    ------
    BagError
    """
    src = _open(path, recover)
    counts = dict.fromkeys(src.topics, 0)
    for topic, _, _ in src.messages:
        counts[topic] = counts.get(topic, 0) + 1
    return counts


@dataclass
class Series:
    """A scalar topic over the run.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sim time (s): the stamp of the last state received before it.
    value : ndarray, shape (N,)
        Values (V for the voltages).
    recv_ns : ndarray, shape (N,)
        Receive times (ns).
    """

    t: np.ndarray
    value: np.ndarray
    recv_ns: np.ndarray

    @classmethod
    def empty(cls) -> Series:
        return cls(np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def hold(self, t: np.ndarray, before: float = 0.0) -> np.ndarray:
        """Zero-order hold of the values at times ``t`` (``before`` until the first)."""
        if len(self) == 0:
            return np.full(np.shape(t), before)
        i = np.searchsorted(self.t, t, side="right") - 1
        return np.where(i >= 0, self.value[np.maximum(i, 0)], before)


@dataclass
class Fault:
    """A diagnostic status that went to ERROR, or a fault mode."""

    t: float
    name: str
    message: str


@dataclass
class Run:
    """A recorded run as arrays (SI units).

    Attributes
    ----------
    t : ndarray, shape (K,)
        JointState header stamps (s).
    X : ndarray, shape (K, 4)
        States ``[x, alpha, xdot, alphadot]`` (m, rad, m/s, rad/s).
    effort : ndarray, shape (K,)
        Motor force ``Fc`` (N), NaN where the effort was empty.
    recv_ns : ndarray, shape (K,)
        Receive times of the states (ns).
    applied, command, stabilizer, swingup, disturbance : Series
        ``/sip/applied_voltage``, ``/sip/voltage``, the controllers' voltages
        (V), and ``/sip/disturbance``.
    modes : list of (float, str)
        ``/sip/mode`` messages as received (sim time, mode).
    faults : list of Fault
        ``/diagnostics`` statuses entering ERROR.
    counts : dict
        Messages per topic in the bag.
    undecodable : dict
        Messages per topic that could not be decoded (dropped).
    padded : int
        Messages decoded with tolerated trailing padding (Fast DDS).
    topics : dict
        ``{topic: type}``.
    storage : str
        ``'mcap'`` or ``'sqlite3'``.
    recovered : bool
        Read in recovery mode (the bag was not closed or is damaged).
    warnings : list of str
        Everything that was tolerated.
    """

    t: np.ndarray
    X: np.ndarray
    effort: np.ndarray
    recv_ns: np.ndarray
    applied: Series
    command: Series
    stabilizer: Series
    swingup: Series
    disturbance: Series
    modes: list[tuple[float, str]]
    faults: list[Fault]
    counts: dict[str, int]
    undecodable: dict[str, int]
    padded: int
    topics: dict[str, str]
    storage: str
    recovered: bool
    warnings: list[str]

    @property
    def voltage(self) -> Series:
        """The voltage that drove the plant: applied if recorded, else commanded."""
        return self.applied if len(self.applied) else self.command

    def Vm(self) -> np.ndarray:
        """The plant's voltage at each state time, zero-order hold (V), shape (K,)."""
        return self.voltage.hold(self.t)


def _state_topic(topics: dict[str, str], path: Path) -> str:
    if topics.get("/sip/joint_states") == JOINT_STATE:
        return "/sip/joint_states"
    js = [t for t, ty in topics.items() if ty == JOINT_STATE]
    if len(js) == 1:
        return js[0]
    if not js:
        listed = ", ".join(f"{t} ({ty})" for t, ty in sorted(topics.items())) or "no topics"
        raise BagError(f"{path}: not a run of this system: no {JOINT_STATE} topic ({listed})")
    raise BagError(f"{path}: several JointState topics ({', '.join(js)}) and none is /sip/joint_states")


def _joint_state_row(msg: Any) -> tuple[float, list[float], float]:
    pos, vel = np.asarray(msg.position, dtype=float), np.asarray(msg.velocity, dtype=float)
    idx = (0, 1)
    if msg.name and len(msg.name) >= 2:
        order = {n: i for i, n in enumerate(msg.name)}
        if "cart" in order and "pendulum" in order:
            idx = (order["cart"], order["pendulum"])
    ic, ip = idx
    if max(ic, ip) >= len(pos) or max(ic, ip) >= len(vel):
        raise ValueError("JointState without position and velocity of cart and pendulum")
    eff = np.asarray(msg.effort, dtype=float)
    Fc = float(eff[ic]) if len(eff) > ic else math.nan
    t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    return t, [pos[ic], pos[ip], vel[ic], vel[ip]], Fc


def read_run(path: str | Path, recover: bool = False) -> Run:
    """Read a recorded run.

    Parameters
    ----------
    path : path-like
        Bag directory (recorder, ``write_run_bag`` or ``ros2 bag record``).
    recover : bool
        Accept a bag that was not closed or is truncated, reading every
        complete message up to the damage (listed in ``Run.warnings``).

    Returns
    -------
    Run

    Raises
    ------
    BagError
        Missing path, not a bag, damaged or unclosed bag (without
        ``recover``), no JointState topic, or no decodable state.
    """
    path = Path(path)
    src = _open(path, recover)
    state_topic = _state_topic(src.topics, path)
    wanted = {
        "/sip/applied_voltage": "applied",
        "/sip/voltage": "command",
        "/sip/stabilizer/voltage": "stabilizer",
        "/sip/swingup/voltage": "swingup",
        "/sip/disturbance": "disturbance",
    }
    counts = dict.fromkeys(src.topics, 0)
    undecodable: dict[str, int] = {}
    padded = 0
    rows: list[tuple[int, float, list[float], float]] = []
    scalars: dict[str, list[tuple[int, float]]] = {k: [] for k in wanted.values()}
    modes_raw: list[tuple[int, str]] = []
    diag_raw: list[tuple[int, Any]] = []
    for topic, ts, raw in src.messages:
        counts[topic] = counts.get(topic, 0) + 1
        msgtype = src.topics.get(topic, "")
        if topic != state_topic and topic not in wanted and topic != "/sip/mode" and msgtype != DIAGNOSTIC_ARRAY:
            continue
        try:
            msg, pad = decode(raw, msgtype)
            if topic == state_topic:
                t, x, Fc = _joint_state_row(msg)
                rows.append((ts, t, x, Fc))
            elif topic in wanted and msgtype == FLOAT64:
                scalars[wanted[topic]].append((ts, float(msg.data)))
            elif topic == "/sip/mode" and msgtype == STRING:
                modes_raw.append((ts, str(msg.data)))
            elif msgtype == DIAGNOSTIC_ARRAY:
                diag_raw.append((ts, msg))
            else:
                continue
            padded += pad
        except (ValueError, AttributeError, TypeError):
            undecodable[topic] = undecodable.get(topic, 0) + 1
    warnings = list(src.warnings)
    if not rows:
        detail = f" ({undecodable[state_topic]} could not be decoded)" if undecodable.get(state_topic) else ""
        raise BagError(f"{path}: no JointState message on {state_topic}{detail}")
    rows.sort(key=lambda r: r[0])
    recv = np.array([r[0] for r in rows], dtype=np.int64)
    t = np.array([r[1] for r in rows])
    X = np.array([r[2] for r in rows], dtype=float)
    effort = np.array([r[3] for r in rows])
    # Place unstamped messages at the stamp of the last state received before them.
    order = np.argsort(recv, kind="stable")
    recv_sorted, t_sorted = recv[order], t[order]

    def sim_time(ns: np.ndarray) -> np.ndarray:
        i = np.searchsorted(recv_sorted, ns, side="right") - 1
        before = t_sorted[0] - (recv_sorted[0] - ns) * 1e-9
        return np.where(i >= 0, t_sorted[np.maximum(i, 0)], before)

    def series(items: list[tuple[int, float]]) -> Series:
        if not items:
            return Series.empty()
        items.sort(key=lambda r: r[0])
        ns = np.array([i[0] for i in items], dtype=np.int64)
        return Series(sim_time(ns), np.array([i[1] for i in items]), ns)

    sc = {k: series(v) for k, v in scalars.items()}
    modes_raw.sort(key=lambda r: r[0])
    mt = sim_time(np.array([m[0] for m in modes_raw], dtype=np.int64)) if modes_raw else []
    modes = [(float(tt), m) for tt, (_, m) in zip(mt, modes_raw, strict=True)]
    faults: list[Fault] = []
    in_error: set[str] = set()
    diag_raw.sort(key=lambda r: r[0])
    dt = sim_time(np.array([d[0] for d in diag_raw], dtype=np.int64)) if diag_raw else []
    for tt, (_, msg) in zip(dt, diag_raw, strict=True):
        for st in msg.status:
            level = st.level if isinstance(st.level, int) else int.from_bytes(bytes(st.level), "little")
            if level == _DIAG_ERROR and st.name not in in_error:
                in_error.add(st.name)
                faults.append(Fault(float(tt), str(st.name), str(st.message)))
            elif level != _DIAG_ERROR:
                in_error.discard(st.name)
    if padded:
        warnings.append(f"{padded} message(s) with trailing alignment padding (Fast DDS) decoded tolerantly")
    for topic, n in sorted(undecodable.items()):
        warnings.append(f"{topic}: {n} message(s) could not be decoded and were dropped")
    return Run(
        t=t,
        X=X,
        effort=effort,
        recv_ns=recv,
        applied=sc["applied"],
        command=sc["command"],
        stabilizer=sc["stabilizer"],
        swingup=sc["swingup"],
        disturbance=sc["disturbance"],
        modes=modes,
        faults=faults,
        counts=counts,
        undecodable=undecodable,
        padded=padded,
        topics=dict(src.topics),
        storage=src.storage,
        recovered=recover and (not src.complete or _metadata(path) is None),
        warnings=warnings,
    )
