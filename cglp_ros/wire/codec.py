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
Raw CDR codec of the one-joint messages the nodes exchange.

rclpy converts a ``JointState`` between Python and C in ~10 us each way; the
nodes instead publish and subscribe *raw* CDR and pack/unpack the one-joint
messages with :mod:`struct` (~1 us).  :func:`encode_joint` writes exactly what
``rclpy.serialization.serialize_message`` writes (XCDR1, little endian) and
:func:`decode_joint` reads any ``JointState`` (any number of joints, XCDR1 or
XCDR2, either byte order); the tests check both against rclpy.

The bag reader uses the same layout: :func:`parse_joint_field` pulls one field
out of many JointState messages at once with vectorised numpy gathers (what
makes ``cglp analyze`` read millions of messages per second) and hands every
message that is not the plain little-endian XCDR1 layout to
:func:`decode_joint`.  The recorder takes header stamps with
:func:`decode_stamp`.

Layout rules (XCDR1, the ROS 2 default): a 4-byte encapsulation header
(``00 01`` = CDR little endian), then the body; every primitive is aligned to
its size *relative to the body*, strings are a uint32 length (with the NUL)
plus bytes, sequences a uint32 count plus elements, and an empty sequence of
doubles has no padding after its count.
"""
from __future__ import annotations

from functools import lru_cache
import struct

from cglp_core.errors import InputError
from cglp_ros.wire.topics import AXIS
import numpy as np

__all__ = ['CdrError', 'JOINT_FIELDS', 'encode_joint', 'decode_joint', 'joint_encoder',
           'joint_decoder', 'parse_joint_field', 'encode_clock', 'decode_clock',
           'decode_stamp', 'gather', 'tagged_joint_encoder', 'tagged_joint_decoder',
           'decode_frame_id']

JOINT_FIELDS = ('position', 'velocity', 'effort')
CDR_BODY = 4                              # the body (alignment origin) follows the header
JOINT_MAX_NAMES = 64                      # more joint names than this: not a cglp message


class CdrError(InputError):
    """
    A buffer that is not the CDR of the message it should be.

    Parameters
    ----------
    message : str
        What is wrong.
    row : int or None
        Index of the bad message in the batch given to :func:`parse_joint_field`.

    """

    def __init__(self, message: str, row: int | None = None):
        super().__init__(message)
        self.row = row


_HEADER_LE = b'\x00\x01\x00\x00'          # CDR (XCDR1) little endian, options 0


def _pad(offset: int, align: int) -> int:
    return (-offset) % align


@lru_cache(maxsize=64)
def _joint_struct(name: str, n_pos: int, n_vel: int, n_eff: int) -> tuple[struct.Struct, bytes]:
    """
    Struct for one JointState with ``frame_id=''`` and one joint ``name``.

    Pack arguments: header, sec, nanosec, 1 (frame_id length), 0 (its NUL),
    1 (joint count), len(name)+1, name + NUL, then for position, velocity and
    effort the count followed by the doubles.  Alignment is XCDR1: relative to
    the body (after the 4-byte encapsulation header), 8 for doubles.
    """
    # stamp 8, frame_id length 4, its NUL 1
    return _joint_body('<4siIIB', 13, name, n_pos, n_vel, n_eff)


def _joint_body(head: str, off: int, name: str, n_pos: int, n_vel: int,
                n_eff: int) -> tuple[struct.Struct, bytes]:
    """Complete a JointState struct after its header (``head``, ``off`` body bytes long)."""
    name_b = name.encode() + b'\x00'
    fmt = [head]
    p = _pad(off, 4)
    fmt.append(f'{p}xII{len(name_b)}s')
    off += p + 8 + len(name_b)
    for n in (n_pos, n_vel, n_eff):
        p = _pad(off, 4)
        fmt.append(f'{p}xI')
        off += p + 4
        if n:
            p = _pad(off, 8)
            fmt.append(f'{p}x{n}d')
            off += p + 8 * n
    return struct.Struct(''.join(fmt)), name_b


def encode_joint(sec: int, nanosec: int, position=(), velocity=(), effort=(),
                 name: str = AXIS) -> bytes:
    """Serialize a ``sensor_msgs/JointState`` (one joint ``name``, empty frame_id)."""
    s, name_b = _joint_struct(name, len(position), len(velocity), len(effort))
    return s.pack(_HEADER_LE, sec, nanosec, 1, 0, 1, len(name_b), name_b,
                  len(position), *position, len(velocity), *velocity, len(effort), *effort)


def joint_encoder(shape=(1, 0, 0), name: str = AXIS):
    """
    Build a fast ``enc(sec, nanosec, *values) -> bytes`` for one message shape.

    ``shape = (n_pos, n_vel, n_eff)``; ``values`` are the doubles in order.
    """
    n_pos, n_vel, n_eff = shape
    s, name_b = _joint_struct(name, n_pos, n_vel, n_eff)
    pack, nb, h = s.pack, len(name_b), _HEADER_LE
    if shape == (1, 0, 0):
        def enc(sec, nsec, a):
            return pack(h, sec, nsec, 1, 0, 1, nb, name_b, 1, a, 0, 0)
    elif shape == (0, 0, 1):
        def enc(sec, nsec, a):
            return pack(h, sec, nsec, 1, 0, 1, nb, name_b, 0, 0, 1, a)
    elif shape == (1, 1, 1):
        def enc(sec, nsec, a, b, c):
            return pack(h, sec, nsec, 1, 0, 1, nb, name_b, 1, a, 1, b, 1, c)
    else:
        def enc(sec, nsec, *v):
            return pack(h, sec, nsec, 1, 0, 1, nb, name_b, n_pos, *v[:n_pos], n_vel,
                        *v[n_pos:n_pos + n_vel], n_eff, *v[n_pos + n_vel:])
    return enc


_U32 = {True: struct.Struct('<I').unpack_from, False: struct.Struct('>I').unpack_from}
_STAMP = {True: struct.Struct('<iI').unpack_from, False: struct.Struct('>iI').unpack_from}
_FAST_PREFIX = struct.pack('<III', 1, 0, 1)       # frame_id len 1, NUL+pad, one name
_FAST_D = struct.Struct('<d').unpack_from


def decode_joint(raw: bytes):
    """
    ``(sec, nanosec, position, velocity, effort)`` of a serialized JointState.

    The arrays are tuples of floats.  Raises ``ValueError`` on a malformed
    buffer.
    """
    try:
        kind = raw[1]
        little = bool(kind & 1)
        align8 = 4 if kind in (6, 7, 8, 9, 10, 11) else 8     # XCDR2 aligns 8-byte types to 4
        u32 = _U32[little]
        sec, nsec = _STAMP[little](raw, 4)
        # Fast path: frame_id '' and one joint (what every cglp node publishes).
        base = 4
        if little and raw[12:24] == _FAST_PREFIX:
            off = 24
            (slen,) = u32(raw, off)
            off += 4 + slen
        else:
            off = 12
            (slen,) = u32(raw, off)
            off += 4 + slen
            off += _pad(off - base, 4)
            (count,) = u32(raw, off)
            off += 4
            for _ in range(count):
                off += _pad(off - base, 4)
                (slen,) = u32(raw, off)
                off += 4 + slen
        arrays = []
        endian = '<' if little else '>'
        for _ in range(3):
            off += _pad(off - base, 4)
            (n,) = u32(raw, off)
            off += 4
            if n:
                off += _pad(off - base, align8)
                if n == 1 and little:
                    arrays.append(_FAST_D(raw, off))
                else:
                    arrays.append(struct.unpack_from(f'{endian}{n}d', raw, off))
                off += 8 * n
            else:
                arrays.append(())
    except (struct.error, IndexError, TypeError) as exc:
        raise CdrError(f'malformed JointState CDR buffer ({exc})') from None
    return sec, nsec, arrays[0], arrays[1], arrays[2]


def joint_decoder(shape=(1, 0, 0)):
    """
    Build a fast ``decode_joint`` for messages of one expected shape (falls back otherwise).

    ``shape = (n_pos, n_vel, n_eff)``; the fast path needs ``frame_id=''`` and one
    joint named :data:`~cglp_ros.wire.topics.AXIS`, as every cglp node publishes.
    """
    n_pos, n_vel, n_eff = shape
    st, name_b = _joint_struct(AXIS, n_pos, n_vel, n_eff)
    unpack, size = st.unpack_from, st.size
    const = (_HEADER_LE, 1, 0, 1, len(name_b), name_b)
    counts = (n_pos, n_vel, n_eff)
    if shape == (1, 0, 0):
        def dec(raw):
            if len(raw) >= size:
                h, sec, nsec, a, b, c, d, e, pc, p, vc, ec = unpack(raw)
                if (h, a, b, c, d, e) == const and (pc, vc, ec) == counts:
                    return sec, nsec, (p,), (), ()
            return decode_joint(raw)
    elif shape == (0, 0, 1):
        def dec(raw):
            if len(raw) >= size:
                h, sec, nsec, a, b, c, d, e, pc, vc, ec, f = unpack(raw)
                if (h, a, b, c, d, e) == const and (pc, vc, ec) == counts:
                    return sec, nsec, (), (), (f,)
            return decode_joint(raw)
    else:
        i_p = 9
        i_vc = i_p + n_pos
        i_ec = i_vc + 1 + n_vel

        def dec(raw):
            if len(raw) >= size:
                v = unpack(raw)
                if ((v[0],) + v[3:8] == const and v[8] == n_pos and v[i_vc] == n_vel
                        and v[i_ec] == n_eff):
                    return (v[1], v[2], v[i_p:i_vc], v[i_vc + 1:i_ec], v[i_ec + 1:])
            return decode_joint(raw)
    return dec


@lru_cache(maxsize=64)
def _tagged_struct(name: str, n_pos: int, n_vel: int, n_eff: int,
                   frame_len: int) -> tuple[struct.Struct, bytes]:
    """
    Struct for one JointState with a ``frame_id`` of ``frame_len`` characters.

    Pack arguments: header, sec, nanosec, frame_len + 1, frame_id + NUL, 1
    (joint count), len(name)+1, name + NUL, then per field the count and the
    doubles (the layout of :func:`_joint_struct` with a longer frame_id).
    """
    # stamp 8, frame_id length 4, frame_id and its NUL
    return _joint_body(f'<4siII{frame_len + 1}s', 12 + frame_len + 1, name, n_pos, n_vel, n_eff)


def tagged_joint_encoder(shape, frame_id: str, name: str = AXIS):
    """
    Build ``enc(sec, nanosec, *values) -> bytes`` for one shape and a fixed ``frame_id``.

    What :func:`joint_encoder` builds, with ``header.frame_id = frame_id``
    (the lockstep run id, :func:`cglp_ros.wire.stamps.new_run_id`); an empty
    ``frame_id`` gives :func:`joint_encoder`'s messages.
    """
    if not frame_id:
        return joint_encoder(shape, name)
    n_pos, n_vel, n_eff = shape
    frame_b = frame_id.encode() + b'\x00'
    s, name_b = _tagged_struct(name, n_pos, n_vel, n_eff, len(frame_b) - 1)
    pack, nb, h, fl = s.pack, len(name_b), _HEADER_LE, len(frame_b)

    def enc(sec, nsec, *v):
        return pack(h, sec, nsec, fl, frame_b, 1, nb, name_b, n_pos, *v[:n_pos], n_vel,
                    *v[n_pos:n_pos + n_vel], n_eff, *v[n_pos + n_vel:])
    return enc


def decode_frame_id(raw: bytes) -> str:
    """
    ``header.frame_id`` of a serialized message with a header (either byte order).

    Raises ``ValueError`` (:class:`CdrError`) on a malformed buffer.
    """
    try:
        (n,) = _U32[bool(raw[1] & 1)](raw, 12)
        if n == 0 or 16 + n > len(raw):
            raise CdrError(f'malformed CDR buffer: frame_id length {n}')
        return raw[16:16 + n - 1].decode('utf-8', 'replace')
    except (struct.error, IndexError, TypeError) as exc:
        raise CdrError(f'malformed CDR buffer: no frame_id ({exc})') from None


def tagged_joint_decoder(shape=(1, 0, 0), frame_len: int = 0):
    """
    Build ``dec(raw) -> (sec, nanosec, frame_id, position, velocity, effort)``.

    The fast path reads messages of ``shape`` whose frame_id has ``frame_len``
    characters (the run id's length) and one joint :data:`AXIS`; any other
    JointState goes through :func:`decode_joint` and :func:`decode_frame_id`.
    """
    n_pos, n_vel, n_eff = shape
    st, name_b = _tagged_struct(AXIS, n_pos, n_vel, n_eff, frame_len)
    unpack, size = st.unpack_from, st.size
    const = (_HEADER_LE, frame_len + 1, 1, len(name_b), name_b)
    i_p = 9
    i_vc = i_p + n_pos
    i_ec = i_vc + 1 + n_vel

    def dec(raw):
        if len(raw) == size:
            v = unpack(raw)
            if ((v[0], v[3]) + v[5:8] == const and v[8] == n_pos and v[i_vc] == n_vel
                    and v[i_ec] == n_eff):
                return (v[1], v[2], v[4][:-1].decode('utf-8', 'replace'), v[i_p:i_vc],
                        v[i_vc + 1:i_ec], v[i_ec + 1:])
        sec, nsec, pos, vel, eff = decode_joint(raw)
        return sec, nsec, decode_frame_id(raw), pos, vel, eff
    return dec


_CLOCK = struct.Struct('<4siI')


def encode_clock(sec: int, nanosec: int) -> bytes:
    """Serialize a ``rosgraph_msgs/Clock``."""
    return _CLOCK.pack(_HEADER_LE, sec, nanosec)


def decode_stamp(raw: bytes) -> tuple[int, int]:
    """
    ``(sec, nanosec)`` of the time a message starts with.

    A ``builtin_interfaces/Time`` is the first field of ``std_msgs/Header`` and
    of ``rosgraph_msgs/Clock``, so this is the header stamp of every message
    with a header, and the time of a Clock.  Either byte order (bit 0 of the
    encapsulation kind), XCDR1 or XCDR2.
    """
    try:
        return _STAMP[bool(raw[1] & 1)](raw, CDR_BODY)
    except (struct.error, IndexError, TypeError) as exc:
        raise CdrError(f'malformed CDR buffer: no stamp ({exc})') from None


def decode_clock(raw: bytes) -> tuple[int, int]:
    """``(sec, nanosec)`` of a serialized ``rosgraph_msgs/Clock``."""
    return decode_stamp(raw)


# --------------------------------------------------------------------------- vectorised

AR4 = np.arange(4, dtype=np.int64)      # gather widths
AR8 = np.arange(8, dtype=np.int64)


def gather(buf: np.ndarray, pos: np.ndarray, width: np.ndarray, dtype: str) -> np.ndarray:
    """
    Read the ``dtype`` value at byte ``pos[i]`` of ``buf`` for every i (one fancy index).

    ``width`` is ``np.arange(itemsize)``; the bytes are copied, so ``pos``
    need not be aligned.
    """
    return np.ascontiguousarray(buf[pos[:, None] + width]).view(dtype).ravel()


def _align(pos: np.ndarray, body: np.ndarray, size: int) -> np.ndarray:
    """``pos`` moved up to a multiple of ``size`` relative to the CDR body at ``body``."""
    return body + ((pos - body + size - 1) & ~(size - 1))


def parse_joint_field(buf, starts, lens, which: int = 0, index: int = 0):
    """
    Header stamps and ``<position|velocity|effort>[index]`` of many JointState messages.

    Parameters
    ----------
    buf : bytes or numpy.ndarray of uint8
        Buffer holding the serialized messages.
    starts, lens : array_like of int
        Where each message starts in ``buf`` and its length in bytes.
    which : int
        The field: 0 position, 1 velocity, 2 effort (``JOINT_FIELDS``).
    index : int
        The element of that field.

    Returns
    -------
    stamps_ns : numpy.ndarray of int64
        ``header.stamp`` in nanoseconds.
    values : numpy.ndarray of float64
        The field element.

    Raises
    ------
    CdrError
        A message is malformed or its field has no element ``index``; ``row``
        says which.

    Notes
    -----
    The plain little-endian XCDR1 layout is walked for all messages at once
    (any frame_id, any number of joint names, every access bounds-checked);
    messages that fail a check (big endian, XCDR2, cut) go through
    :func:`decode_joint` one by one, so both paths read the same layout.

    """
    buf = np.frombuffer(buf, dtype=np.uint8) if not isinstance(buf, np.ndarray) else buf
    starts = np.asarray(starts, dtype=np.int64)
    lens = np.asarray(lens, dtype=np.int64)
    n = len(starts)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.float64)
    ends = starts + lens
    ok = lens >= 24                                     # header, stamp, frame_id, name count
    # Positions of rows already known to be bad are replaced by 0 so that no gather
    # reads past the buffer; their values are recomputed on the slow path.
    safe = lambda p, size: np.where(ok & (p + size <= ends), p, 0)  # noqa: E731
    ok &= (buf[np.where(ok, starts, 0)] == 0) & (buf[np.where(ok, starts + 1, 0)] == 1)
    body = starts + CDR_BODY
    sec = gather(buf, safe(body, 8), AR4, '<i4').astype(np.int64)
    nsec = gather(buf, safe(body + 4, 4), AR4, '<u4').astype(np.int64)
    frame_len = gather(buf, safe(body + 8, 4), AR4, '<u4').astype(np.int64)
    p = _align(body + 12 + frame_len, body, 4)
    ok &= p + 4 <= ends
    count = gather(buf, safe(p, 4), AR4, '<u4').astype(np.int64)
    p = p + 4
    ok &= count <= JOINT_MAX_NAMES
    for j in range(int(count[ok].max(initial=0))):     # skip the joint names
        has = ok & (count > j)
        q = _align(p, body, 4)
        ok &= ~has | (q + 4 <= ends)
        name_len = gather(buf, safe(q, 4), AR4, '<u4').astype(np.int64)
        p = np.where(has, q + 4 + name_len, p)
    value = np.zeros(n, np.float64)
    for f in range(which + 1):                          # position, velocity, effort
        p = _align(p, body, 4)
        ok &= p + 4 <= ends
        k = gather(buf, safe(p, 4), AR4, '<u4').astype(np.int64)
        p = p + 4
        first = np.where(k > 0, _align(p, body, 8), p)  # no padding before an empty sequence
        if f == which:
            ok &= k > index
            at = first + 8 * index
            ok &= at + 8 <= ends
            value = gather(buf, safe(at, 8), AR8, '<f8')
        else:
            p = first + 8 * k
            ok &= p <= ends
    stamp = sec * 1_000_000_000 + nsec
    bad = np.flatnonzero(~ok)
    if len(bad):
        value = value.copy()
        name = JOINT_FIELDS[which]
        for row, s, ln in zip(bad.tolist(), starts[bad].tolist(), lens[bad].tolist()):
            try:
                sec_, nsec_, *fields = decode_joint(buf[s:s + ln].tobytes())
            except CdrError as exc:
                raise CdrError(str(exc), row) from None
            if len(fields[which]) <= index:
                raise CdrError(f'JointState has no {name}[{index}] ({name} has '
                               f'{len(fields[which])} element(s))', row)
            stamp[row] = sec_ * 1_000_000_000 + nsec_
            value[row] = fields[which][index]
    return stamp, value
