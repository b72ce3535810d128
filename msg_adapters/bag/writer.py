"""Writing bags: :class:`BagWriter` (serialized messages) and :func:`write_run_bag` (arrays).

:class:`BagWriter` stores serialized CDR messages as received (the recorder
node uses it), with topic types and offered QoS profiles in the metadata, and
can :meth:`BagWriter.flush` so that a crash loses at most what arrived since
the last flush. :func:`write_run_bag` writes a whole run from arrays, without
rclpy (in-process simulations, tests).
"""

from __future__ import annotations

import io
import json
import os
import struct
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .codec import (
    FLOAT64,
    JOINT_STATE,
    STRING,
    BagError,
    default_qos,
    float64_bytes,
    joint_state_bytes,
    string_bytes,
    typestore,
)
from .storage import OPEN_MARK, STORAGES

__all__ = ["BagWriter", "write_run_bag"]

# A valid end of an MCAP file without a summary: DataEnd (op 0x0F, crc 0), Footer (op 0x02,
# summary start 0, summary offset start 0, crc 0), the magic. Readers that find no summary
# read the data section from the start.
_PROVISIONAL_END = (
    struct.pack("<BQI", 0x0F, 4, 0) + struct.pack("<BQQQI", 0x02, 20, 0, 0, 0) + b"\x89MCAP0\r\n"
)


class _Capture(io.BytesIO):
    """What rosbags' MCAP writer writes to its file, kept in memory; ``tell()`` gives file positions."""

    def __init__(self, base: int) -> None:
        super().__init__()
        self.base = base

    def tell(self) -> int:
        return self.base + super().tell()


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
        """Make everything written so far survive a crash of this process.

        MCAP: the pending chunk, its message indexes and a provisional end of
        file (DataEnd, a Footer without summary, the closing magic) go to the
        file in one ``pwrite``, so that at every instant the file on disk is a
        valid MCAP file that any reader opens (without an index: the
        standard readers then read it from the start); the next flush or
        :meth:`close` writes over the provisional end. ``metadata.yaml`` is
        rewritten (atomically) with the counts so far, so that rosbags and
        ``ros2 bag`` open the bag of a killed recorder. sqlite3: a commit.
        """
        st = self._writer.storage
        if st is None:
            return
        if self.storage != "mcap":
            st.conn.commit()
            self._write_metadata()
            return
        st.bio.flush()
        pos = st.bio.tell()
        capture = _Capture(pos)
        real, st.bio = st.bio, capture
        try:
            if st.chunk.bio.tell():
                st.close_chunk()
        finally:
            st.bio = real
        body = capture.getvalue()
        os.pwrite(real.fileno(), body + _PROVISIONAL_END, pos)
        real.seek(pos + len(body))
        self._write_metadata()

    def _write_metadata(self) -> None:
        """``metadata.yaml`` as rosbags writes it at close, with the counts so far.

        Written as JSON, which is YAML (flow style) to every YAML reader (rosbags, ``ros2 bag``'s
        yaml-cpp, PyYAML): the same document, in 0.7 ms where ruamel's block style took 18 ms, ten
        times a second in the recorder's thread (rosbags writes its block style at close).
        """
        w = self._writer
        from rosbags.rosbag2.metadata import dump_qos_v8, dump_qos_v9
        from rosbags.rosbag2.writer import ConnectionExtRosbag2

        dump_qos = dump_qos_v9 if w.version >= 9 else dump_qos_v8
        count = sum(w.counts.values())
        start = w.min_timestamp if count else 0
        duration = max(0, w.max_timestamp - w.min_timestamp) if count else 0
        name = w.storage.path.name
        info = {
            "version": w.version, "storage_identifier": w.storage_plugin.name.lower(),
            "relative_file_paths": [name], "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start}, "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": c.topic, "type": c.msgtype,
                                    "serialization_format": c.ext.serialization_format,
                                    "offered_qos_profiles": dump_qos(c.ext.offered_qos_profiles),
                                    "type_description_hash": c.digest},
                 "message_count": w.counts[c.id]}
                for c in w.connections if isinstance(c.ext, ConnectionExtRosbag2)],
            "compression_format": "", "compression_mode": "",
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": {**w.custom_data, OPEN_MARK: "provisional: the bag is being written"},
            "ros_distro": "rosbags",
        }
        tmp = w.metapath.with_suffix(".yaml.tmp")
        tmp.write_text(json.dumps({"rosbag2_bagfile_information": info}, indent=1), "utf8")
        tmp.replace(w.metapath)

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
        States ``[x, alpha, xdot, alphadot]`` (m, rad, m/s, rad/s); alpha is
        written wrapped to (-pi, pi], as the plant publishes it.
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
            w.write("/sip/joint_states", ns, joint_state_bytes(t[k], X[k], None if Fc is None else Fc[k]))
            for j, (topic, v) in enumerate(series.items()):
                if v is not None:
                    w.write(topic, ns + 1000 * (j + 1), float64_bytes(v[k]))
        last = int(stamps[-1]) if K else 0
        for _, mode in modes[mi:]:
            last += 1000
            w.write("/sip/mode", last, string_bytes(mode))
    return Path(path)
