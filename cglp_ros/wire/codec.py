"""Raw CDR codec of the one-joint messages the nodes exchange.

rclpy converts a ``JointState`` between Python and C in ~10 us each way; the
nodes instead publish and subscribe *raw* CDR and pack/unpack the one-joint
messages with :mod:`struct` (~1 us).  :func:`encode_joint` writes exactly what
``rclpy.serialization.serialize_message`` writes (XCDR1, little endian) and
:func:`decode_joint` reads any ``JointState`` (any number of joints, XCDR1 or
XCDR2, either byte order); the tests check both against rclpy.
"""
from __future__ import annotations

import struct
from functools import lru_cache


from cglp_ros.wire.topics import AXIS
from cglp_core.errors import ParameterError

__all__ = ['encode_joint', 'decode_joint', 'joint_encoder', 'joint_decoder', 'encode_clock',
           'decode_clock']

_HEADER_LE = b'\x00\x01\x00\x00'          # CDR (XCDR1) little endian, options 0


def _pad(offset: int, align: int) -> int:
    return (-offset) % align


@lru_cache(maxsize=64)
def _joint_struct(name: str, n_pos: int, n_vel: int, n_eff: int) -> tuple[struct.Struct, bytes]:
    """struct for one JointState with ``frame_id=''`` and one joint ``name``.

    Pack arguments: header, sec, nanosec, 1 (frame_id length), 0 (its NUL),
    1 (joint count), len(name)+1, name + NUL, then for position, velocity and
    effort the count followed by the doubles.  Alignment is XCDR1: relative to
    the body (after the 4-byte encapsulation header), 8 for doubles.
    """
    name_b = name.encode() + b'\x00'
    fmt = ['<4siIIB']
    off = 13                              # stamp 8, frame_id length 4, NUL 1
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
    """Serialized ``sensor_msgs/JointState`` (one joint ``name``, empty frame_id)."""
    s, name_b = _joint_struct(name, len(position), len(velocity), len(effort))
    return s.pack(_HEADER_LE, sec, nanosec, 1, 0, 1, len(name_b), name_b,
                  len(position), *position, len(velocity), *velocity, len(effort), *effort)


def joint_encoder(shape=(1, 0, 0), name: str = AXIS):
    """A fast ``enc(sec, nanosec, *values) -> bytes`` for one message shape.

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
    """``(sec, nanosec, position, velocity, effort)`` of a serialized JointState.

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
        raise ParameterError(f'malformed JointState CDR buffer ({exc})') from None
    return sec, nsec, arrays[0], arrays[1], arrays[2]




def joint_decoder(shape=(1, 0, 0)):
    """A fast ``decode_joint`` for messages of one expected shape (falls back otherwise).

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


_CLOCK = struct.Struct('<4siI')


def encode_clock(sec: int, nanosec: int) -> bytes:
    """Serialized ``rosgraph_msgs/Clock``."""
    return _CLOCK.pack(_HEADER_LE, sec, nanosec)


def decode_clock(raw: bytes) -> tuple[int, int]:
    """``(sec, nanosec)`` of a serialized ``rosgraph_msgs/Clock``."""
    try:
        return _STAMP[bool(raw[1] & 1)](raw, 4)
    except (struct.error, IndexError) as exc:
        raise ParameterError(f'malformed Clock CDR buffer ({exc})') from None
