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
Samples a recording lost, found from the sample index k every message carries.

Every cglp sample message is stamped with its sample time ``k / fs``, and
the loop publishes every k once on every topic (a trajectory's resend
repeats a k, it never skips one).  So a step of the stamps of one topic by
more than one sample period is a hole of that many samples: lost on the way
to the recorder or by the recorder itself.  :class:`SampleGapTracker` counts
the holes per topic while recording; the recorder writes the totals into the
bag's ``custom_data`` (:func:`custom_data`) and ``cglp analyze`` turns them
into a note (:func:`loss_note`).

The sample rate is inferred per topic from its smallest stamp step among the
first :data:`LEARN` messages and rounded to whole Hz when within 0.1 % of it
(the stamps are ``k * 10**9 // fs`` nanoseconds, so the step of an
integer-Hz rate is exact to 1 ns).  A stamp at or before the last one seen
is a resend or a duplicate and is not counted, except that it fills its hole
if it falls in one: a message lost on the way and then sent again (the
trajectory serves a reference again when the clock asks) is in the bag, so it
is not lost.  A stamp of sample 0 after later ones is a new run (a restarted
stage counts k from 0 again); the holes of the earlier run stay.

>>> t = SampleGapTracker(1)
>>> for k in [0, 1, 2, 3, 7, 8, 8, 9]:
...     _ = t.add(0, k * 100_000)        # 10 kHz stamps; 4, 5 and 6 lost
>>> t.finish(); t.lost, t.gaps, t.largest
(3, 1, 3)
>>> _ = t.add(0, 5 * 100_000)            # 5 sent again: 4 and 6 are still lost
>>> t.lost, t.gaps, t.largest
(2, 2, 1)
"""
from __future__ import annotations

import bisect

__all__ = ['SampleGapTracker', 'LEARN', 'LOST_KEY', 'GAPS_KEY', 'BY_TOPIC_KEY', 'DROPPED_KEY',
           'FAILED_KEY', 'custom_data', 'loss_note']

#: Messages per topic from which the sample period is learnt (the smallest step).
LEARN = 64

#: ``custom_data`` keys the recorder writes into metadata.yaml.
LOST_KEY = 'cglp.recorder.lost_samples'
GAPS_KEY = 'cglp.recorder.sample_gaps'
BY_TOPIC_KEY = 'cglp.recorder.lost_by_topic'
DROPPED_KEY = 'cglp.recorder.dropped_messages'
FAILED_KEY = 'cglp.recorder.failed'


class _Topic:
    __slots__ = ('fs', 'learning', 'last_k', 'lost', 'gaps', 'runs', 'first_gap', 'holes',
                 'earlier_largest')

    def __init__(self):
        self.fs = None
        self.learning: list[int] = []
        self.last_k = None
        self.lost = self.gaps = 0
        self.runs = 0
        self.first_gap = None          # (after k, before k) of the first hole
        self.holes: list[list[int]] = []    # [first, end) of each hole of this run, in order
        self.earlier_largest = 0       # the largest hole of the earlier runs

    @property
    def largest(self) -> int:
        return max([self.earlier_largest, *(b - a for a, b in self.holes)])

    def fill(self, k: int) -> None:
        """Sample ``k`` came after all: take it out of its hole, if it is in one."""
        i = bisect.bisect_right(self.holes, [k, float('inf')]) - 1
        if i < 0:
            return
        a, b = self.holes[i]
        if not a <= k < b:
            return
        self.lost -= 1
        pieces = [piece for piece in ([a, k], [k + 1, b]) if piece[1] > piece[0]]
        self.holes[i:i + 1] = pieces
        self.gaps += len(pieces) - 1


def _rate(stamps: list[int]) -> float | None:
    steps = [b - a for a, b in zip(stamps, stamps[1:]) if b > a]
    if not steps:
        return None
    fs = 1e9 / min(steps)
    nearest = round(fs)
    if nearest and abs(fs - nearest) <= 1e-3 * fs:
        fs = float(nearest)
    return fs


class SampleGapTracker:
    """
    Count the holes in the sample index of ``n_topics`` topics (see the module docstring).

    Parameters
    ----------
    n_topics : int
        Topics, addressed by index in :meth:`add`.

    Attributes
    ----------
    lost, gaps, largest : int
        Samples missing in holes, holes, and the largest hole, all topics.

    """

    def __init__(self, n_topics: int):
        self._topics = [_Topic() for _ in range(n_topics)]

    lost = property(lambda self: sum(t.lost for t in self._topics))
    gaps = property(lambda self: sum(t.gaps for t in self._topics))
    largest = property(lambda self: max([0, *(t.largest for t in self._topics)]))

    def add(self, index: int, stamp_ns: int) -> int:
        """Account one message of topic ``index``; return the samples found missing before it."""
        t = self._topics[index]
        if t.fs is None:
            t.learning.append(stamp_ns)
            if len(t.learning) < LEARN:
                return 0
            return self._learnt(t)
        return self._step(t, int(round(stamp_ns * t.fs * 1e-9)))

    def _learnt(self, t: _Topic) -> int:
        t.fs = _rate(sorted(t.learning))
        stamps, t.learning = t.learning, []
        if t.fs is None:                         # every stamp equal: nothing to learn from
            t.learning = stamps[-1:]
            return 0
        return sum(self._step(t, int(round(s * t.fs * 1e-9))) for s in stamps)

    def _step(self, t: _Topic, k: int) -> int:
        last = t.last_k
        if last is None or (k == 0 and last > 0):
            t.last_k = k
            t.runs += 1
            t.earlier_largest = t.largest        # the earlier run's holes stay lost
            t.holes = []
            return 0
        if k <= last:                            # a resend or a duplicate
            if t.holes:
                t.fill(k)
            return 0
        t.last_k = k
        hole = k - last - 1
        if hole:
            t.lost += hole
            t.gaps += 1
            t.holes.append([last + 1, k])
            if t.first_gap is None:
                t.first_gap = (last, k)
        return hole

    def finish(self) -> None:
        """Account the messages still held for learning (a topic with fewer than LEARN)."""
        for t in self._topics:
            if t.fs is None and len(t.learning) > 1:
                self._learnt(t)

    def lost_by_topic(self, names) -> dict[str, int]:
        """Return topic name -> samples lost, for the topics that lost any."""
        return {name: t.lost for name, t in zip(names, self._topics) if t.lost}

    def first_gap(self, index: int):
        """Return ``(k before, k after)`` of the first hole of topic ``index``, or None."""
        return self._topics[index].first_gap


def custom_data(tracker: SampleGapTracker, names, dropped: int = 0, failed: str = '') -> dict:
    """Return the ``custom_data`` entries (str -> str) that describe the losses."""
    by_topic = tracker.lost_by_topic(names)
    out = {LOST_KEY: str(tracker.lost), GAPS_KEY: str(tracker.gaps),
           BY_TOPIC_KEY: ','.join(f'{n}={c}' for n, c in by_topic.items()),
           DROPPED_KEY: str(int(dropped))}
    if failed:
        out[FAILED_KEY] = failed
    return out


def loss_note(custom: dict | None) -> str | None:
    """
    Say what the recorder lost, from a bag's ``custom_data``; None if nothing (or no record).

    >>> loss_note({LOST_KEY: '5909', GAPS_KEY: '4', BY_TOPIC_KEY: '/cglp/error=1477'})
    'the recorder lost 5909 sample(s) in 4 gap(s) of the sample index k (/cglp/error=1477)'
    >>> loss_note({LOST_KEY: '0', GAPS_KEY: '0'}) is None
    True
    """
    if not custom:
        return None
    parts = []
    try:
        lost = int(custom.get(LOST_KEY, 0) or 0)
        dropped = int(custom.get(DROPPED_KEY, 0) or 0)
        gaps = int(custom.get(GAPS_KEY, 0) or 0)
    except (TypeError, ValueError):
        return f'unreadable recorder loss record in custom_data: {custom.get(LOST_KEY)!r}'
    if lost:
        by = custom.get(BY_TOPIC_KEY) or ''
        parts.append(f'the recorder lost {lost} sample(s) in {gaps} gap(s) of the sample '
                     f'index k' + (f' ({by})' if by else ''))
    if dropped:
        parts.append(f'the recorder dropped {dropped} message(s) it could not write in time')
    failed = custom.get(FAILED_KEY)
    if failed:
        parts.append(f'recording failed: {failed}')
    return '; '.join(parts) or None
