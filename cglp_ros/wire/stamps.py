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
Sample stamps: every message of sample ``k`` is stamped with the sample time ``k / fs``.

One conversion each way, so that the nodes, the recorder and the bag reader
agree on which sample a stamp is.

The stamp says which sample a message is, not which run of the stage it
belongs to: in lockstep mode the stage's ``cglp/encoder`` messages and the
controller's ``cglp/command`` carry the stage's *run id* in
``header.frame_id`` (:func:`new_run_id`, drawn once per stage run), so a
stray, stale or replayed sample with a plausible stamp is not mistaken for
the stage's (see ``doc/lockstep.md``).
"""
from __future__ import annotations

__all__ = ['NS', 'stamp_ns', 'split_stamp', 'sample_of', 'new_run_id', 'RUN_ID_PREFIX',
           'RUN_ID_LEN']

NS = 1_000_000_000
#: ``header.frame_id`` of a lockstep stage's messages: this prefix and 8 hex digits.
RUN_ID_PREFIX = 'cglp-run-'
RUN_ID_LEN = len(RUN_ID_PREFIX) + 8


# --------------------------------------------------------------------------- stamps

def stamp_ns(k: int, fs: float) -> int:
    """Sample time of sample ``k`` in integer nanoseconds (exact for integer ``fs``)."""
    if float(fs).is_integer():
        f = int(fs)
        return (k * NS + f // 2) // f if k >= 0 else -((-k * NS + f // 2) // f)
    return int(round(k * NS / fs))


def split_stamp(t_ns: int) -> tuple[int, int]:
    """``(sec, nanosec)`` of a time in nanoseconds (``builtin_interfaces/Time``)."""
    return divmod(int(t_ns), NS)


def sample_of(sec: int, nanosec: int, fs: float) -> int:
    """Sample index of a stamp: ``round(stamp fs)``."""
    return int(round((sec * NS + nanosec) * fs / NS))


def new_run_id() -> str:
    """Draw a fresh run id (``cglp-run-`` and 32 random bits in hex) for a stage's run."""
    import secrets
    return f'{RUN_ID_PREFIX}{secrets.randbits(32):08x}'
