"""Writing bags: the rosbags writer with mcap chunk CRCs, and :func:`write_signal_bag`.

rosbags' mcap writer leaves every chunk's CRC at 0 ("not computed"), so a
value changed inside a chunk went unnoticed.  :class:`BagWriter` is
``rosbags.rosbag2.Writer`` with an mcap storage that fills in the CRC-32 of
each chunk's uncompressed records, which the reader checks
(:func:`cglp_ros.bag.storage_mcap.chunk_records`).  The recorder node and the
tests write through it.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

from cglp_ros.bag.msgtypes import jazzy_typestore
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import encode_joint, joint_encoder
from cglp_ros.wire.stamps import split_stamp

__all__ = ['BagWriter', 'joint_state_cdr', 'write_signal_bag']

# Chunk record body: message_start_time u64, message_end_time u64, uncompressed_size u64,
# then uncompressed_crc u32; the record itself starts with opcode u8 and length u64.
_CHUNK_CRC_AT = 1 + 8 + 3 * 8


def _crc_mcap_writer():
    from rosbags.rosbag2.storage_mcap import McapWriter

    class CrcMcapWriter(McapWriter):
        """rosbags' mcap storage writer, with the CRC of every chunk filled in."""

        def close_chunk(self) -> None:
            with self.chunk.bio.getbuffer() as records:      # no copy; released before close
                crc = zlib.crc32(records)
            at = self.bio.tell()
            super().close_chunk()
            end = self.bio.tell()
            # Patch the CRC field in place: rosbags writes 0 and keeps no other copy.
            self.bio.seek(at + _CHUNK_CRC_AT)
            self.bio.write(struct.pack('<I', crc))
            self.bio.seek(end)

    return CrcMcapWriter


def _bag_writer_class():
    from rosbags.rosbag2 import StoragePlugin, Writer

    class _BagWriter(Writer):
        STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _crc_mcap_writer()}

    _BagWriter.__name__ = _BagWriter.__qualname__ = 'BagWriter'
    _BagWriter.__doc__ = ('``rosbags.rosbag2.Writer`` whose mcap chunks carry their CRC-32 '
                          '(same arguments).')
    return _BagWriter


_WRITER = None


def BagWriter(path, *, version: int = 9, storage_plugin=None):  # noqa: N802 - a class factory
    """Create a ``rosbags.rosbag2.Writer`` that writes mcap chunk CRCs.

    Parameters
    ----------
    path : str or Path
        The bag directory to create (must not exist).
    version : int
        rosbag2 metadata version (9 is what Jazzy writes).
    storage_plugin : rosbags.rosbag2.StoragePlugin, optional
        MCAP (default) or SQLITE3.

    Notes
    -----
    A function rather than a class at import time, so that importing this
    module does not import rosbags (the lab tools and the CLI start faster).
    """
    global _WRITER
    from rosbags.rosbag2 import StoragePlugin
    if _WRITER is None:
        _WRITER = _bag_writer_class()
    return _WRITER(path, version=version,
                   storage_plugin=StoragePlugin.MCAP if storage_plugin is None else storage_plugin)


def joint_state_cdr(stamp_ns: int, position=(), velocity=(), effort=(),
                    name: str = T.AXIS) -> bytes:
    """Serialize a one-joint ``sensor_msgs/JointState`` stamped ``stamp_ns``, as rclpy does."""
    return encode_joint(*split_stamp(stamp_ns), position, velocity, effort, name=name)


def write_signal_bag(path, signals: dict, *, storage: str = 'mcap', diagnostics=(),
                     diagnostics_topic: str = T.DIAGNOSTICS, command_topic: str | None = None):
    """Write a rosbag2 bag of one-joint JointState signals (tests, benchmarks).

    Parameters
    ----------
    path : str or Path
        The bag directory to create.
    signals : dict
        Topic -> ``(stamps_ns, values)``, written as ``position[0]`` (or
        ``effort[0]`` for ``command_topic``); bag time = stamp; topics
        interleaved by sample.
    storage : {'mcap', 'sqlite3'}
    diagnostics : iterable
        ``(stamp_ns, [(level, name, message), ...])`` written as
        ``diagnostic_msgs/DiagnosticArray`` on ``diagnostics_topic``.
    command_topic : str, optional
        The topic whose value goes into ``effort[0]``.

    Returns
    -------
    int
        Messages written.
    """
    from rosbags.rosbag2 import StoragePlugin
    store = jazzy_typestore()
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    writer = BagWriter(path, version=9, storage_plugin=plugin)
    writer.open()
    count = 0
    try:
        topics = list(signals)
        conn_list = [writer.add_connection(t, T.JOINT_STATE, typestore=store) for t in topics]
        # the nodes' own fast encoders: what the recorder receives from them, byte for byte
        encoders = [joint_encoder((0, 0, 1) if t == command_topic else (1, 0, 0))
                    for t in topics]
        parts = [(np.asarray(s, np.int64), np.full(len(s), i), np.asarray(v, np.float64))
                 for i, (s, v) in enumerate(signals[t] for t in topics)]
        stamps = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, np.int64)
        which = np.concatenate([p[1] for p in parts]) if parts else np.zeros(0, np.int64)
        values = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0)
        order = np.lexsort((which, stamps))
        write = writer.write
        for st, w, v in zip(stamps[order].tolist(), which[order].tolist(),
                            values[order].tolist()):
            write(conn_list[w], st, encoders[w](*split_stamp(st), v))
            count += 1
        diagnostics = list(diagnostics)
        if diagnostics:
            conn = writer.add_connection(diagnostics_topic, T.DIAGNOSTIC_ARRAY, typestore=store)
            types = store.types
            for st, statuses in diagnostics:
                sec, nsec = split_stamp(st)
                msg = types[T.DIAGNOSTIC_ARRAY](
                    header=types['std_msgs/msg/Header'](
                        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec),
                        frame_id=''),
                    status=[types['diagnostic_msgs/msg/DiagnosticStatus'](
                        level=lvl, name=name, message=message, hardware_id='', values=[])
                        for lvl, name, message in statuses])
                writer.write(conn, int(st), bytes(store.serialize_cdr(msg, T.DIAGNOSTIC_ARRAY)))
                count += 1
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return count
