# Copyright 2026 cglp developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Sinks: what the reader does with the messages of one topic.

:class:`FieldSink` extracts ``(stamp, value)`` of one numeric field, batch by
batch (vectorised for JointState through :func:`cglp_ros.wire.codec.parse_joint_field`);
:class:`RawSink` keeps the raw messages for low-rate topics decoded later
(``/diagnostics``); :class:`TelemetrySink` unpacks the rt_controller's batched
telemetry (``std_msgs/Float64MultiArray``, layout in :mod:`cglp_ros.wire.topics`)
into per-sample arrays, one numpy reshape per batch.
"""
from __future__ import annotations

import re

from cglp_ros.bag.errors import BagError
from cglp_ros.bag.msgtypes import MessageTypes
from cglp_ros.bag.storage import MessageBatch
from cglp_ros.wire import topics as T
from cglp_ros.wire.codec import CdrError, JOINT_FIELDS, parse_joint_field
import numpy as np

__all__ = ['FieldSink', 'RawSink', 'TelemetrySink', 'check_field', 'telemetry_layout_problem']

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


def telemetry_layout_problem(msg) -> str:
    """
    Check one telemetry batch against the documented layout.

    Parameters
    ----------
    msg : rosbags std_msgs/msg/Float64MultiArray
        The decoded batch.

    Returns
    -------
    str
        What is wrong with its layout or sample index, or ``''`` if nothing.

    """
    fields = len(T.RT_TELEMETRY_FIELDS)
    dims = list(msg.layout.dim)
    if len(dims) != 2:
        return f'layout has {len(dims)} dimension(s), not 2 (fields, samples)'
    field_dim, sample_dim = dims
    if field_dim.label != T.RT_TELEMETRY_LAYOUT:
        return f'dim[0].label is {field_dim.label!r}, not {T.RT_TELEMETRY_LAYOUT!r}'
    if field_dim.size != fields:
        return f'dim[0].size is {field_dim.size}, not {fields}'
    if sample_dim.label != T.RT_TELEMETRY_SAMPLE_LABEL:
        return f'dim[1].label is {sample_dim.label!r}, not {T.RT_TELEMETRY_SAMPLE_LABEL!r}'
    samples = int(sample_dim.size)
    if field_dim.stride != fields * samples:
        return f'dim[0].stride is {field_dim.stride}, not {fields} x {samples}'
    if msg.layout.data_offset != 0:
        return f'data_offset is {msg.layout.data_offset}, not 0'
    if len(msg.data) != fields * samples:
        return (f'{len(msg.data)} values for {samples} samples of {fields} fields '
                f'(expected {fields * samples})')
    k = np.asarray(msg.data[:samples], np.float64)
    if not np.all(np.isfinite(k) & (k >= 0) & (k == np.floor(k))):
        return 'the sample index k is not a non-negative integer in every sample'
    return ''


class TelemetrySink:
    """
    Unpacks rt_controller telemetry batches into per-sample arrays.

    Each batch is decoded once and reshaped to ``(fields, samples)`` with
    numpy; nothing is done per sample in Python.

    Parameters
    ----------
    recover : bool
        Skip a batch whose layout is malformed (and say so in
        ``skipped``) instead of raising :class:`BagError`.

    Attributes
    ----------
    batches : int
        Batches unpacked.
    skipped : list of str
        One line per malformed batch skipped (``recover`` only), naming the
        message, the topic and the problem.

    """

    def __init__(self, recover: bool = False):
        self.recover = recover
        self.blocks: list[np.ndarray] = []
        self.batches = 0
        self.skipped: list[str] = []

    @property
    def count(self) -> int:
        """Count the samples unpacked so far."""
        return sum(block.shape[1] for block in self.blocks)

    def add(self, batch: MessageBatch, types: MessageTypes) -> None:
        """
        Unpack the telemetry batches of ``batch``.

        Raises
        ------
        BagError
            The topic is not a ``Float64MultiArray``, or (unless ``recover``)
            a batch's layout is malformed: one line naming the topic and the
            problem.

        """
        if batch.msgtype != T.FLOAT64_MULTI_ARRAY:
            raise BagError(f'{batch.source}: {batch.topic} is a {batch.msgtype}, not a '
                           f'{T.FLOAT64_MULTI_ARRAY} telemetry topic')
        fields = len(T.RT_TELEMETRY_FIELDS)
        for i in range(len(batch)):
            msg = types.deserialize(batch.raw(i), batch.msgtype, batch.definition,
                                    batch.locate(i))
            problem = telemetry_layout_problem(msg)
            if problem:
                line = f'{batch.locate(i)}: malformed telemetry batch: {problem}'
                if not self.recover:
                    raise BagError(line)
                self.skipped.append(line + '; skipped')
                continue
            data = np.asarray(msg.data, np.float64)
            self.blocks.append(data.reshape(fields, data.size // fields))
            self.batches += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """
        Return every field as one array over all samples, in bag order.

        Returns
        -------
        dict of str to numpy.ndarray
            ``k`` and ``flags`` as int64, the others (``t``, ``r``, ``y``,
            ``e``, ``u``) as float64.

        """
        fields = len(T.RT_TELEMETRY_FIELDS)
        table = (np.concatenate(self.blocks, axis=1) if self.blocks
                 else np.zeros((fields, 0), np.float64))
        out = dict(zip(T.RT_TELEMETRY_FIELDS, table))
        out['k'] = out['k'].astype(np.int64)
        out['flags'] = out['flags'].astype(np.int64)
        return out


class FieldSink:
    """
    Extracts ``(stamp, value)`` of one field of a topic, batch by batch.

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
