"""Sinks: what the reader does with the messages of one topic.

:class:`FieldSink` extracts ``(stamp, value)`` of one numeric field, batch by
batch (vectorised for JointState through :func:`cglp_ros.wire.codec.parse_joint_field`);
:class:`RawSink` keeps the raw messages for low-rate topics decoded later
(``/diagnostics``).
"""
from __future__ import annotations

import re

import numpy as np

from cglp_ros.bag.errors import BagError
from cglp_ros.bag.msgtypes import MessageTypes
from cglp_ros.bag.storage import MessageBatch
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import JOINT_FIELDS, CdrError, parse_joint_field

__all__ = ['FieldSink', 'RawSink', 'check_field']

_FIELD_RE = re.compile(r'^([A-Za-z_][A-Za-z0-9_]*(?:\[\d{1,9}\])?)'
                       r'(?:\.[A-Za-z_][A-Za-z0-9_]*(?:\[\d{1,9}\])?)*$')
_PART_RE = re.compile(r'^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$')
_JOINT_RE = re.compile(r'^(position|velocity|effort)\[(\d+)\]$')


def check_field(spec: str) -> str:
    """Return ``spec`` if it is ``name[.name][i]`` (indices below 10**9), else raise BagError."""
    if not isinstance(spec, str) or not _FIELD_RE.match(spec):
        raise BagError(f'field {spec!r} is not of the form name[.name][i]')
    return spec


def joint_field(spec: str) -> tuple[int, int] | None:
    """Return ``(which, index)`` if ``spec`` is ``position|velocity|effort[i]``, else None."""
    m = _JOINT_RE.match(spec)
    return (JOINT_FIELDS.index(m.group(1)), int(m.group(2))) if m else None


def _walk(msg, spec: str):
    for part in spec.split('.'):
        m = _PART_RE.match(part)
        msg = getattr(msg, m.group(1))
        if m.group(2) is not None:
            msg = msg[int(m.group(2))]
    return msg


class RawSink:
    """Keeps the raw messages of one topic, decoded on demand with :meth:`messages`."""

    def __init__(self):
        self.batches: list[MessageBatch] = []
        self.types: MessageTypes | None = None

    def add(self, batch: MessageBatch, types: MessageTypes) -> None:
        """Keep ``batch`` (decoded later with ``types``)."""
        self.batches.append(batch)
        self.types = types

    def messages(self):
        """Yield the messages as rosbags message objects, in bag order."""
        for batch in self.batches:
            for i in range(len(batch)):
                yield self.types.deserialize(batch.raw(i), batch.msgtype, batch.definition,
                                             batch.locate(i))

    def __len__(self) -> int:
        """Count the messages kept."""
        return sum(len(b) for b in self.batches)


class FieldSink:
    """Extracts ``(stamp, value)`` of one field of a topic, batch by batch.

    Parameters
    ----------
    field_spec : str
        ``position[0]``, ``effort[0]``, or any ``name[.name][i]`` path to a
        number of another message type.

    Attributes
    ----------
    header_stamps : bool
        False if the type has no header: the stamps are then the bag times.
    count : int
        Messages extracted so far.
    """

    def __init__(self, field_spec: str = 'position[0]'):
        self.field = check_field(field_spec)
        self._joint = joint_field(self.field)
        self.stamps: list[np.ndarray] = []
        self.values: list[np.ndarray] = []
        self.log_times: list[np.ndarray] = []
        self.header_stamps = True
        self.count = 0

    def add(self, batch: MessageBatch, types: MessageTypes) -> None:
        """Extract the field from every message of ``batch``."""
        log_times = np.asarray(batch.log_times, dtype=np.int64)
        if batch.msgtype == T.JOINT_STATE and self._joint is not None:
            try:
                stamps, values = parse_joint_field(batch.buf, batch.starts, batch.lens,
                                                   *self._joint)
            except CdrError as exc:
                raise BagError(f'{batch.locate(exc.row)}: {exc}') from None
        else:
            stamps, values, has_header = self._generic(batch, types)
            if not has_header:
                stamps = log_times.copy()
                self.header_stamps = False
        self.stamps.append(stamps)
        self.values.append(values)
        self.log_times.append(log_times)
        self.count += len(values)

    def _generic(self, batch: MessageBatch, types: MessageTypes):
        n = len(batch)
        stamps = np.zeros(n, np.int64)
        values = np.zeros(n, np.float64)
        has_header = True
        for i in range(n):
            msg = types.deserialize(batch.raw(i), batch.msgtype, batch.definition,
                                    batch.locate(i))
            try:
                values[i] = float(_walk(msg, self.field))
            except (AttributeError, IndexError, TypeError, ValueError):
                raise BagError(f'{batch.locate(i)}: {batch.msgtype} has no numeric field '
                               f'{self.field}') from None
            header = getattr(msg, 'header', None)
            if header is None:
                has_header = False
            else:
                stamps[i] = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
        return stamps, values, has_header

    def arrays(self):
        """Return ``(stamps_ns int64, values float64, log_times int64)``, in bag order."""
        def cat(xs, dt):
            return np.concatenate(xs).astype(dt, copy=False) if xs else np.zeros(0, dt)
        return cat(self.stamps, np.int64), cat(self.values, np.float64), \
            cat(self.log_times, np.int64)
